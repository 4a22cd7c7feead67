# Search 2f (issue 24), variant "ratio2b256term25": ratio2b256 (one critic update per 2 env steps on
# batches of 256) with training's success sphere at 0.25 m (0.35 m in the defaults of its day, the td3 preset's since; the evaluation's
# is 0.5 m). Every miss of Searches 2b-2d and of the timed runs passed 0.5-1.1 m from the target: the
# aim is what fails, so training asks for twice the evaluation's precision.
# Run (docs/learning.md "Search 2f"): agent-train --spawn 20 --config agent/configs/search/ratio2b256term25.yaml
#   --seeds 101,102,103,104,105 --steps 300000 --eval-every 25000 --eval-episodes 100 --final-episodes 1000
agent:
  curriculum_pass_penalty: 0.0   # no pass curriculum (the td3 preset has one since Search 3d)
  update_every: 2
  batch_size: 256
task:
  train:
    rules:
      terminal_distance_m: 0.25
