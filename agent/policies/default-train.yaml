# Settings of the shipped default policy (agent/policies/default.pt); the card is default.md.
# Used as: agent-train --preset fast --config agent/policies/default-train.yaml --demo-episodes 150 ...
task:
  reward_model: progress        # progress toward the target minus time, + success bonus (agent/rewards.py)
  success_bonus: 20.0
  obs_pos_bound_m: 5.0
agent:
  actor_hidden: [128, 128]
  critic_hidden: [128, 128]
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  tau: 0.005
  batch_size: 256
  update_every: 2
  warmup_steps: 0               # the demonstrations replace random warm-up
  noise_sigma: 0.1
  noise_sigma_final: 0.03
  noise_decay_steps: 100000
  # learning from the PD baseline's demonstrations (DDPGfD; agent/ddpg.py)
  pretrain_updates: 3000        # behaviour cloning of the actor + critic TD on the demonstrations
  demo_fraction: 0.25           # a quarter of each batch from the demonstrations
  bc_weight: 2.5                # TD3+BC-style: actor loss = -Q/mean|Q| + 2.5 * BC on demo rows ...
  bc_decay_updates: 300000      # ... decaying linearly to plain DDPG over 300k updates
  bc_q_filter: false            # measured: with the Q-filter the actor collapsed to 0 % success in 100 episodes
  actor_delay_updates: 5000     # critic-only updates first, so an untrained critic cannot wreck the cloned actor
