# Search 2j (issue 24), variant "term15": the defaults (one critic update per 2 env steps on 256)
# with training's success sphere at 0.15 m (0.25 m in the defaults since Search 2f, 0.35 m before;
# the evaluation's is 0.5 m). 0.35 -> 0.25 m took the median seed from 98 % to 99 % at the same
# speed: does aiming tighter still pay, or does the smaller target slow learning more than it helps?
# Run (docs/learning.md "Search 2j"): agent-train --spawn 20 --config agent/configs/search/term15.yaml
#   --seeds 101,102,103,104,105 --steps 300000 --eval-every 25000 --eval-episodes 100 --final-episodes 1000
agent:
  curriculum_pass_penalty: 0.0   # no pass curriculum (the td3 preset has one since Search 3d)
task:
  train:
    rules:
      terminal_distance_m: 0.15
