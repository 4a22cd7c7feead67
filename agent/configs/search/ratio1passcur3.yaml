# Search 3c (issue 24), variant "ratio1passcur3": the card's schedule (one critic update per env step on
# batches of 256: the fastest pilots of Search 2i) with the pass curriculum of Search 3b (a miss within
# 3 m costs 0 until 100k env steps, then a price rising to 3 at 200k, charged to every row in the replay:
# the surest median of any variant) and training's 0.25 m success sphere, trained 750k steps (the card's
# config in 20 minutes made ~767k steps and flew faster the longer it trained).
# Run (docs/learning.md "Search 3c"): agent-train --spawn 20 --config agent/configs/search/ratio1passcur3.yaml
#   --seeds 101,102,103,104,105 --steps 750000 --eval-every 25000 --eval-episodes 100 --final-episodes 1000
agent:
  update_every: 1
  batch_size: 256
  curriculum_pass_penalty: 3.0
  curriculum_steps: [100000, 200000]
task:
  train:
    rules:
      terminal_distance_m: 0.25
