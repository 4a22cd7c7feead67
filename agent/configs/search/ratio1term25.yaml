# Search 2i (issue 24), variant "ratio1term25": the defaults of Search 2f (training's 0.25 m success
# sphere) with one critic update per env step on batches of 256, the shipped card's schedule
# (agent/policies/default-train.yaml: its other keys are the td3 preset's). Each doubling of the
# updates so far made the pilots learn sooner and fly faster (Searches 2b, 2c): does the card's
# ratio keep the smaller sphere's sureness at the card's speed?
# Run (docs/learning.md "Search 2i"): agent-train --spawn 20 --config agent/configs/search/ratio1term25.yaml
#   --seeds 101,102,103,104,105 --steps 300000 --eval-every 25000 --eval-episodes 100 --final-episodes 1000
agent:
  curriculum_pass_penalty: 0.0   # no pass curriculum (the td3 preset has one since Search 3d)
  update_every: 1
  batch_size: 256
task:
  train:
    rules:
      terminal_distance_m: 0.25
