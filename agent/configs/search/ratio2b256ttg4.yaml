# Search 2d (issue 24), variant "ratio2b256ttg4": Search 2c's schedule (one critic update per 2 env
# steps on batches of 256) with the time-to-go potential at twice its weight (4 per second of t_go
# instead of 2): braking charged twice as hard at once, against the pilots' braking near the horizon.
# Run (docs/learning.md "Search 2d"): agent-train --spawn 20 --config agent/configs/search/ratio2b256ttg4.yaml
#   --seeds 101,102,103,104,105 --steps 300000 --eval-every 25000 --eval-episodes 100 --final-episodes 1000
agent:
  curriculum_pass_penalty: 0.0   # no pass curriculum (the td3 preset has one since Search 3d)
  update_every: 2
  batch_size: 256
task:
  train:
    rules:
      terminal_distance_m: 0.35  # training's success sphere then (the td3 preset's is 0.25 m since Search 2f)
      time_to_go_gain: 4.0
