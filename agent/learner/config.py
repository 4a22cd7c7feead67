"""The learner's hyper-parameters (:class:`DDPGConfig`, the ``agent:`` section) and its presets.

A preset is agent/configs/ddpg_<name>.yaml: an ``agent:`` section naming every key below and,
optionally, a ``task:`` section of task keys it sets (agent.mdp.task.load_task_config's ``preset``).
``thesis`` is Lillicrap's DDPG as the thesis lists it (§2.5.2.2; the dataclass defaults are it),
``td3`` the default of agent-train. :func:`load_preset` reads one, applies a user file's
``agent:`` keys and validates the result (sitl.config.from_dict: unknown or missing keys and
bad values are a ConfigError naming the key).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from sitl import config
from sitl.config import require

PRESETS = Path(__file__).resolve().parent.parent / "configs"      # agent/configs/ddpg_<name>.yaml


@dataclass(frozen=True)
class DDPGConfig:
    """Learner hyper-parameters (``agent:`` section). Defaults = the thesis preset (§2.5.2.2)."""
    algorithm: Literal["ddpg", "td3"] = "ddpg"
    """ddpg: Algorithm 1; td3: twin critics, target-policy smoothing, delayed actor (Fujimoto 2018)"""
    actor_hidden: tuple[int, ...] = (400, 300)
    """hidden layer widths of μ (ReLU; tanh output)"""
    critic_hidden: tuple[int, ...] = (400, 300)
    """hidden layer widths of Q (ReLU)"""
    critic_action_layer: Literal["second", "input"] = "second"
    """where the action enters Q: the second hidden layer (Lillicrap) or the input (Fujimoto, SB3)"""
    actor_lr: float = 1e-4
    """α, Adam learning rate of the actor"""
    critic_lr: float = 1e-3
    """β, Adam learning rate of the critic(s)"""
    critic_weight_decay: float = 0.0
    """L2 on the critic's weights (Lillicrap used 1e-2; the thesis lists none)"""
    gamma: float = 0.99
    """γ, discount factor per agent decision"""
    n_step: int = 1
    """n of the n-step return (1 = Algorithm 1's one-step target)"""
    tau: float = 0.001
    """τ^DDPG, target update rate (eq 2.34)"""
    batch_size: int = 64
    """N, mini-batch size"""
    replay_size: int = 1_000_000
    """capacity of the replay buffer R^RB (transitions)"""
    warmup_steps: int = 0
    """first env steps: no updates, actions per ``warmup``"""
    warmup: Literal["uniform", "policy"] = "uniform"
    """warm-up actions: uniform random in [-1, 1], or the initial actor plus exploration noise"""
    update_every: int = 1
    """env steps between update rounds"""
    gradient_steps: int = 1
    """critic updates per round"""
    policy_delay: int = 1
    """critic updates per actor (and target) update (TD3: 2; Algorithm 1: 1)"""
    twin_min_weight: float = 1.0
    """TD3: β of the target β·min(Q1', Q2') + (1 − β)·mean (1 = Fujimoto's clipped double-Q; WD3 below 1)"""
    target_noise: float = 0.0
    """σ of the Gaussian added to μ'(s') in the target (TD3 smoothing: 0.2; 0 = none)"""
    target_noise_clip: float = 0.5
    """the smoothing noise is clipped to ± this (TD3: 0.5)"""
    target_noise_final: float | None = None
    """σ of the smoothing after noise_decay_steps, reached linearly from target_noise as the exploration
    noise reaches noise_sigma_final (None = target_noise throughout)"""
    noise: Literal["ou", "gaussian", "pink"] = "ou"
    """exploration noise N: Ornstein-Uhlenbeck (eq 2.37), uncorrelated Gaussian, or pink (1/f, PinkNoise)"""
    pink_horizon: int = 200
    """pink noise: steps of one drawn sequence (its longest correlation), about an episode's decisions"""
    noise_sigma: float = 0.2
    """σ^OUP, or the Gaussian's standard deviation, at the start"""
    noise_sigma_final: float = 0.2
    """σ after noise_decay_steps (linear decay from noise_sigma)"""
    noise_decay_steps: int = 0
    """env steps over which σ decays linearly to noise_sigma_final (0 = constant σ)"""
    ou_theta: float = 0.15
    """θ^OUP, mean reversion of the OU process"""
    ou_mu: float = 0.0
    """μ^OUP, the OU process's mean"""
    ou_dt: float = 1.0
    """dt of eq 2.37 in units of control steps: 1 = Lillicrap's per-step process"""
    noise_off_after_steps: int | None = None
    """env steps after which exploration noise is switched off (thesis §4, ep. 32,400); null = never"""
    torch_threads: int = 1
    """torch intra-op threads (process-wide)"""
    # --- learning from demonstrations (agent/learner/demos.py; defaults = off, Lillicrap's DDPG)
    demo_fraction: float = 0.0
    """fraction of each batch drawn from demo rows while any exist (DDPGfD, Nair et al. 2018); 0 = uniform"""
    pretrain_updates: int = 0
    """steps of ``pretrain()`` when called without a count: BC of the actor + critic TD (Nair et al. 2018)"""
    pretrain_lr: float = 1e-3
    """Adam learning rate of the behaviour-cloning steps in ``pretrain()`` (their own optimizer)"""
    bc_weight: float = 0.0
    """λ_BC, weight of the behaviour-cloning term in the actor loss at the start (0 = no BC term)"""
    bc_decay_updates: int = 0
    """actor updates over which λ_BC decays linearly to 0 (0 = constant λ_BC)"""
    bc_q_filter: bool = True
    """clone a demo action only where Q(s, a_demo) > Q(s, μ(s)) (Nair et al. 2018's Q-filter)"""
    bc_q_normalise: bool = True
    """with bc_weight > 0: policy term −Q/mean|Q| (TD3+BC), so λ_BC does not depend on the reward scale"""
    actor_delay_updates: int = 0
    """critic-only updates after pretrain() (or from the first update), before the actor learns"""
    fly_target_actor: bool = False
    """the policy that flies (held-out evaluations, agent-fly, Ray evaluations) is the target actor μ',
    the actor's Polyak average at rate τ, not the actor itself; exploration still uses the actor"""
    caps_temporal: float = 0.0
    """λ_T of CAPS (Mysore et al. 2021): actor loss + λ_T mean ‖μ(s) − μ(s')‖₂, s' the row's successor (0 = off)"""
    caps_spatial: float = 0.0
    """λ_S of CAPS: actor loss + λ_S mean ‖μ(s) − μ(s̃)‖₂, s̃ ~ N(s, caps_sigma²) (0 = off)"""
    caps_sigma: float = 0.05
    """σ of the spatial term's observation noise, in normalized observation units"""
    curriculum_pass_penalty: float = 0.0
    """w of the pass curriculum (Learning to Fly's, on min_time's miss): at update time each row's
    return is R − w·P, P its discounted passes that missed (agent/learner/replay.py), every row in
    the replay recomputed with the w of the moment (0 = off)"""
    curriculum_steps: tuple[int, int] = (0, 0)
    """env steps (per seed) where w starts rising from 0, and where it reaches curriculum_pass_penalty"""

    @property
    def twin(self) -> bool:
        """Two critics, their minimum in the target (TD3)."""
        return self.algorithm == "td3"

    @property
    def uses_demonstrations(self) -> bool:
        """Any of the demonstration-learning keys switched on (agent/learner/demos.py)."""
        return self.demo_fraction > 0 or self.pretrain_updates > 0 or self.bc_weight > 0

    def validate(self, where: str = "agent") -> None:
        for key in ("actor_hidden", "critic_hidden"):
            sizes = getattr(self, key)
            require(all(n >= 1 for n in sizes), f"{where}.{key}", f"layer widths must be >= 1, got {list(sizes)}")
        require(len(self.actor_hidden) >= 1, f"{where}.actor_hidden", "needs at least one hidden layer")
        require(len(self.critic_hidden) >= 2, f"{where}.critic_hidden",
                f"needs at least two hidden layers, got {list(self.critic_hidden)}")
        for key in ("actor_lr", "critic_lr"):
            require(getattr(self, key) > 0, f"{where}.{key}", f"must be > 0, got {getattr(self, key)}")
        require(self.critic_weight_decay >= 0, f"{where}.critic_weight_decay", f"must be >= 0, got {self.critic_weight_decay}")
        require(0 <= self.gamma < 1, f"{where}.gamma", f"must be in [0, 1), got {self.gamma}")
        require(0 < self.tau <= 1, f"{where}.tau", f"must be in (0, 1], got {self.tau}")
        require(self.batch_size >= 1, f"{where}.batch_size", f"must be >= 1, got {self.batch_size}")
        require(self.replay_size >= self.batch_size, f"{where}.replay_size",
                f"must be >= batch_size ({self.batch_size}), got {self.replay_size}")
        for key in ("warmup_steps", "noise_decay_steps"):
            require(getattr(self, key) >= 0, f"{where}.{key}", f"must be >= 0, got {getattr(self, key)}")
        for key in ("update_every", "gradient_steps", "torch_threads", "n_step", "policy_delay"):
            require(getattr(self, key) >= 1, f"{where}.{key}", f"must be >= 1, got {getattr(self, key)}")
        for key in ("noise_sigma", "noise_sigma_final", "target_noise", "target_noise_clip"):
            require(getattr(self, key) >= 0, f"{where}.{key}", f"must be >= 0, got {getattr(self, key)}")
        require(self.target_noise_final is None or self.target_noise_final >= 0, f"{where}.target_noise_final",
                f"must be >= 0 or null, got {self.target_noise_final}")
        require(self.target_noise_final is None or self.noise_decay_steps > 0, f"{where}.target_noise_final",
                "decays over noise_decay_steps, which is 0 (set it, or target_noise_final: null)")
        require(self.ou_theta > 0, f"{where}.ou_theta", f"must be > 0, got {self.ou_theta}")
        require(self.pink_horizon >= 4, f"{where}.pink_horizon", f"must be >= 4, got {self.pink_horizon}")
        require(0 < self.ou_dt and self.ou_theta * self.ou_dt < 2, f"{where}.ou_dt",
                f"must be > 0 with ou_theta*ou_dt < 2 (else eq 2.37 is unstable), got {self.ou_dt}")
        require(self.noise_off_after_steps is None or self.noise_off_after_steps >= 0,
                f"{where}.noise_off_after_steps", f"must be >= 0 or null, got {self.noise_off_after_steps}")
        require(0 <= self.demo_fraction <= 1, f"{where}.demo_fraction", f"must be in [0, 1], got {self.demo_fraction}")
        for key in ("pretrain_updates", "bc_decay_updates", "actor_delay_updates"):
            require(getattr(self, key) >= 0, f"{where}.{key}", f"must be >= 0, got {getattr(self, key)}")
        require(self.pretrain_lr > 0, f"{where}.pretrain_lr", f"must be > 0, got {self.pretrain_lr}")
        require(self.bc_weight >= 0, f"{where}.bc_weight", f"must be >= 0, got {self.bc_weight}")
        require(0 <= self.twin_min_weight <= 1, f"{where}.twin_min_weight",
                f"must be in [0, 1], got {self.twin_min_weight}")
        for key in ("caps_temporal", "caps_spatial", "caps_sigma", "curriculum_pass_penalty"):
            require(getattr(self, key) >= 0, f"{where}.{key}", f"must be >= 0, got {getattr(self, key)}")
        s0, s1 = self.curriculum_steps
        require(0 <= s0 <= s1, f"{where}.curriculum_steps",
                f"must be [start, full] with 0 <= start <= full, got {list(self.curriculum_steps)}")


def preset_names() -> list[str]:
    """The shipped presets: agent/configs/ddpg_<name>.yaml."""
    return sorted(p.name[5:-5] for p in PRESETS.glob("ddpg_*.yaml"))


def preset_path(name_or_path: str | os.PathLike) -> Path:
    """The file of preset ``name`` (agent/configs/ddpg_<name>.yaml), or ``name_or_path`` itself if it is a path."""
    text = str(name_or_path)
    if text.endswith((".yaml", ".yml")) or os.sep in text:
        return Path(text)
    if text not in preset_names():
        raise config.ConfigError(f"agent preset '{text}': unknown (presets: {', '.join(preset_names())}; or give a .yaml path)")
    return PRESETS / f"ddpg_{text}.yaml"


def read_preset(name_or_path: str | os.PathLike) -> dict:
    """A preset file: its ``agent:`` section (learner hyper-parameters, required) and, optionally,
    a ``task:`` section of task keys the preset sets (agent.mdp.task.load_task_config's ``preset``)."""
    path = preset_path(name_or_path)
    data = config.read_yaml(path)
    if not isinstance(data.get("agent"), dict):
        raise config.ConfigError(f"{path}: needs an 'agent:' section of DDPG hyper-parameters")
    config.check_sections(data, ("agent", "task"), str(path))
    return data


def load_preset(name_or_path: str | os.PathLike, user: dict | None = None) -> DDPGConfig:
    """Preset ``name`` (agent/configs/ddpg_<name>.yaml) or a YAML file path, then ``user``'s ``agent:`` keys."""
    merged = dict(read_preset(name_or_path)["agent"])
    if user and isinstance(user.get("agent"), dict):
        merged.update(user["agent"])
    return config.from_dict(DDPGConfig, merged, "agent")
