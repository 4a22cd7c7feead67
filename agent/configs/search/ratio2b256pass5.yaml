# Search 2e (issue 24), variant "ratio2b256pass5": ratio2b256 (one critic update per 2 env steps on
# batches of 256) with a price on a miss: min_time charges 5 (the success bonus) once on each step
# that turns closing into opening within 3 m of the target without succeeding. The evaluation's
# divergence rule ends such a pass; training, without that rule, let the pilot turn back for about a
# second's cost, and every miss of Searches 2b-2d and of the timed runs was such a pass.
# Run (docs/learning.md "Search 2e"): agent-train --spawn 20 --config agent/configs/search/ratio2b256pass5.yaml
#   --seeds 101,102,103,104,105 --steps 300000 --eval-every 25000 --eval-episodes 100 --final-episodes 1000
agent:
  curriculum_pass_penalty: 0.0   # no pass curriculum (the td3 preset has one since Search 3d)
  update_every: 2
  batch_size: 256
task:
  train:
    rules:
      terminal_distance_m: 0.35  # training's success sphere then (the td3 preset's is 0.25 m since Search 2f)
      pass_penalty: 5.0
      pass_radius_m: 3.0
