# Search 2g (issue 24), variant "ratio2b256term25eval50": ratio2b256term25 (one critic update per 2
# env steps on batches of 256, training's success sphere at 0.25 m) with half the training episodes
# started as the evaluation starts them (on the 10 m sphere, at rest, level; 25 % in the defaults).
# The misses left after Search 2f are climbs toward a target 30-60 degrees above, a thesis start.
# Run (docs/learning.md "Search 2g"): agent-train --spawn 20 --config agent/configs/search/ratio2b256term25eval50.yaml
#   --seeds 101,102,103,104,105 --steps 300000 --eval-every 25000 --eval-episodes 100 --final-episodes 1000
agent:
  curriculum_pass_penalty: 0.0   # no pass curriculum (the td3 preset has one since Search 3d)
  update_every: 2
  batch_size: 256
task:
  train:
    eval_start_fraction: 0.5
    rules:
      terminal_distance_m: 0.25
