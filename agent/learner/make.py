"""Which learner a config needs, and a learner rebuilt from a checkpoint file.

The plain learner (agent/learner/ddpg.py) knows nothing of demonstrations; the demonstration
extension (agent/learner/demos.py) builds on it. This module sits above both, so neither imports
the other's user: a config with any demonstration key on gets :class:`DemoDDPG`, else
:class:`DDPG`, and so does a checkpoint written with such a config.
"""
from __future__ import annotations

import os

from agent.learner import checkpoint
from agent.learner.checkpoint import CheckpointError
from agent.learner.config import DDPGConfig
from agent.learner.ddpg import DDPG
from agent.learner.demos import DemoDDPG
from sitl import config


def learner_class(cfg: DDPGConfig) -> type[DDPG]:
    """:class:`DemoDDPG` when any demonstration key is on, else the plain learner."""
    return DemoDDPG if cfg.uses_demonstrations else DDPG


def config_of(state: dict, path) -> DDPGConfig:
    """The learner config a checkpoint was written with (keys added since take their
    Algorithm-1 defaults, so /1 files rebuild the learner that wrote them)."""
    try:
        return config.from_dict(DDPGConfig, state["config"], "agent")
    except (KeyError, TypeError, ValueError, config.ConfigError) as e:
        raise CheckpointError(f"{path}: incompatible checkpoint: {e}") from None


def from_checkpoint(path: str | os.PathLike, acting: bool = False,
                    klass: type[DDPG] | None = None) -> tuple[DDPG, dict]:
    """A new learner built from the checkpoint's own dims and config, restored; and its ``extra``.
    The class is the one its config needs (:func:`learner_class`) unless ``klass`` is given.
    ``acting``: restored to fly only (agent-fly): no optimizer states, no replay buffer."""
    state = checkpoint.read(path)
    cfg = config_of(state, path)
    try:
        agent = (klass or learner_class(cfg))(int(state["obs_dim"]), int(state["act_dim"]), cfg,
                                              int(state.get("seed", 0)))
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: incompatible checkpoint: {e}") from None
    agent.load_state_dict(state, source=str(path), acting=acting)
    return agent, state.get("extra", {})
