# Search 1, variant "baseline": the defaults as they were (the td3 preset and the task's train: part).
# Run (docs/learning.md "Search 1"): agent-train --spawn 20 --config agent/configs/search/baseline.yaml
#   --seeds 101,102,103,104,105 --steps 300000 --eval-every 25000 --eval-episodes 100 --final-episodes 1000
agent:                        # the td3 preset as it was then (its schedule changed after Searches 1 and 2b)
  curriculum_pass_penalty: 0.0   # no pass curriculum (the td3 preset has one since Search 3d)
  update_every: 20
  batch_size: 512
task:
  train:
    rules:
      terminal_distance_m: 0.35  # training's success sphere then (the td3 preset's is 0.25 m since Search 2f)
