"""The learner: DDPG and TD3 (thesis §2.5; Lillicrap et al. 2016; Fujimoto et al. 2018), one role a module.

=================  ===========================================================================
``config``         the hyper-parameters (:class:`DDPGConfig`, ``agent:``) and the YAML presets
                   agent/configs/ddpg_<name>.yaml
``networks``       the actor μ and the critic(s) Q
``replay``         the replay buffer and the n-step rows an episode is stored as
``noise``          exploration noise: Ornstein-Uhlenbeck, Gaussian, pink
``targets``        the update formulas: TD target, clipped double-Q, target smoothing, soft update
``ddpg``           the learner (:class:`DDPG`): acting, storing, the update schedule, the update
``demos``          learning from demonstrations, an extension of the learner (:class:`DemoDDPG`)
``make``           which of the two a config (or a checkpoint) needs
``checkpoint``     checkpoint files: atomic writes, reads with and without torch
=================  ===========================================================================

Import the modules themselves (``from agent.learner.ddpg import DDPG``): this file imports
nothing, so reading a checkpoint or a preset does not load torch (agent-fly never does).
"""
