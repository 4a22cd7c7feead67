"""DDPG and TD3 in one readable learner (thesis §2.5, Algorithm 1; Lillicrap et al. 2016; Fujimoto et al. 2018).

One module, top to bottom: hyper-parameters (:class:`DDPGConfig`, presets in
agent/configs/ddpg_<name>.yaml), networks (:class:`Actor`, :class:`Critic`), replay
(:class:`ReplayBuffer`), n-step returns (:func:`n_step_rows`), exploration noise
(:class:`OUNoise`, :class:`GaussianNoise`), the update formulas (:func:`td_target`, eq 2.31;
:func:`soft_update`, eq 2.34; :func:`smoothed_target_action`, :func:`twin_min`) and the
learner (:class:`DDPG`), whose loop per control step is::

    a = agent.act(obs, explore=True)           # μ(s|θ^μ) + N_t (eq 2.35), in [-1, 1]
    next_obs, r, terminated, truncated, _ = env.step(a)
    agent.observe(obs, a, r, next_obs, terminated)   # store (s, a, r, s', terminated) in R^RB
    agent.maybe_update()                       # critic(s), actor, targets per cfg's schedule
    if terminated or truncated: agent.reset_noise(); obs, _ = env.reset()

or, with n-step returns, a whole episode at its end: ``agent.observe_episode(...)``.

``algorithm: ddpg`` is Algorithm 1 exactly (one critic, an actor step every update; the
``thesis`` preset is Lillicrap's hyper-parameters). ``algorithm: td3`` adds Fujimoto's three
changes, each a config key: twin critics whose minimum forms the target (clipped double-Q:
overestimation is what a single critic suffers next to ±10 terminal steps), target-policy
smoothing (clipped Gaussian noise on μ'(s'), ``target_noise``/``target_noise_clip``) and a
delayed actor (the actor and all targets step every ``policy_delay`` critic updates).
``twin_min_weight`` β < 1 softens the clipped double-Q toward the critics' mean,
β·min + (1 − β)·mean (Weighted Delayed DDPG, He & Hou 2020): the minimum is pessimistic
wherever the two critics disagree, i.e. in states the replay buffer rarely holds.

n-step returns (``n_step``): a stored row is (s_t, a_t, Σ_{k<m} γ^k r_{t+k}, s_{t+m}, done, γ^m)
with m = n or fewer at the episode's end; the TD target bootstraps with the row's own γ^m, and
a terminated end cuts it (done = 1). m = 1 is the ordinary one-step transition.

Terminal masking: only a *terminated* transition (success, crash, divergence) cuts the
bootstrap, y = r. A time-limit *truncation* is not a property of the state (the observation
holds no clock), so its transition is stored with terminated = False and the target keeps
γ^m Q'(s', μ'(s')) — store the real final observation as ``next_obs`` there.

Warm-up (``warmup_steps``, ``warmup: uniform | policy``): uniform random actions (SB3's
default) tumble this vehicle within a second (one unit of c_M is ~34 rad/s²), so the other
choice acts with the initial actor plus the exploration noise; the initial actor outputs ~0,
and c = (0, 0, 0) is a hover. No updates run during warm-up either way.

Everything is numpy at the boundary (float32 observations, float64 or float32 actions) and
deterministic for a seed: the networks are initialised from a torch Generator seeded with it,
and the noise, the warm-up actions and the replay sampling draw from numpy Generators spawned
from it. ``torch.set_num_threads(cfg.torch_threads)`` is applied at construction (a process-wide
setting): on the shared 2-core VM two threads made updates 9-26x *slower* than one (bench/bench_ddpg.py).

Learning from demonstrations is an extension beside this module (agent/demos.py); this
learner only offers it the hooks: demo rows in the replay (``is_demo``, ``demo_act``,
``demo_fraction`` of each batch) and :meth:`DDPG.actor_objective`. Checkpoint files are read
and written by agent/checkpoint.py.
"""
from __future__ import annotations

import copy
import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch import nn

from agent import checkpoint
from agent.checkpoint import CheckpointError
from sitl import config
from sitl.config import require

__all__ = ["DDPG", "DDPGConfig", "Actor", "Critic", "ReplayBuffer", "OUNoise", "GaussianNoise", "PinkNoise",
           "CheckpointError", "td_target", "soft_update", "smoothed_target_action", "twin_min", "n_step_rows", "load_preset"]


# ----------------------------------------------------------------------------- hyper-parameters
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
    # --- learning from demonstrations (agent/demos.py; defaults = off, Lillicrap's DDPG)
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

    @property
    def twin(self) -> bool:
        """Two critics, their minimum in the target (TD3)."""
        return self.algorithm == "td3"

    @property
    def uses_demonstrations(self) -> bool:
        """Any of the demonstration-learning keys switched on (agent/demos.py)."""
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
        for key in ("caps_temporal", "caps_spatial", "caps_sigma"):
            require(getattr(self, key) >= 0, f"{where}.{key}", f"must be >= 0, got {getattr(self, key)}")


def preset_names() -> list[str]:
    """The shipped presets: agent/configs/ddpg_<name>.yaml."""
    return sorted(p.name[5:-5] for p in (Path(__file__).parent / "configs").glob("ddpg_*.yaml"))


def preset_path(name_or_path: str | os.PathLike) -> Path:
    """The file of preset ``name`` (agent/configs/ddpg_<name>.yaml), or ``name_or_path`` itself if it is a path."""
    text = str(name_or_path)
    if text.endswith((".yaml", ".yml")) or os.sep in text:
        return Path(text)
    if text not in preset_names():
        raise config.ConfigError(f"agent preset '{text}': unknown (presets: {', '.join(preset_names())}; or give a .yaml path)")
    return Path(__file__).parent / "configs" / f"ddpg_{text}.yaml"


def read_preset(name_or_path: str | os.PathLike) -> dict:
    """A preset file: its ``agent:`` section (learner hyper-parameters, required) and, optionally,
    a ``task:`` section of task keys the preset sets (agent.task.load_task_config's ``preset``)."""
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


# ----------------------------------------------------------------------------- networks
def _fan_in_init(layer: nn.Linear, gen: torch.Generator, bound: float | None = None) -> nn.Linear:
    """U(±1/√f) with f the layer's fan-in (Lillicrap; thesis §2.5.2.2), or U(±bound)."""
    b = 1.0 / np.sqrt(layer.in_features) if bound is None else bound
    with torch.no_grad():
        layer.weight.uniform_(-b, b, generator=gen)
        layer.bias.uniform_(-b, b, generator=gen)
    return layer


FINAL_INIT = 3e-3   # final layers U(±3e-3): initial actions and Q-values near zero (§2.5.2.2)
ROW_BLOCK = 16      # rows of every forward of Actor.act_rows (zero-padded)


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

    def act_rows(self, obs: np.ndarray) -> np.ndarray:
        """μ(s) of each row of ``obs`` (n × obs_dim), float64, in forwards of ROW_BLOCK rows,
        zero-padded. Every forward has the same shape, so a row's action has the same bits
        whatever the other rows are and wherever it sits among them; a plain batched matmul
        differs from the one-row forward in the last bit, and a closed loop carries that on.
        One pilot flying 1 or N vehicles therefore flies each episode the same (agent/fleet.py;
        tests/test_fleet.py checks the invariance)."""
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, self.hidden[0].in_features)
        n = len(obs)
        out = np.empty((n, self.out.out_features))
        block = torch.zeros(ROW_BLOCK, obs.shape[1])
        with torch.inference_mode():
            for k in range(0, n, ROW_BLOCK):
                part = obs[k:k + ROW_BLOCK]
                block.zero_()
                block[:len(part)] = torch.from_numpy(part)
                out[k:k + len(part)] = self(block)[:len(part)].numpy()
        return out


class Critic(nn.Module):
    """Q(s, a|θ^Q) with ReLU layers. ``action_layer="second"`` (Lillicrap, §2.5.2.2): obs → layer 1;
    [layer 1, action] → layer 2 (…) → Q. ``"input"`` (Fujimoto): [obs, action] → layers → Q."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], gen: torch.Generator,
                 action_layer: str = "second"):
        super().__init__()
        self.action_at_input = action_layer == "input"
        if self.action_at_input:
            ins = (obs_dim + act_dim, *hidden[:-1])
        else:
            ins = (obs_dim, hidden[0] + act_dim, *hidden[1:-1])   # the action joins the input of layer 2
        self.hidden = nn.ModuleList(_fan_in_init(nn.Linear(a, b), gen) for a, b in zip(ins, hidden))
        self.out = _fan_in_init(nn.Linear(hidden[-1], 1), gen, FINAL_INIT)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        if self.action_at_input:
            x = torch.cat([obs, act], dim=-1)
            for layer in self.hidden:
                x = torch.relu(layer(x))
        else:
            x = torch.relu(self.hidden[0](obs))
            x = torch.cat([x, act], dim=-1)
            for layer in self.hidden[1:]:
                x = torch.relu(layer(x))
        return self.out(x).squeeze(-1)


# ----------------------------------------------------------------------------- update formulas
def td_target(r, done, q_next, gamma):
    """y = r + γ (1 − done) Q'(s', μ'(s')) (eq 2.31, Algorithm 1); done = *terminated* only.

    ``gamma`` may be a number or, for n-step rows, each row's own γ^m. A terminated transition
    has no future, y = r. Truncated (time-limit) transitions must be passed with done = 0: the
    state is not terminal and its value is still bootstrapped. Works on torch tensors and numpy
    arrays alike.
    """
    return r + gamma * (1.0 - done) * q_next


def twin_min(q1, q2, weight: float = 1.0):
    """TD3's clipped double-Q: the smaller of the two target critics' values, per row; with
    ``weight`` β < 1, β·min + (1 − β)·mean (WD3, He & Hou 2020; β = 1 is TD3, 0 the plain mean)."""
    low = torch.minimum(q1, q2)
    return low if weight == 1.0 else weight * low + (1.0 - weight) * 0.5 * (q1 + q2)


def smoothed_target_action(a_next: torch.Tensor, sigma: float, clip: float, gen: torch.Generator | None = None):
    """TD3 target-policy smoothing: μ'(s') + clip(ε, −c, c), ε ~ N(0, σ²), then clipped to [−1, 1]."""
    if sigma == 0:
        return a_next
    eps = torch.randn(a_next.shape, generator=gen) * sigma
    return (a_next + eps.clamp(-clip, clip)).clamp(-1.0, 1.0)


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """θ' ← τ θ + (1 − τ) θ' for every parameter (eq 2.34)."""
    for t, s in zip(target.parameters(), source.parameters()):
        t.mul_(1.0 - tau).add_(s, alpha=tau)


def n_step_rows(rewards, terminated: bool, gamma: float, n: int):
    """n-step targets of one episode's rewards r_0 … r_{T−1} (the last step terminated or not).

    Returns, per step t, ``(R_t, j_t, g_t, done_t)``: R_t = Σ_{k=0}^{m−1} γ^k r_{t+k} with
    m = min(n, T − t); the bootstrap observation is the next-observation of step j_t = t + m − 1;
    g_t = γ^m; done_t = terminated and j_t is the last step (only then is there no bootstrap).
    """
    T = len(rewards)
    out = []
    for t in range(T):
        m = min(n, T - t)
        R = sum(gamma ** k * float(rewards[t + k]) for k in range(m))
        j = t + m - 1
        out.append((R, j, gamma ** m, bool(terminated and j == T - 1)))
    return out


# ----------------------------------------------------------------------------- replay
class ReplayBuffer:
    """R^RB: a ring of preallocated numpy arrays; the oldest transitions go first when full.

    Each row holds (s, a, R, s', done, γ^m): R and γ^m are the n-step return and the discount of
    its bootstrap (γ for a one-step row). Each row also holds ``is_demo`` (flown by a
    demonstrator) and ``demo_act`` (the demonstrator's own action, the behaviour-cloning target;
    = ``act`` unless given). Demo rows age out of the ring like any other.
    """
    COLUMNS = ("obs", "act", "rew", "next_obs", "done", "discount", "is_demo", "demo_act")

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, gamma: float = 0.99):
        self.capacity = capacity
        self.gamma = gamma                  # the discount of a one-step row (add without ``discount``)
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.act = np.zeros((capacity, act_dim), dtype=np.float32)
        self.rew = np.zeros(capacity, dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.done = np.zeros(capacity, dtype=np.float32)        # 1 = terminated (no bootstrap)
        self.discount = np.zeros(capacity, dtype=np.float32)    # γ^m of the bootstrap
        self.is_demo = np.zeros(capacity, dtype=bool)           # flown by a demonstrator
        self.demo_act = np.zeros((capacity, act_dim), dtype=np.float32)   # the demonstrator's action
        self.ptr = 0       # next row to write
        self.size = 0      # valid rows
        self._demo_rows: np.ndarray | None = None   # sorted demo row indices; None = to recompute

    def add(self, obs, act, rew: float, next_obs, terminated: bool, demo: bool = False, demo_act=None,
            discount: float | None = None) -> None:
        i = self.ptr
        self.obs[i], self.act[i], self.rew[i] = obs, act, rew
        self.next_obs[i], self.done[i] = next_obs, float(terminated)
        self.discount[i] = self.gamma if discount is None else discount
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
        """(obs, act, rew, next_obs, done, discount, is_demo, demo_act) of rows ``idx``."""
        return tuple(getattr(self, k)[idx] for k in self.COLUMNS)

    def sample(self, batch: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        """``batch`` rows drawn uniformly (with replacement): (obs, act, rew, next_obs, done, discount)."""
        return self.rows(self.sample_indices(batch, rng))[:6]

    def __len__(self) -> int:
        return self.size

    def state_dict(self) -> dict:
        """Valid rows only, as torch tensors (so checkpoints load with ``weights_only=True``)."""
        n = self.size
        return {"capacity": self.capacity, "ptr": self.ptr, "size": n,
                **{k: torch.from_numpy(getattr(self, k)[:n].copy()) for k in self.COLUMNS}}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict`; rows from files without a discount column are one-step (γ)."""
        if state["capacity"] != self.capacity or state["obs"].shape[1:] != self.obs.shape[1:] \
                or state["act"].shape[1:] != self.act.shape[1:]:
            raise ValueError(f"replay buffer of capacity {state['capacity']}, obs {tuple(state['obs'].shape[1:])}, "
                             f"act {tuple(state['act'].shape[1:])} does not fit capacity {self.capacity}, "
                             f"obs {self.obs.shape[1:]}, act {self.act.shape[1:]}")
        n = state["size"]
        cols = {"is_demo": torch.zeros(n, dtype=torch.bool), "demo_act": state["act"],
                "discount": torch.full((n,), self.gamma, dtype=torch.float32), **state}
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


class PinkNoise:
    """Pink (1/f) noise, σ times a unit-variance sequence per episode and action dimension whose
    power falls as 1/f (Eberhard et al. 2023, "Pink noise is all you need"): between white
    Gaussian noise (no memory) and a random walk, it holds a push for a while at every time scale
    up to the episode, so the behaviour tries *sustained* deviations (keep accelerating, keep
    tilting), which a one-step deviation of white noise cannot show the critic.

    A sequence of ``horizon`` steps is drawn at each ``reset()`` (and when one runs out) by
    spectral synthesis: complex Gaussian amplitudes scaled by f^(−1/2) (power ∝ 1/f), the lowest
    frequency 1/horizon, the zero frequency left out, inverse real FFT, then scaled to unit
    variance per dimension (exactly, over the sequence). ``horizon`` >= 4 (DDPGConfig.pink_horizon
    is validated so).
    """

    def __init__(self, size: int, rng: np.random.Generator, sigma: float = 0.1, horizon: int = 200):
        self.size, self.sigma, self.rng, self.horizon = size, sigma, rng, horizon
        self._seq = np.zeros((0, size))
        self._i = 0

    def _draw(self) -> np.ndarray:
        n = self.horizon
        f = np.fft.rfftfreq(n)[1:]                         # 1/n ... 1/2 (cycles per step)
        amp = f ** -0.5
        spec = amp[:, None] * (self.rng.standard_normal((len(f), self.size))
                               + 1j * self.rng.standard_normal((len(f), self.size)))
        x = np.fft.irfft(np.vstack([np.zeros((1, self.size)), spec]), n=n, axis=0)
        x -= x.mean(axis=0)
        return x / x.std(axis=0)

    def reset(self) -> None:
        self._seq, self._i = self._draw(), 0

    def __call__(self) -> np.ndarray:
        if self._i >= len(self._seq):
            self.reset()
        x = self._seq[self._i]
        self._i += 1
        return self.sigma * x

    def state_dict(self) -> dict:
        return {"sigma": self.sigma, "seq": self._seq.tolist(), "i": self._i}

    def load_state_dict(self, state: dict) -> None:
        self.sigma = float(state["sigma"])
        self._seq = np.asarray(state.get("seq", []), dtype=np.float64).reshape(-1, self.size)
        self._i = int(state.get("i", 0))


# ----------------------------------------------------------------------------- the learner
class DDPG:
    """DDPG (``cfg.algorithm == "ddpg"``) or TD3 (``"td3"``) on obs_dim → act_dim; see the module docstring."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: DDPGConfig, seed: int = 0):
        cfg.validate()
        torch.set_num_threads(cfg.torch_threads)
        self.cfg, self.obs_dim, self.act_dim, self.seed = cfg, obs_dim, act_dim, seed
        gen = torch.Generator().manual_seed(seed)
        self.actor = Actor(obs_dim, act_dim, cfg.actor_hidden, gen)
        self.critics = [Critic(obs_dim, act_dim, cfg.critic_hidden, gen, cfg.critic_action_layer)
                        for _ in range(2 if cfg.twin else 1)]
        self.actor_target = copy.deepcopy(self.actor)
        self.critic_targets = [copy.deepcopy(c) for c in self.critics]
        self._actor_opt = self._critic_opt = None      # made at first use (see actor_opt)
        self.replay = ReplayBuffer(obs_dim, act_dim, cfg.replay_size, cfg.gamma)
        noise_seq, warmup_seq, replay_seq = np.random.SeedSequence(seed).spawn(3)
        self.rngs = {"noise": np.random.default_rng(noise_seq), "warmup": np.random.default_rng(warmup_seq),
                     "replay": np.random.default_rng(replay_seq)}
        self.torch_gen = torch.Generator().manual_seed(seed + 1)   # target-policy smoothing noise
        self.noise = self.make_noise(self.rngs["noise"])
        self.env_steps = 0        # transitions observed
        self.updates = 0          # critic updates done (pretrain() steps not included)
        self.actor_updates = 0    # actor updates done
        self.rl_start_update = 0  # self.updates when the last pretrain() ended: actor delay and λ_BC count from here
        self.pretrain_steps = 0   # pretrain() steps done (agent/demos.py)
        self.exploring = True     # set_exploration(False): the thesis's noise-off phase
        self._obs_t = torch.zeros(obs_dim)   # reused input buffer of the single-observation forward

    @property
    def flying_actor(self) -> Actor:
        """The actor that flies the noise-free policy: μ, or its Polyak average μ' (``fly_target_actor``)."""
        return self.actor_target if self.cfg.fly_target_actor else self.actor

    # The optimizers are made at their first use: building one imports torch._dynamo (~2 s here),
    # which a pilot that only flies (agent-fly, a Ray worker) never needs.
    @property
    def actor_opt(self) -> torch.optim.Adam:
        if self._actor_opt is None:
            self._actor_opt = torch.optim.Adam(self.actor.parameters(), lr=self.cfg.actor_lr)
        return self._actor_opt

    @property
    def critic_opt(self) -> torch.optim.Adam:
        if self._critic_opt is None:
            self._critic_opt = torch.optim.Adam([p for c in self.critics for p in c.parameters()],
                                                lr=self.cfg.critic_lr, weight_decay=self.cfg.critic_weight_decay)
        return self._critic_opt

    @actor_opt.setter
    def actor_opt(self, opt: torch.optim.Optimizer) -> None:
        self._actor_opt = opt

    @critic_opt.setter
    def critic_opt(self, opt: torch.optim.Optimizer) -> None:
        self._critic_opt = opt

    # the names of Algorithm 1 (one critic), kept for DDPG readers and old callers
    @property
    def critic(self) -> Critic:
        return self.critics[0]

    @critic.setter
    def critic(self, net: nn.Module) -> None:
        self.critics[0] = net

    @property
    def critic_target(self) -> Critic:
        return self.critic_targets[0]

    @critic_target.setter
    def critic_target(self, net: nn.Module) -> None:
        self.critic_targets[0] = net

    # --- acting ---------------------------------------------------------------------------------
    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        """Action in [−1, 1]^act_dim: μ(s) (+ noise if exploring; uniform random during a uniform warm-up)."""
        if explore and self.env_steps < self.cfg.warmup_steps and self.cfg.warmup == "uniform":
            return self.rngs["warmup"].uniform(-1.0, 1.0, self.act_dim)
        self._obs_t.copy_(torch.from_numpy(np.asarray(obs, dtype=np.float32)))
        with torch.inference_mode():
            a = self.actor(self._obs_t).numpy().astype(np.float64)
        if explore and self.noise_active:
            self.noise.sigma = self.current_sigma
            a = np.clip(a + self.noise(), -1.0, 1.0)     # eq 2.35
        return a

    def make_noise(self, rng: np.random.Generator):
        """A new exploration noise process of the config's kind, drawing from ``rng`` (one per vehicle)."""
        c = self.cfg
        if c.noise == "ou":
            return OUNoise(self.act_dim, rng, c.ou_theta, c.noise_sigma, c.ou_mu, c.ou_dt)
        if c.noise == "pink":
            return PinkNoise(self.act_dim, rng, c.noise_sigma, c.pink_horizon)
        return GaussianNoise(self.act_dim, rng, c.noise_sigma)

    def act_rows(self, obs: np.ndarray, explore: bool = True, noises=None) -> np.ndarray:
        """:meth:`act` for a batch of vehicles (n × obs_dim): one batched forward
        (:meth:`Actor.act_rows`), then each row's own noise process ``noises[k]`` (default: this
        agent's one, for one row); the uniform warm-up draws all rows at once."""
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim)
        if explore and self.env_steps < self.cfg.warmup_steps and self.cfg.warmup == "uniform":
            return self.rngs["warmup"].uniform(-1.0, 1.0, (len(obs), self.act_dim))
        a = self.actor.act_rows(obs)
        if explore and self.noise_active:
            sigma = self.current_sigma
            for k, noise in enumerate(noises if noises is not None else [self.noise]):
                noise.sigma = sigma
                a[k] = np.clip(a[k] + noise(), -1.0, 1.0)     # eq 2.35
        return a

    @property
    def noise_active(self) -> bool:
        off = self.cfg.noise_off_after_steps
        return self.exploring and (off is None or self.env_steps < off)

    @property
    def current_sigma(self) -> float:
        """The exploration noise's σ now (linear from noise_sigma to noise_sigma_final)."""
        c = self.cfg
        return c.noise_sigma + self._decayed * (c.noise_sigma_final - c.noise_sigma)

    @property
    def current_target_noise(self) -> float:
        """The target smoothing's σ now (linear from target_noise to target_noise_final, if set)."""
        c = self.cfg
        if c.target_noise_final is None:
            return c.target_noise
        return c.target_noise + self._decayed * (c.target_noise_final - c.target_noise)

    @property
    def _decayed(self) -> float:
        """How far the noise schedules have gone: 0 at the start, 1 from noise_decay_steps on."""
        n = self.cfg.noise_decay_steps
        return 0.0 if n == 0 else min(1.0, self.env_steps / n)

    def reset_noise(self) -> None:
        """Start a new noise process (each episode, Algorithm 1)."""
        self.noise.reset()

    def set_exploration(self, on: bool) -> None:
        """Switch exploration noise on/off for ``act(explore=True)`` (thesis §4 turned it off late)."""
        self.exploring = bool(on)

    # --- storing --------------------------------------------------------------------------------
    def observe(self, obs, action, reward: float, next_obs, terminated: bool, demo: bool = False,
                demo_action=None, discount: float | None = None) -> None:
        """Store (s, a, r, s', terminated, discount) in R^RB; ``terminated`` False on truncation
        (module docstring); ``discount`` γ^m of an n-step row (default γ: a one-step row).

        ``demo``: flown by a demonstrator; ``demo_action`` its own (e.g. noise-free) action in s,
        the behaviour-cloning target (default: ``action``).
        """
        self.replay.add(obs, action, reward, next_obs, terminated, demo, demo_action, discount)
        self.env_steps += 1

    def observe_episode(self, obs, actions, rewards, next_obs, terminated: bool, demo: bool = False,
                        demo_actions=None):
        """Store one finished episode as ``cfg.n_step`` rows (:func:`n_step_rows`) and run the
        updates its steps owe (:meth:`maybe_update` after each row, as if stored step by step);
        returns the list of loss dicts of the update rounds that ran."""
        logs = []
        for t, (R, j, g, done) in enumerate(n_step_rows(rewards, terminated, self.cfg.gamma, self.cfg.n_step)):
            self.observe(obs[t], actions[t], R, next_obs[j], done, demo,
                         None if demo_actions is None else demo_actions[t], discount=g)
            if not demo:
                losses = self.maybe_update()
                if losses:
                    logs.append(losses)
        return logs

    # --- learning -------------------------------------------------------------------------------
    def maybe_update(self) -> dict | None:
        """Run the update round the schedule asks for now; its mean losses, or None if none ran."""
        c = self.cfg
        if self.env_steps <= c.warmup_steps or len(self.replay) < c.batch_size or self.env_steps % c.update_every:
            return None
        logs = [self.update() for _ in range(c.gradient_steps)]
        keys = dict.fromkeys(k for d in logs for k in d)     # actor keys are absent on critic-only updates
        return {k: float(np.mean([d[k] for d in logs if k in d])) for k in keys}

    def target_q(self, next_obs: torch.Tensor) -> torch.Tensor:
        """Q'(s', a') with a' = μ'(s') (smoothed for TD3), the minimum over the twin target critics."""
        a_next = smoothed_target_action(self.actor_target(next_obs), self.current_target_noise,
                                        self.cfg.target_noise_clip, self.torch_gen)
        qs = [c(next_obs, a_next) for c in self.critic_targets]
        return qs[0] if len(qs) == 1 else twin_min(*qs, weight=self.cfg.twin_min_weight)

    def critic_step(self, obs, act, rew, next_obs, done, discount) -> tuple[torch.Tensor, float]:
        """One Adam step on L(θ^Q) = 1/N Σ_i (Q_i(s,a) − y)² summed over the critic(s) (eq 2.30),
        y from the targets (eq 2.31); returns (Q_1(s,a), L)."""
        with torch.no_grad():
            y = td_target(rew, done, self.target_q(next_obs), discount)
        qs = [c(obs, act) for c in self.critics]
        loss = sum(torch.mean((q - y) ** 2) for q in qs)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        return qs[0], loss.item()

    def actor_objective(self, obs, a_pi, q_pi, batch) -> tuple[torch.Tensor, dict]:
        """The actor's loss, −mean Q_1(s, μ(s)) (eq 2.33); agent/demos.py adds its BC term here."""
        return -q_pi.mean(), {}

    def caps_terms(self, obs, a_pi, next_obs) -> tuple[torch.Tensor, dict]:
        """CAPS smoothness (Mysore et al. 2021, "Regularizing action policies for smooth control"):
        λ_T mean ‖μ(s) − μ(s')‖₂ + λ_S mean ‖μ(s) − μ(s̃)‖₂ with s̃ = s + N(0, caps_sigma²).

        Why: without it the actor learns to chatter — consecutive decisions flip thrust and moment
        between large opposite values (docs/learning.md) — which averages the thrust down and caps
        the tilt it can hold. s' is the successor the replay row stores (n decisions on with n-step
        rows): a flip every decision still differs there. Only the actor's gradient sees these
        terms; the critic and the reward are unchanged."""
        c = self.cfg
        loss, logs = torch.zeros(()), {}
        if c.caps_temporal:
            d_t = torch.linalg.vector_norm(a_pi - self.actor(next_obs), dim=1).mean()
            loss, logs["caps_temporal"] = loss + c.caps_temporal * d_t, d_t.item()
        if c.caps_spatial:
            noisy = obs + c.caps_sigma * torch.randn(obs.shape, generator=self.torch_gen)
            d_s = torch.linalg.vector_norm(a_pi - self.actor(noisy), dim=1).mean()
            loss, logs["caps_spatial"] = loss + c.caps_spatial * d_s, d_s.item()
        return loss, logs

    def update(self) -> dict:
        """One update: critic(s) (eq 2.30/2.31); every ``policy_delay``-th one also the actor
        (eq 2.33) and the targets (eq 2.34). The logged ``actor_loss`` is −mean Q_1(s, μ(s))."""
        c = self.cfg
        idx = self.replay.sample_indices(c.batch_size, self.rngs["replay"], c.demo_fraction)
        batch = [torch.from_numpy(x) for x in self.replay.rows(idx)]
        obs, act, rew, next_obs, done, discount = batch[:6]
        q, critic_loss = self.critic_step(obs, act, rew, next_obs, done, discount)
        logs = {"critic_loss": critic_loss, "q_mean": q.mean().item()}
        if (self.updates + 1) % c.policy_delay == 0:
            if self.updates - self.rl_start_update < c.actor_delay_updates:
                with torch.no_grad():
                    logs["actor_loss"] = -self.critic(obs, self.actor(obs)).mean().item()
            else:
                a_pi = self.actor(obs)
                q_pi = self.critic(obs, a_pi)
                loss, extra = self.actor_objective(obs, a_pi, q_pi, batch)
                if c.caps_temporal or c.caps_spatial:
                    caps, caps_logs = self.caps_terms(obs, a_pi, next_obs)
                    loss, extra = loss + caps, {**extra, **caps_logs}
                self.actor_opt.zero_grad(set_to_none=True)
                loss.backward()
                self.actor_opt.step()
                self.actor_updates += 1
                logs.update(actor_loss=-q_pi.mean().item(), **extra)
            for target, source in zip(self.critic_targets, self.critics):
                soft_update(target, source, c.tau)
            soft_update(self.actor_target, self.actor, c.tau)
        self.updates += 1
        return logs

    # --- checkpoints ----------------------------------------------------------------------------
    def networks(self) -> dict[str, nn.Module]:
        """The networks by their checkpoint names: actor, actor_target, critic, critic_target and,
        for TD3, critic2, critic2_target."""
        nets = {"actor": self.actor, "actor_target": self.actor_target}
        for i, (net, target) in enumerate(zip(self.critics, self.critic_targets)):
            name = "critic" if i == 0 else f"critic{i + 1}"
            nets[name], nets[name + "_target"] = net, target
        return nets

    def state_dict(self, include_replay: bool = False) -> dict:
        """Everything needed to resume: weights, targets, optimizers, noise, RNGs, counters (+ replay)."""
        state = {
            "format": checkpoint.CHECKPOINT_FORMAT, "obs_dim": self.obs_dim, "act_dim": self.act_dim,
            "seed": self.seed, "config": dataclasses.asdict(self.cfg),
            **{name: net.state_dict() for name, net in self.networks().items()},
            "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
            "noise": self.noise.state_dict(),
            "rngs": {k: g.bit_generator.state for k, g in self.rngs.items()},
            "torch_gen": self.torch_gen.get_state(),
            "env_steps": self.env_steps, "updates": self.updates, "actor_updates": self.actor_updates,
            "exploring": self.exploring, "rl_start_update": self.rl_start_update,
            "pretrain_steps": self.pretrain_steps,
            "replay": self.replay.state_dict() if include_replay else None,
        }
        return state

    def load_state_dict(self, state: dict, source: str = "state", acting: bool = False) -> None:
        """Restore :meth:`state_dict`; CheckpointError (naming ``source``) if it does not fit this agent.
        ``acting``: only what flying needs (no optimizers, no replay buffer)."""
        if not isinstance(state, dict) or state.get("format") not in checkpoint.READABLE_FORMATS:
            found = state.get("format") if isinstance(state, dict) else type(state).__name__
            raise CheckpointError(f"{source}: not a DDPG checkpoint (format {found!r}, "
                                  f"expected {checkpoint.CHECKPOINT_FORMAT!r})")
        for key, mine in (("obs_dim", self.obs_dim), ("act_dim", self.act_dim)):
            if state.get(key) != mine:
                raise CheckpointError(f"{source}: incompatible checkpoint: {key} {state.get(key)} in the file, "
                                      f"{mine} expected by this agent")
        for key in ("actor_hidden", "critic_hidden", "algorithm"):
            theirs = state["config"].get(key, "ddpg" if key == "algorithm" else ())
            theirs = theirs if isinstance(theirs, str) else tuple(theirs)
            mine = getattr(self.cfg, key)
            if theirs != mine:
                raise CheckpointError(f"{source}: incompatible checkpoint: {key} {theirs} in the file, "
                                      f"{mine} expected by this agent")
        try:
            nets = dict(self.networks())
            if not acting:
                nets.update(actor_opt=self.actor_opt, critic_opt=self.critic_opt)
            for name, obj in nets.items():
                obj.load_state_dict(state[name])
            self.noise.load_state_dict(state["noise"])
            for k, g in self.rngs.items():
                g.bit_generator.state = state["rngs"][k]
            if "torch_gen" in state:
                self.torch_gen.set_state(state["torch_gen"])
            if state.get("replay") is not None and not acting:
                self.replay.load_state_dict(state["replay"])
            self.env_steps, self.updates = int(state["env_steps"]), int(state["updates"])
            self.actor_updates = int(state.get("actor_updates", self.updates))   # /1 files: one per update
            self.exploring = bool(state["exploring"])
            self.rl_start_update = int(state.get("rl_start_update", 0))
            self.pretrain_steps = int(state.get("pretrain_steps", 0))
        except (KeyError, ValueError, RuntimeError, TypeError) as e:
            raise CheckpointError(f"{source}: incompatible or damaged checkpoint: {e}") from None

    def save(self, path: str | os.PathLike, include_replay: bool = False, extra: dict | None = None) -> None:
        """Write a checkpoint atomically (agent/checkpoint.py). ``extra``: the caller's own data
        (plain values and tensors: e.g. the observation builder's ``state_dict()``, the task
        config), returned by :meth:`load`."""
        state = self.state_dict(include_replay)
        state["extra"] = extra or {}
        checkpoint.write_atomic(state, path)

    @staticmethod
    def read_checkpoint(path: str | os.PathLike) -> dict:
        """The checkpoint's contents; CheckpointError naming the file if it is missing, corrupt or truncated."""
        return checkpoint.read(path)

    def load(self, path: str | os.PathLike) -> dict:
        """Restore a checkpoint written by :meth:`save` into this agent; returns its ``extra`` dict."""
        state = self.read_checkpoint(path)
        self.load_state_dict(state, source=str(path))
        return state.get("extra", {})

    @classmethod
    def config_of(cls, state: dict, path) -> DDPGConfig:
        """The learner config a checkpoint was written with (keys added since take their
        Algorithm-1 defaults, so /1 files rebuild the learner that wrote them)."""
        try:
            return config.from_dict(DDPGConfig, state["config"], "agent")
        except (KeyError, TypeError, ValueError, config.ConfigError) as e:
            raise CheckpointError(f"{path}: incompatible checkpoint: {e}") from None

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, acting: bool = False) -> tuple["DDPG", dict]:
        """A new agent built from the checkpoint's own dims and config, restored; and its ``extra``.
        A checkpoint that used demonstrations comes back as agent/demos.py's learner. ``acting``:
        restored to fly only (agent-fly): no optimizer states, no replay buffer."""
        state = cls.read_checkpoint(path)
        cfg = cls.config_of(state, path)
        from agent.demos import learner_class
        klass = learner_class(cfg) if cls is DDPG else cls
        try:
            agent = klass(int(state["obs_dim"]), int(state["act_dim"]), cfg, int(state.get("seed", 0)))
        except (KeyError, TypeError, ValueError) as e:
            raise CheckpointError(f"{path}: incompatible checkpoint: {e}") from None
        agent.load_state_dict(state, source=str(path), acting=acting)
        return agent, state.get("extra", {})
