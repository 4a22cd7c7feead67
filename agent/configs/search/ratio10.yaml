# Search 1, variant "ratio10": the defaults with twice the updates per env step (one critic update per
# 10 env steps, Learning to Fly's ratio; one actor update per 20): is a seed short of data or of updates?
# Run: as baseline.yaml, with this file.
agent:
  curriculum_pass_penalty: 0.0   # no pass curriculum (the td3 preset has one since Search 3d)
  update_every: 10
  batch_size: 512              # the td3 preset's batch then
task:
  train:
    rules:
      terminal_distance_m: 0.35  # training's success sphere then (the td3 preset's is 0.25 m since Search 2f)
