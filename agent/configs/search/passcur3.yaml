# Search 3b (issue 24), variant "passcur3": the defaults (Search 2f's, pinned) with the pass curriculum
# (agent/learner/ddpg.py; Learning to Fly's penalty curriculum with the replay's rewards recomputed):
# a pass that misses the target within 3 m (min_time's pass_radius_m) costs nothing until 100k env
# steps, then a price rising to 3 (the success bonus is 5) at 200k, charged to every row in the replay.
# Search 2e charged 5 from the first step and the pilots learned to keep away; here they have
# learned to reach the target (95 % of 100 starts at a median 100k steps) before a miss costs.
# Run (docs/learning.md "Search 3b"): agent-train --spawn 20 --config agent/configs/search/passcur3.yaml
#   --seeds 101,102,103,104,105 --steps 300000 --eval-every 25000 --eval-episodes 100 --final-episodes 1000
agent:
  update_every: 2
  batch_size: 256
  curriculum_pass_penalty: 3.0
  curriculum_steps: [100000, 200000]
task:
  train:
    rules:
      terminal_distance_m: 0.25
