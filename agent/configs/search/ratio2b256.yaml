# Search 2c (issue 24), variant "ratio2b256": one critic update per 2 env steps on batches of 256 (one
# actor update per 4): twice the default's (ratio4b256's) updates per env step, on the same 300k steps.
# Its evaluation at 150k steps shows ratio4b256's whole run of updates spent on half the data.
# Run (docs/learning.md "Search 2c"): agent-train --spawn 20 --config agent/configs/search/ratio2b256.yaml
#   --seeds 101,102,103,104,105 --steps 300000 --eval-every 25000 --eval-episodes 100 --final-episodes 1000
agent:
  curriculum_pass_penalty: 0.0   # no pass curriculum (the td3 preset has one since Search 3d)
  update_every: 2
  batch_size: 256
task:
  train:
    rules:
      terminal_distance_m: 0.35  # training's success sphere then (the td3 preset's is 0.25 m since Search 2f)
