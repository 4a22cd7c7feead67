"""Deep Deterministic Policy Gradient (thesis §2.5, Algorithm 1; Lillicrap et al. 2016).

One module, top to bottom: hyper-parameters (:class:`DDPGConfig`, presets in
agent/configs/ddpg_<name>.yaml), networks (:class:`Actor`, :class:`Critic`), replay
(:class:`ReplayBuffer`), exploration noise (:class:`OUNoise`, :class:`GaussianNoise`), the two
update formulas (:func:`td_target`, eq 2.31; :func:`soft_update`, eq 2.34) and the agent
(:class:`DDPG`), whose loop per control step is::

    a = agent.act(obs, explore=True)           # μ(s|θ^μ) + N_t (eq 2.35), in [-1, 1]
    next_obs, r, terminated, truncated, _ = env.step(a)
    agent.observe(obs, a, r, next_obs, terminated)   # store (s, a, r, s', terminated) in R^RB
    agent.maybe_update()                       # critic, actor, targets per cfg's schedule
    if terminated or truncated: agent.reset_noise(); obs, _ = env.reset()

Terminal masking: only a *terminated* transition (success, crash, divergence) cuts the
bootstrap, y = r. A time-limit *truncation* is not a property of the state (the observation
holds no clock), so its transition is stored with terminated = False and the target keeps
γ Q'(s', μ'(s')) — store the real final observation as ``next_obs`` there.

Everything is numpy at the boundary (float32 observations, float64 or float32 actions) and
deterministic for a seed: the networks are initialised from a torch Generator seeded with it,
and the noise, the warm-up actions and the replay sampling draw from numpy Generators spawned
from it. ``torch.set_num_threads(cfg.torch_threads)`` is applied at construction (a process-wide
setting): on the shared 2-core VM two threads made updates 9-26x *slower* than one (bench/bench_ddpg.py).

Learning from demonstrations (all OFF by default; the thesis preset is Lillicrap's DDPG)
--------------------------------------------------------------------------------------
Transitions flown by another pilot (the PD baseline) are stored with ``observe(..., demo=True,
demo_action=a_pilot)``: the replay keeps an is_demo flag per row and the demonstrator's own
action (the behaviour-cloning target; the executed, possibly noisy, action stays the critic's
``a``). Then, in the published forms:

* ``pretrain(n)`` — DDPGfD's pre-training phase (Vecerik et al. 2017, "Leveraging demonstrations
  for deep RL on robotics problems with sparse rewards", §IV) in the behaviour-cloning form of
  Nair et al. 2018 ("Overcoming exploration in RL with demonstrations"): n steps, each one
  critic TD step (eq 2.30/2.31, target actor) on rows drawn from the whole replay and one
  behaviour-cloning step of the actor, MSE ‖μ(s) − a_demo‖² on demo rows, with its own Adam
  (``pretrain_lr``: a supervised fit can go faster than the policy-gradient ``actor_lr``); the
  targets then become hard copies.
* ``demo_fraction`` — that fraction of every batch is drawn from the demo rows while any exist
  (DDPGfD keeps and prioritises its demonstrations; Nair et al. draw a fixed N_D of each batch
  from them), the rest from the agent's own rows.
* ``bc_weight`` — Nair et al.'s actor loss: λ_BC · L_BC added to the policy term, L_BC the
  squared error to a_demo on the batch's demo rows *only where Q(s, a_demo) > Q(s, μ(s))*
  (their Q-filter, ``bc_q_filter``: the actor stops copying where the critic judges it better
  than the demonstrator). λ_BC decays linearly to 0 over ``bc_decay_updates`` actor updates.
  With ``bc_q_normalise`` the policy term is −Q/mean|Q| as in TD3+BC (Fujimoto & Gu 2021,
  λ = α/mean|Q(s, μ(s))|, held constant in the gradient): the thesis rewards reach ±500, so an
  unnormalised −Q would make any fixed λ_BC negligible or dominant depending on the reward
  scale. The policy term is scaled this way for the whole run (also after λ_BC reaches 0):
  Adam is invariant to a constant gradient scale, so the late phase is DDPG's eq 2.33 up to
  Adam's ε, and the optimizer's moment estimates never see the gradient scale jump.
* ``actor_delay_updates`` — the first N updates after ``pretrain()`` (or after training starts)
  train only the critic, so a critic that has not yet fitted the data cannot drag a
  behaviour-cloned actor away (the same motive as TD3's delayed actor, Fujimoto et al. 2018).

Call sequence::

    agent.observe(obs, a_executed, r, next_obs, terminated, demo=True, demo_action=a_pilot)  # each demo step
    agent.pretrain()                # cfg.pretrain_updates steps (or pretrain(n)); before any maybe_update()
    ...the ordinary loop above...
"""
from __future__ import annotations

import copy
import dataclasses
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch import nn

from sitl import config
from sitl.config import require

CHECKPOINT_FORMAT = "quadsitl-ddpg/1"


# ----------------------------------------------------------------------------- hyper-parameters
@dataclass(frozen=True)
class DDPGConfig:
    """DDPG hyper-parameters (``agent:`` section). Defaults = the thesis preset (§2.5.2.2)."""
    actor_hidden: tuple[int, ...] = (400, 300)
    """hidden layer widths of μ (ReLU; tanh output)"""
    critic_hidden: tuple[int, ...] = (400, 300)
    """hidden layer widths of Q (ReLU); the action enters at the second hidden layer"""
    actor_lr: float = 1e-4
    """α, Adam learning rate of the actor"""
    critic_lr: float = 1e-3
    """β, Adam learning rate of the critic"""
    critic_weight_decay: float = 0.0
    """L2 on the critic's weights (Lillicrap used 1e-2; the thesis lists none)"""
    gamma: float = 0.99
    """γ, discount factor"""
    tau: float = 0.001
    """τ^DDPG, target update rate (eq 2.34)"""
    batch_size: int = 64
    """N, mini-batch size"""
    replay_size: int = 1_000_000
    """capacity of the replay buffer R^RB (transitions)"""
    warmup_steps: int = 0
    """first env steps: uniform random actions and no updates"""
    update_every: int = 1
    """env steps between update rounds"""
    gradient_steps: int = 1
    """updates (critic + actor + targets) per round"""
    noise: Literal["ou", "gaussian"] = "ou"
    """exploration noise N: Ornstein-Uhlenbeck (eq 2.37) or uncorrelated Gaussian"""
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
    # --- learning from demonstrations (module docstring; defaults = off, Lillicrap's DDPG)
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

    def validate(self, where: str = "agent") -> None:
        for key in ("actor_hidden", "critic_hidden"):
            sizes = getattr(self, key)
            require(all(n >= 1 for n in sizes), f"{where}.{key}", f"layer widths must be >= 1, got {list(sizes)}")
        require(len(self.actor_hidden) >= 1, f"{where}.actor_hidden", "needs at least one hidden layer")
        require(len(self.critic_hidden) >= 2, f"{where}.critic_hidden",
                f"needs at least two hidden layers (the action enters at the second), got {list(self.critic_hidden)}")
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
        for key in ("update_every", "gradient_steps", "torch_threads"):
            require(getattr(self, key) >= 1, f"{where}.{key}", f"must be >= 1, got {getattr(self, key)}")
        for key in ("noise_sigma", "noise_sigma_final"):
            require(getattr(self, key) >= 0, f"{where}.{key}", f"must be >= 0, got {getattr(self, key)}")
        require(self.ou_theta > 0, f"{where}.ou_theta", f"must be > 0, got {self.ou_theta}")
        require(0 < self.ou_dt and self.ou_theta * self.ou_dt < 2, f"{where}.ou_dt",
                f"must be > 0 with ou_theta*ou_dt < 2 (else eq 2.37 is unstable), got {self.ou_dt}")
        require(self.noise_off_after_steps is None or self.noise_off_after_steps >= 0,
                f"{where}.noise_off_after_steps", f"must be >= 0 or null, got {self.noise_off_after_steps}")
        require(0 <= self.demo_fraction <= 1, f"{where}.demo_fraction", f"must be in [0, 1], got {self.demo_fraction}")
        for key in ("pretrain_updates", "bc_decay_updates", "actor_delay_updates"):
            require(getattr(self, key) >= 0, f"{where}.{key}", f"must be >= 0, got {getattr(self, key)}")
        require(self.pretrain_lr > 0, f"{where}.pretrain_lr", f"must be > 0, got {self.pretrain_lr}")
        require(self.bc_weight >= 0, f"{where}.bc_weight", f"must be >= 0, got {self.bc_weight}")


def load_preset(name_or_path: str | os.PathLike, user: dict | None = None) -> DDPGConfig:
    """Preset ``name`` (agent/configs/ddpg_<name>.yaml) or a YAML file path, then ``user``'s ``agent:`` keys."""
    text = str(name_or_path)
    if text.endswith((".yaml", ".yml")) or os.sep in text:
        data = config.read_yaml(text)
        section = data.get("agent")
        if not isinstance(section, dict):
            raise config.ConfigError(f"{text}: needs an 'agent:' section of DDPG hyper-parameters")
        merged = dict(section)
        if user and isinstance(user.get("agent"), dict):
            merged.update(user["agent"])
        return config.from_dict(DDPGConfig, merged, "agent")
    presets = sorted(p.name[5:-5] for p in (Path(__file__).parent / "configs").glob("ddpg_*.yaml"))
    if text not in presets:
        raise config.ConfigError(f"agent preset '{text}': unknown (presets: {', '.join(presets)}; or give a .yaml path)")
    return config.load(DDPGConfig, "agent", "agent", f"ddpg_{text}.yaml", user)


# ----------------------------------------------------------------------------- networks
def _fan_in_init(layer: nn.Linear, gen: torch.Generator, bound: float | None = None) -> nn.Linear:
    """U(±1/√f) with f the layer's fan-in (Lillicrap; thesis §2.5.2.2), or U(±bound)."""
    b = 1.0 / np.sqrt(layer.in_features) if bound is None else bound
    with torch.no_grad():
        layer.weight.uniform_(-b, b, generator=gen)
        layer.bias.uniform_(-b, b, generator=gen)
    return layer


FINAL_INIT = 3e-3   # final layers U(±3e-3): initial actions and Q-values near zero (§2.5.2.2)


class Actor(nn.Module):
    """μ(s|θ^μ): obs → hidden ReLU layers → tanh → action in [−1, 1]."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], gen: torch.Generator):
        super().__init__()
        sizes = (obs_dim, *hidden)
        self.hidden = nn.ModuleList(_fan_in_init(nn.Linear(a, b), gen) for a, b in zip(sizes[:-1], sizes[1:]))
        self.out = _fan_in_init(nn.Linear(sizes[-1], act_dim), gen, FINAL_INIT)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs
        for layer in self.hidden:
            x = torch.relu(layer(x))
        return torch.tanh(self.out(x))


class Critic(nn.Module):
    """Q(s, a|θ^Q): obs → ReLU layer 1; [layer 1, action] → ReLU layer 2 (…) → Q (§2.5.2.2)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], gen: torch.Generator):
        super().__init__()
        ins = (obs_dim, hidden[0] + act_dim, *hidden[1:-1])   # the action joins the input of layer 2
        self.hidden = nn.ModuleList(_fan_in_init(nn.Linear(a, b), gen) for a, b in zip(ins, hidden))
        self.out = _fan_in_init(nn.Linear(hidden[-1], 1), gen, FINAL_INIT)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        x = torch.relu(self.hidden[0](obs))
        x = torch.cat([x, act], dim=-1)
        for layer in self.hidden[1:]:
            x = torch.relu(layer(x))
        return self.out(x).squeeze(-1)


# ----------------------------------------------------------------------------- update formulas
def td_target(r, done, q_next, gamma: float):
    """y = r + γ (1 − done) Q'(s', μ'(s')) (eq 2.31, Algorithm 1); done = *terminated* only.

    A terminated transition has no future, y = r. Truncated (time-limit) transitions must be
    passed with done = 0: the state is not terminal and its value is still bootstrapped.
    Works on torch tensors and numpy arrays alike.
    """
    return r + gamma * (1.0 - done) * q_next


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """θ' ← τ θ + (1 − τ) θ' for every parameter (eq 2.34)."""
    for t, s in zip(target.parameters(), source.parameters()):
        t.mul_(1.0 - tau).add_(s, alpha=tau)


def demo_bc_loss(a_pi: torch.Tensor, a_demo: torch.Tensor, is_demo: torch.Tensor, q_demo: torch.Tensor | None = None,
                 q_pi: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Behaviour-cloning term of Nair et al. 2018 on a batch; returns (L_BC, rows cloned).

    L_BC = Σ_i ‖μ(s_i) − a_i‖² 1[Q(s_i, a_i) > Q(s_i, μ(s_i))] / N_D over the N_D demo rows i
    (squared error averaged over the action's components). Without ``q_demo``/``q_pi`` there is
    no Q-filter: every demo row is cloned. Only ``a_pi`` carries a gradient.
    """
    cloned = is_demo if q_demo is None else is_demo & (q_demo > q_pi).detach()
    err = torch.mean((a_pi - a_demo) ** 2, dim=-1)
    return torch.sum(err * cloned) / is_demo.sum().clamp(min=1), cloned


# ----------------------------------------------------------------------------- replay
class ReplayBuffer:
    """R^RB: a ring of preallocated numpy arrays; the oldest transitions go first when full.

    Each row also holds ``is_demo`` (flown by a demonstrator) and ``demo_act`` (the
    demonstrator's own action, the behaviour-cloning target; = ``act`` unless given). Demo rows
    age out of the ring like any other: keep ``replay_size`` above the run's steps to keep them.
    """
    COLUMNS = ("obs", "act", "rew", "next_obs", "done", "is_demo", "demo_act")

    def __init__(self, obs_dim: int, act_dim: int, capacity: int):
        self.capacity = capacity
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.act = np.zeros((capacity, act_dim), dtype=np.float32)
        self.rew = np.zeros(capacity, dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.done = np.zeros(capacity, dtype=np.float32)    # 1 = terminated (no bootstrap)
        self.is_demo = np.zeros(capacity, dtype=bool)       # flown by a demonstrator
        self.demo_act = np.zeros((capacity, act_dim), dtype=np.float32)   # the demonstrator's action
        self.ptr = 0       # next row to write
        self.size = 0      # valid rows
        self._demo_rows: np.ndarray | None = None   # sorted demo row indices; None = to recompute

    def add(self, obs, act, rew: float, next_obs, terminated: bool, demo: bool = False, demo_act=None) -> None:
        i = self.ptr
        self.obs[i], self.act[i], self.rew[i] = obs, act, rew
        self.next_obs[i], self.done[i] = next_obs, float(terminated)
        if demo or self.is_demo[i]:
            self._demo_rows = None
        self.is_demo[i], self.demo_act[i] = demo, act if demo_act is None else demo_act
        self.ptr = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    @property
    def demo_rows(self) -> np.ndarray:
        """Indices of the valid demo rows, ascending."""
        if self._demo_rows is None:
            self._demo_rows = np.flatnonzero(self.is_demo[:self.size])
        return self._demo_rows

    def sample_indices(self, batch: int, rng: np.random.Generator, demo_fraction: float = 0.0) -> np.ndarray:
        """``batch`` row indices drawn with replacement: uniformly over the valid rows, or, with
        ``demo_fraction`` > 0 and demo rows present, round(demo_fraction · batch) uniformly over the
        demo rows first and the rest uniformly over the other rows (all demo if there are no others)."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        d = self.demo_rows if demo_fraction > 0 else ()
        if len(d) == 0:
            return rng.integers(0, self.size, size=batch)
        n_other = self.size - len(d)
        n_demo = batch if n_other == 0 else int(round(demo_fraction * batch))
        demo = d[rng.integers(0, len(d), size=n_demo)]
        # j-th non-demo row = j + (number of demo rows before it); d[k] − k non-demo rows precede
        # demo row k, so that number is how many of the (ascending) d[k] − k are <= j.
        j = rng.integers(0, n_other, size=batch - n_demo)
        other = j + np.searchsorted(d - np.arange(len(d)), j, side="right")
        return np.concatenate([demo, other])

    def rows(self, idx: np.ndarray) -> tuple[np.ndarray, ...]:
        """(obs, act, rew, next_obs, done, is_demo, demo_act) of rows ``idx``."""
        return (self.obs[idx], self.act[idx], self.rew[idx], self.next_obs[idx], self.done[idx],
                self.is_demo[idx], self.demo_act[idx])

    def sample(self, batch: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        """``batch`` rows drawn uniformly (with replacement) from the valid ones: (obs, act, rew, next_obs, done)."""
        return self.rows(self.sample_indices(batch, rng))[:5]

    def __len__(self) -> int:
        return self.size

    def state_dict(self) -> dict:
        """Valid rows only, as torch tensors (so checkpoints load with ``weights_only=True``)."""
        n = self.size
        return {"capacity": self.capacity, "ptr": self.ptr, "size": n,
                **{k: torch.from_numpy(getattr(self, k)[:n].copy()) for k in self.COLUMNS}}

    def load_state_dict(self, state: dict) -> None:
        if state["capacity"] != self.capacity or state["obs"].shape[1:] != self.obs.shape[1:] \
                or state["act"].shape[1:] != self.act.shape[1:]:
            raise ValueError(f"replay buffer of capacity {state['capacity']}, obs {tuple(state['obs'].shape[1:])}, "
                             f"act {tuple(state['act'].shape[1:])} does not fit capacity {self.capacity}, "
                             f"obs {self.obs.shape[1:]}, act {self.act.shape[1:]}")
        n = state["size"]
        # checkpoints from before learning from demonstrations have no demo columns: no demo rows
        cols = {"is_demo": torch.zeros(n, dtype=torch.bool), "demo_act": state["act"], **state}
        for k in self.COLUMNS:
            getattr(self, k)[:n] = cols[k].numpy()
        self.ptr, self.size, self._demo_rows = state["ptr"], n, None


# ----------------------------------------------------------------------------- exploration noise
class OUNoise:
    """Ornstein-Uhlenbeck process, eq 2.37: x ← x + θ(μ − x)dt + σ √dt ε, ε ~ N(0, I).

    Stepped once per control step; ``dt`` is in units of control steps (dt = 1 is Lillicrap's
    and the thesis's per-step process, whatever the control period; SB3's default dt = 0.01
    would make the correlation time 1/(θ dt) ≈ 667 steps). As an AR(1) process with
    a = 1 − θ dt its stationary mean is μ, its variance σ² dt / (1 − a²) = σ² / (2θ − θ² dt)
    (std 0.380 for θ 0.15, σ 0.2, dt 1) and its lag-1 autocorrelation a (0.85).
    Starts at μ; ``reset()`` returns it there (each episode, Algorithm 1).
    """

    def __init__(self, size: int, rng: np.random.Generator, theta: float = 0.15, sigma: float = 0.2,
                 mu: float = 0.0, dt: float = 1.0):
        self.theta, self.sigma, self.mu, self.dt = theta, sigma, mu, dt
        self.rng = rng
        self.x = np.full(size, mu, dtype=np.float64)

    def reset(self) -> None:
        self.x[:] = self.mu

    def __call__(self) -> np.ndarray:
        eps = self.rng.standard_normal(self.x.shape)
        self.x = self.x + self.theta * (self.mu - self.x) * self.dt + self.sigma * np.sqrt(self.dt) * eps
        return self.x.copy()

    def state_dict(self) -> dict:
        return {"x": self.x.tolist(), "sigma": self.sigma}

    def load_state_dict(self, state: dict) -> None:
        self.x, self.sigma = np.asarray(state["x"], dtype=np.float64), float(state["sigma"])


class GaussianNoise:
    """Uncorrelated N(0, σ²) per step (Fujimoto's DDPG/TD3 exploration)."""

    def __init__(self, size: int, rng: np.random.Generator, sigma: float = 0.1):
        self.size, self.sigma, self.rng = size, sigma, rng

    def reset(self) -> None:
        pass

    def __call__(self) -> np.ndarray:
        return self.sigma * self.rng.standard_normal(self.size)

    def state_dict(self) -> dict:
        return {"sigma": self.sigma}

    def load_state_dict(self, state: dict) -> None:
        self.sigma = float(state["sigma"])


# ----------------------------------------------------------------------------- the agent
class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used: missing, corrupt, truncated or incompatible (names the file)."""


class DDPG:
    """The DDPG agent: four networks, two Adam optimizers, replay, noise, update schedule."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: DDPGConfig | None = None, seed: int = 0):
        self.cfg = cfg = cfg or DDPGConfig()
        cfg.validate()
        self.obs_dim, self.act_dim, self.seed = obs_dim, act_dim, seed
        torch.set_num_threads(cfg.torch_threads)
        gen = torch.Generator().manual_seed(seed)
        # Initialise θ^Q, θ^μ randomly; θ^Q' ← θ^Q, θ^μ' ← θ^μ (Algorithm 1).
        self.actor = Actor(obs_dim, act_dim, cfg.actor_hidden, gen)
        self.critic = Critic(obs_dim, act_dim, cfg.critic_hidden, gen)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr,
                                           weight_decay=cfg.critic_weight_decay)
        self.replay = ReplayBuffer(obs_dim, act_dim, cfg.replay_size)
        noise_seq, warmup_seq, replay_seq = np.random.SeedSequence(seed).spawn(3)
        self.rngs = {"noise": np.random.default_rng(noise_seq), "warmup": np.random.default_rng(warmup_seq),
                     "replay": np.random.default_rng(replay_seq)}
        if cfg.noise == "ou":
            self.noise = OUNoise(act_dim, self.rngs["noise"], cfg.ou_theta, cfg.noise_sigma, cfg.ou_mu, cfg.ou_dt)
        else:
            self.noise = GaussianNoise(act_dim, self.rngs["noise"], cfg.noise_sigma)
        self.env_steps = 0        # transitions observed
        self.updates = 0          # gradient updates done (pretrain() steps not included)
        self.rl_start_update = 0  # self.updates when the last pretrain() ended: actor delay and λ_BC count from here
        self.pretrain_steps = 0   # pretrain() steps done
        self.exploring = True     # set_exploration(False): the thesis's noise-off phase
        self._obs_t = torch.zeros(obs_dim)   # reused input buffer of the single-observation forward

    # --- acting ---------------------------------------------------------------------------------
    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        """Action in [−1, 1]^act_dim: μ(s) (+ noise if exploring; uniform random during warm-up)."""
        if explore and self.env_steps < self.cfg.warmup_steps:
            return self.rngs["warmup"].uniform(-1.0, 1.0, self.act_dim)
        self._obs_t.copy_(torch.from_numpy(np.asarray(obs, dtype=np.float32)))
        with torch.inference_mode():
            a = self.actor(self._obs_t).numpy().astype(np.float64)
        if explore and self.noise_active:
            self.noise.sigma = self.current_sigma
            a = np.clip(a + self.noise(), -1.0, 1.0)     # eq 2.35
        return a

    @property
    def noise_active(self) -> bool:
        off = self.cfg.noise_off_after_steps
        return self.exploring and (off is None or self.env_steps < off)

    @property
    def current_sigma(self) -> float:
        c = self.cfg
        if c.noise_decay_steps == 0:
            return c.noise_sigma
        frac = min(1.0, self.env_steps / c.noise_decay_steps)
        return c.noise_sigma + frac * (c.noise_sigma_final - c.noise_sigma)

    def reset_noise(self) -> None:
        """Start a new noise process (each episode, Algorithm 1)."""
        self.noise.reset()

    def set_exploration(self, on: bool) -> None:
        """Switch exploration noise on/off for ``act(explore=True)`` (thesis §4 turned it off late)."""
        self.exploring = bool(on)

    # --- learning -------------------------------------------------------------------------------
    def observe(self, obs, action, reward: float, next_obs, terminated: bool,
                demo: bool = False, demo_action=None) -> None:
        """Store (s, a, r, s', terminated) in R^RB; ``terminated`` False on truncation (module docstring).

        ``demo``: flown by a demonstrator; ``demo_action`` its own (e.g. noise-free) action in s,
        the behaviour-cloning target (default: ``action``).
        """
        self.replay.add(obs, action, reward, next_obs, terminated, demo, demo_action)
        self.env_steps += 1

    @property
    def current_bc_weight(self) -> float:
        """λ_BC now: ``bc_weight`` decaying linearly to 0 over ``bc_decay_updates`` actor updates."""
        c = self.cfg
        if c.bc_decay_updates == 0:
            return c.bc_weight
        actor_updates = max(0, self.updates - self.rl_start_update - c.actor_delay_updates)
        return c.bc_weight * max(0.0, 1.0 - actor_updates / c.bc_decay_updates)

    def maybe_update(self) -> dict | None:
        """Run the update round the schedule asks for now; its mean losses, or None if none ran."""
        c = self.cfg
        if self.env_steps <= c.warmup_steps or len(self.replay) < c.batch_size or self.env_steps % c.update_every:
            return None
        logs = [self.update() for _ in range(c.gradient_steps)]
        keys = dict.fromkeys(k for d in logs for k in d)     # the BC keys are absent while the actor waits
        return {k: float(np.mean([d[k] for d in logs if k in d])) for k in keys}

    def _critic_step(self, obs, act, rew, next_obs, done) -> tuple[torch.Tensor, float]:
        """One Adam step on L(θ^Q) = 1/N Σ (Q(s,a) − y)² (eq 2.30), y from the targets (eq 2.31); (Q(s,a), L)."""
        with torch.no_grad():
            q_next = self.critic_target(next_obs, self.actor_target(next_obs))
            y = td_target(rew, done, q_next, self.cfg.gamma)
        q = self.critic(obs, act)
        critic_loss = torch.mean((q - y) ** 2)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        return q, critic_loss.item()

    def update(self) -> dict:
        """One update of Algorithm 1: critic (eq 2.30/2.31), actor (eq 2.33), targets (eq 2.34).

        With ``bc_weight`` > 0 the actor loss adds λ_BC · L_BC (:func:`demo_bc_loss`) and its policy
        term is normalised (module docstring); ``actor_delay_updates`` skips the actor step. The
        logged ``actor_loss`` is always −mean Q(s, μ(s)), the eq 2.33 objective.
        """
        c = self.cfg
        idx = self.replay.sample_indices(c.batch_size, self.rngs["replay"], c.demo_fraction)
        obs, act, rew, next_obs, done, is_demo, demo_act = (torch.from_numpy(x) for x in self.replay.rows(idx))
        q, critic_loss = self._critic_step(obs, act, rew, next_obs, done)
        logs = {}
        if self.updates - self.rl_start_update < c.actor_delay_updates:
            with torch.no_grad():
                actor_loss = -self.critic(obs, self.actor(obs)).mean()
        else:
            a_pi = self.actor(obs)
            q_pi = self.critic(obs, a_pi)
            actor_loss = -q_pi.mean()                              # ascend J(μ): ∇ through Q into μ (eq 2.33)
            loss = actor_loss
            if c.bc_weight > 0:
                if c.bc_q_normalise:                               # TD3+BC: λ = 1/mean|Q|, not differentiated
                    loss = actor_loss / q_pi.abs().mean().detach().clamp(min=1e-6)
                lam = self.current_bc_weight
                with torch.no_grad():
                    q_demo = self.critic(obs, demo_act) if c.bc_q_filter else None
                bc, cloned = demo_bc_loss(a_pi, demo_act, is_demo, q_demo, q_pi if c.bc_q_filter else None)
                loss = loss + lam * bc
                # bc_cloned: the share of the batch's demo rows the Q-filter let through
                logs = {"bc_loss": bc.item(), "bc_weight": lam,
                        "bc_cloned": cloned.sum().item() / max(1, is_demo.sum().item())}
            self.actor_opt.zero_grad(set_to_none=True)
            loss.backward()
            self.actor_opt.step()
        soft_update(self.critic_target, self.critic, c.tau)
        soft_update(self.actor_target, self.actor, c.tau)
        self.updates += 1
        return {"critic_loss": critic_loss, "actor_loss": actor_loss.item(), "q_mean": q.mean().item(),
                **logs}

    def pretrain(self, n_updates: int | None = None) -> dict:
        """Pre-train on the demonstrations (DDPGfD, Vecerik et al. 2017; Nair et al. 2018): ``n_updates``
        (default ``cfg.pretrain_updates``) steps of one critic TD step on rows from the whole replay
        (target actor, eq 2.30/2.31) and one behaviour-cloning step of the actor, MSE between μ(s)
        (after tanh) and a_demo on demo rows (Adam at ``pretrain_lr``); targets soft-updated as
        they go (eq 2.34) and hard-copied at the end. Call before DDPG's own updates.
        Returns the final {"bc_loss", "critic_loss"} (NaN for 0 steps).
        """
        c = self.cfg
        n = c.pretrain_updates if n_updates is None else int(n_updates)
        if n < 0:
            raise ValueError(f"pretrain: n_updates must be >= 0, got {n}")
        demo = self.replay.demo_rows
        if len(demo) == 0:
            raise ValueError("pretrain: the replay buffer holds no demonstration rows (observe(..., demo=True))")
        rng = self.rngs["replay"]
        bc_opt = torch.optim.Adam(self.actor.parameters(), lr=c.pretrain_lr)
        bc = critic = float("nan")
        for _ in range(n):
            _, critic = self._critic_step(*(torch.from_numpy(x) for x in self.replay.sample(c.batch_size, rng)))
            d = demo[rng.integers(0, len(demo), size=c.batch_size)]
            obs, a_demo = torch.from_numpy(self.replay.obs[d]), torch.from_numpy(self.replay.demo_act[d])
            bc_loss = torch.mean((self.actor(obs) - a_demo) ** 2)
            bc_opt.zero_grad(set_to_none=True)
            bc_loss.backward()
            bc_opt.step()
            soft_update(self.critic_target, self.critic, c.tau)
            soft_update(self.actor_target, self.actor, c.tau)
            bc = bc_loss.item()
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.pretrain_steps += n
        self.rl_start_update = self.updates
        return {"bc_loss": bc, "critic_loss": critic}

    # --- checkpoints ----------------------------------------------------------------------------
    def state_dict(self, include_replay: bool = False) -> dict:
        """Everything needed to resume: weights, targets, optimizers, noise, RNGs, counters (+ replay)."""
        return {
            "format": CHECKPOINT_FORMAT, "obs_dim": self.obs_dim, "act_dim": self.act_dim, "seed": self.seed,
            "config": dataclasses.asdict(self.cfg),
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(), "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
            "noise": self.noise.state_dict(),
            "rngs": {k: g.bit_generator.state for k, g in self.rngs.items()},
            "env_steps": self.env_steps, "updates": self.updates, "exploring": self.exploring,
            "rl_start_update": self.rl_start_update, "pretrain_steps": self.pretrain_steps,
            "replay": self.replay.state_dict() if include_replay else None,
        }

    def load_state_dict(self, state: dict, source: str = "state") -> None:
        """Restore :meth:`state_dict`; CheckpointError (naming ``source``) if it does not fit this agent."""
        if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
            found = state.get("format") if isinstance(state, dict) else type(state).__name__
            raise CheckpointError(f"{source}: not a DDPG checkpoint (format {found!r}, expected {CHECKPOINT_FORMAT!r})")
        for key, mine in (("obs_dim", self.obs_dim), ("act_dim", self.act_dim)):
            if state.get(key) != mine:
                raise CheckpointError(f"{source}: incompatible checkpoint: {key} {state.get(key)} in the file, "
                                      f"{mine} expected by this agent")
        for key in ("actor_hidden", "critic_hidden"):
            theirs, mine = tuple(state["config"].get(key, ())), tuple(getattr(self.cfg, key))
            if theirs != mine:
                raise CheckpointError(f"{source}: incompatible checkpoint: {key} {list(theirs)} in the file, "
                                      f"{list(mine)} expected by this agent")
        try:
            for name in ("actor", "critic", "actor_target", "critic_target", "actor_opt", "critic_opt"):
                getattr(self, name).load_state_dict(state[name])
            self.noise.load_state_dict(state["noise"])
            for k, g in self.rngs.items():
                g.bit_generator.state = state["rngs"][k]
            if state.get("replay") is not None:
                self.replay.load_state_dict(state["replay"])
            self.env_steps, self.updates = int(state["env_steps"]), int(state["updates"])
            self.exploring = bool(state["exploring"])
            # absent from checkpoints written before learning from demonstrations
            self.rl_start_update = int(state.get("rl_start_update", 0))
            self.pretrain_steps = int(state.get("pretrain_steps", 0))
        except (KeyError, ValueError, RuntimeError, TypeError) as e:
            raise CheckpointError(f"{source}: incompatible or damaged checkpoint: {e}") from None

    def save(self, path: str | os.PathLike, include_replay: bool = False, extra: dict | None = None) -> None:
        """Write a checkpoint atomically (temp file in the same folder, then os.replace).

        ``extra``: the caller's own picklable-as-weights data (e.g. the observation builder's
        ``state_dict()``, the task config), returned by :meth:`load`.
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        state = self.state_dict(include_replay)
        state["extra"] = extra or {}
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                torch.save(state, f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @staticmethod
    def read_checkpoint(path: str | os.PathLike) -> dict:
        """The checkpoint's contents; CheckpointError naming the file if it is missing, corrupt or truncated."""
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except FileNotFoundError:
            raise CheckpointError(f"{path}: checkpoint file not found") from None
        except Exception as e:   # torch raises RuntimeError, pickle/EOF/zip errors for damaged files
            raise CheckpointError(f"{path}: not a readable DDPG checkpoint (corrupt or truncated): "
                                  f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}") from None
        if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
            raise CheckpointError(f"{path}: not a DDPG checkpoint (no '{CHECKPOINT_FORMAT}' format tag)")
        return state

    def load(self, path: str | os.PathLike) -> dict:
        """Restore a checkpoint written by :meth:`save` into this agent; returns its ``extra`` dict."""
        state = self.read_checkpoint(path)
        self.load_state_dict(state, source=str(path))
        return state.get("extra", {})

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike) -> tuple["DDPG", dict]:
        """A new agent built from the checkpoint's own dims and config, restored; and its ``extra``."""
        state = cls.read_checkpoint(path)
        try:
            cfg = config.from_dict(DDPGConfig, state["config"], "agent")
            agent = cls(int(state["obs_dim"]), int(state["act_dim"]), cfg, int(state.get("seed", 0)))
        except (KeyError, TypeError, ValueError) as e:
            raise CheckpointError(f"{path}: incompatible checkpoint: {e}") from None
        agent.load_state_dict(state, source=str(path))
        return agent, state.get("extra", {})
