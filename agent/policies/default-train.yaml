# Settings of the shipped default policy (agent/policies/default.pt); the card is default.md.
# Used as: agent-train --spawn 16 --config agent/policies/default-train.yaml --seed 311 --steps 750000 \
#              --eval-every 25000 --eval-episodes 100
# The td3 preset and the task's train: part (the defaults), with the keys below: the recipe of
# Search 3c (docs/learning.md; agent/configs/search/ratio1passcur3.yaml, the same keys), which on
# 5 seeds x 1,000 held-out starts flew 99.5-100 % (median 99.9 %) at mean T/T_min 1.32-1.36.
agent:
  update_every: 1               # one critic update per env step on batches of 256 (the td3 preset: 1 per 2)
  batch_size: 256
  curriculum_pass_penalty: 3.0  # the pass curriculum (agent/learner/ddpg.py): a miss within 3 m of the target
  curriculum_steps: [100000, 200000]   # costs 0 until 100k env steps, then up to 3 at 200k, every replay row recomputed
task:
  train:
    rules:
      terminal_distance_m: 0.25  # training's success sphere (the td3 preset's; the evaluation's is 0.5 m)
