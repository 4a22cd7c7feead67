# Search 2 (issue 24), variant "ratio4b256": the defaults with one critic update per 4 env steps on
# batches of 256 (one actor update per 8): about ratio10's learning FLOPs per env step (64 samples a
# step against its 51), in 2.5x as many, smaller updates. Search 1 found the learner short of updates;
# the shipped policy (one update per step on 256) is the fastest learned pilot on record.
# Run (docs/learning.md "Search 2"): agent-train --spawn 20 --config agent/configs/search/ratio4b256.yaml
#   --seeds 101,102,103,104,105 --steps 300000 --eval-every 25000 --eval-episodes 100 --final-episodes 1000
agent:
  curriculum_pass_penalty: 0.0   # no pass curriculum (the td3 preset has one since Search 3d)
  update_every: 4
  batch_size: 256
task:
  train:
    rules:
      terminal_distance_m: 0.35  # training's success sphere then (the td3 preset's is 0.25 m since Search 2f)
