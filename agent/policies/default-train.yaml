# Settings of the shipped default policy (agent/policies/default.pt); the card is default.md.
# Used as: agent-train --spawn 1 --config agent/policies/default-train.yaml --seed 75 --steps 300000 --eval-episodes 40
# The td3 preset and the task's train: part (the defaults), plus three learner keys (docs/learning.md):
agent:
  caps_temporal: 0.3            # CAPS action smoothness (Mysore et al. 2021): the actor stops chattering
  caps_spatial: 0.3
  twin_min_weight: 0.5          # WD3 (He & Hou 2020): target 1/2 min + 1/2 mean of the twin critics, less pessimism
  fly_target_actor: true        # evaluations and agent-fly fly the target actor, the actor's Polyak average
