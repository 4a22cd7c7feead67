# Search 1, variant "baseline": the defaults as they were (the td3 preset and the task's train: part).
# Run (docs/learning.md "Search 1"): agent-train --spawn 20 --config agent/configs/search/baseline.yaml
#   --seeds 101,102,103,104,105 --steps 300000 --eval-every 25000 --eval-episodes 100 --final-episodes 1000
agent:
  update_every: 20             # the td3 preset then (its default is 1 per 10 since Search 1)
