# Searches 3e/3f (issue 24), variant "ratio1passcur1": Search 3c's recipe (one critic update per env step
# on batches of 256, training's 0.25 m success sphere) with the pass curriculum at a third of the price,
# the td3 preset's (a miss within 3 m costs 0 until 100k env steps, then up to 1 at 200k: Search 3d, as
# sure as a price of 3 on the median at 300k and faster). Search 3f trains the same and keeps the
# checkpoint by 500 held-out starts per evaluation instead of 100.
# Run (docs/learning.md "Searches 3e and 3f"): agent-train --spawn 20 --config agent/configs/search/ratio1passcur1.yaml
#   --seeds 101,102,103,104,105 --steps 600000 --eval-every 25000 --eval-episodes 100 (3f: 500) --final-episodes 1000
agent:
  update_every: 1
  batch_size: 256
  curriculum_pass_penalty: 1.0
  curriculum_steps: [100000, 200000]
task:
  train:
    rules:
      terminal_distance_m: 0.25
