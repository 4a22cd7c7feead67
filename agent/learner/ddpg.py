"""DDPG and TD3, the learner (thesis §2.5, Algorithm 1; Lillicrap et al. 2016; Fujimoto et al. 2018).

Its loop per control step is::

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

n-step returns (``n_step``, agent/learner/replay.py): the TD target bootstraps with each row's
own γ^m, and a terminated end cuts it (done = 1). m = 1 is the ordinary one-step transition.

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

Learning from demonstrations is an extension beside this module (agent/learner/demos.py); this
learner only offers it the hooks: demo rows in the replay (``is_demo``, ``demo_act``,
``demo_fraction`` of each batch) and :meth:`DDPG.actor_objective`. Checkpoint files are read
and written by agent/learner/checkpoint.py; agent/learner/make.py rebuilds a learner from one.
"""
from __future__ import annotations

import copy
import dataclasses
import os

import numpy as np
import torch
from torch import nn

from agent.learner import checkpoint
from agent.learner.checkpoint import CheckpointError
from agent.learner.config import DDPGConfig
from agent.learner.networks import Actor, Critic
from agent.learner.noise import GaussianNoise, OUNoise, PinkNoise
from agent.learner.replay import ReplayBuffer, n_step_rows
from agent.learner.targets import smoothed_target_action, soft_update, td_target, twin_min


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
        self.pretrain_steps = 0   # pretrain() steps done (agent/learner/demos.py)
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
        """The actor's loss, −mean Q_1(s, μ(s)) (eq 2.33); agent/learner/demos.py adds its BC term here."""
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
        """Write a checkpoint atomically (agent/learner/checkpoint.py). ``extra``: the caller's own data
        (plain values and tensors: e.g. the observation builder's ``state_dict()``, the task
        config), returned by :meth:`load`."""
        state = self.state_dict(include_replay)
        state["extra"] = extra or {}
        checkpoint.write_atomic(state, path)

    def load(self, path: str | os.PathLike) -> dict:
        """Restore a checkpoint written by :meth:`save` into this agent; returns its ``extra`` dict."""
        state = checkpoint.read(path)
        self.load_state_dict(state, source=str(path))
        return state.get("extra", {})
