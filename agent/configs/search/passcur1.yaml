# Search 3d (issue 24), variant "passcur1": the defaults (Search 2f's, pinned) with the pass curriculum
# (agent/learner/ddpg.py; Learning to Fly's penalty curriculum with the replay's rewards recomputed):
# a pass that misses the target within 3 m (min_time's pass_radius_m) costs nothing until 100k env
# steps, then a price rising to 1 at 200k, charged to every row in the replay: a third of Search 3b's
# price, which bought sureness (median 99.7 %) with speed (T/T_min 1.48 against 1.43).
# Run (docs/learning.md "Search 3d"): agent-train --spawn 20 --config agent/configs/search/passcur1.yaml
#   --seeds 101,102,103,104,105 --steps 300000 --eval-every 25000 --eval-episodes 100 --final-episodes 1000
agent:
  update_every: 2
  batch_size: 256
  curriculum_pass_penalty: 1.0
  curriculum_steps: [100000, 200000]
task:
  train:
    rules:
      terminal_distance_m: 0.25
