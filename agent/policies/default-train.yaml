# Settings of the shipped default policy (agent/policies/default.pt); the card is default.md.
# Used as: agent-train --spawn 1 --config agent/policies/default-train.yaml --seed 75 --steps 300000 --eval-episodes 40
# The td3 preset and the task's train: part (the defaults), with the keys below as the shipped
# policy was trained (the td3 preset took its stabilisers from this recipe, docs/learning.md):
agent:
  update_every: 1               # one update per env step on batches of 256 (the td3 preset now: 1 per 2 on 256)
  batch_size: 256
  caps_temporal: 0.3            # CAPS action smoothness (Mysore et al. 2021): the actor stops chattering
  caps_spatial: 0.3
  twin_min_weight: 0.5          # WD3 (He & Hou 2020): target 1/2 min + 1/2 mean of the twin critics, less pessimism
  fly_target_actor: true        # evaluations and agent-fly fly the target actor, the actor's Polyak average
  target_noise: 0.1             # gentler target-policy smoothing (Fujimoto's 0.2, clip 0.5): less noise on fast states
  target_noise_clip: 0.3
task:
  train:
    rules:
      time_to_go_gain: 2.0      # min_time's time-to-go potential, at the time cost's own scale: braking costs at once
      terminal_distance_m: 0.35  # the success sphere this policy trained with (the td3 preset's is 0.25 m now)
