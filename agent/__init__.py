"""The pilot: the thesis task over the MAVLink link, DDPG/TD3, a classical PD baseline, train/fly CLIs.

One room a role (each package's docstring lists its modules):

=================  ===========================================================================
``mdp``            the thesis task as an MDP: starts, terminal rules, rewards, observation, T_min,
                   the full-dynamics optimum, evaluation and Table 1
``vehicles``       the vehicles and the link: MAVLink client, fleets, spawned vehicles, the one
                   stepping path, the gymnasium envs, rollouts (Ray workers too)
``pilots``         what flies without learning: the trained actor in numpy, the PD baseline
``learner``        DDPG and TD3: networks, replay, noise, update formulas, checkpoints
``training``       the trainer and what it writes: training log, curves, the live view
``cli``            the console scripts ``agent-train``, ``agent-fly`` and ``make fly``'s demo
=================  ===========================================================================

Data beside them: ``configs/`` (the task and the learner presets), ``policies/`` (the shipped pilot).
"""
