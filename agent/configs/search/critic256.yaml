# Search 1, variant "critic256": the defaults with a 4x wider critic (256-256 hidden units, the actor
# stays 64-64): one seed of the shipped recipe with it flew 291/300 at T/T_min 1.24-1.29, the fastest
# learned pilot on record (docs/learning.md "A four times wider critic").
# Run: as baseline.yaml, with this file.
agent:
  curriculum_pass_penalty: 0.0   # no pass curriculum (the td3 preset has one since Search 3d)
  critic_hidden: [256, 256]
  update_every: 20             # the td3 preset's schedule then
  batch_size: 512
task:
  train:
    rules:
      terminal_distance_m: 0.35  # training's success sphere then (the td3 preset's is 0.25 m since Search 2f)
