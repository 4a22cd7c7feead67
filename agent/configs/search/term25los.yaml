# Search 2h (issue 24), variant "term25los": the defaults of Search 2f (one critic update per 2 env steps
# on batches of 256, training's success sphere at 0.25 m; pinned here) with the line-of-sight features in
# the observation: distance, closing speed and crossing speed (agent/mdp/observation.py). A miss is a
# crossing speed not brought to zero in time; the network gets it as a feature instead of a product of
# the position and velocity it must learn.
# Run (docs/learning.md "Search 2h"): agent-train --spawn 20 --config agent/configs/search/term25los.yaml
#   --seeds 101,102,103,104,105 --steps 300000 --eval-every 25000 --eval-episodes 100 --final-episodes 1000
agent:
  curriculum_pass_penalty: 0.0   # no pass curriculum (the td3 preset has one since Search 3d)
  update_every: 2
  batch_size: 256
task:
  obs_line_of_sight: true
  train:
    rules:
      terminal_distance_m: 0.25
