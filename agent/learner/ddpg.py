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

The schedule (``update_every``, ``gradient_steps``, ``policy_delay``): a round of
``gradient_steps`` critic updates at every env step divisible by ``update_every`` once the
warm-up is over and the replay holds a batch; the actor and the targets every ``policy_delay``-th
critic update. ``update_every: 10`` with ``policy_delay: 2`` is Learning to Fly's ratio (one
critic update per 10 env steps, one actor update per 20). Rows stored many at a time (N vehicles,
:meth:`DDPG.observe_rows`, the clock counting the env steps flown) owe what the same rows stored one by one would; :meth:`DDPG.maybe_update`
runs what is owed.

Seeds side by side (``seeds=[41, 42, …]``): K independent learners in one, their networks members
of the stacked ones (agent/learner/networks.py), each with its own replay, noise, random streams,
losses and checkpoint; one update round updates all K with one batched op a layer. A seed's
gradients come from its own loss only and Adam is elementwise, so no seed's data reaches another
(tests/test_ddpg_seeds.py).

Everything is numpy at the boundary (float32 observations, float64 or float32 actions) and
deterministic for a seed: the networks are initialised from a torch Generator seeded with it,
and the noise, the warm-up actions and the replay sampling draw from numpy Generators spawned
from it. ``torch.set_num_threads(cfg.torch_threads)`` is applied at construction (a process-wide
setting): on the shared 2-core VM two threads made updates 7-10x *slower* than one (bench/bench_ddpg.py).

The pass curriculum (``curriculum_pass_penalty`` w, ``curriculum_steps`` [s0, s1]; Learning to
Fly's curriculum of penalty weights, Eschmann et al. 2024): a pass that misses the target
(agent.mdp.rewards.passed_of) is the evaluation's failure, which training, without the
divergence rule, lets the pilot turn back from. Charged from the start it taught the pilots to
keep away (docs/learning.md, Search 2e); here its weight is 0 until s0 env steps, rises linearly
to w at s1 and stays there, and every update charges it to every row it samples, old rows
included (R − w(t)·P, agent/learner/replay.py): the replay's rewards are recomputed, not only
the new ones.

Learning from demonstrations is an extension beside this module (agent/learner/demos.py); this
learner only offers it the hooks: demo rows in the replay (``is_demo``, ``demo_act``,
``demo_fraction`` of each batch) and :meth:`DDPG.actor_objective`. Checkpoint files are read
and written by agent/learner/checkpoint.py; agent/learner/make.py rebuilds a learner from one.

Over 500 lines on purpose: the learner's update read top to bottom, CleanRL-style, with the
many-seed stacking beside it; its formulas (targets.py), networks, replay and noise are modules of their own.
"""
from __future__ import annotations

import copy
import dataclasses
import os

import numpy as np
import torch

from agent.learner import checkpoint
from agent.learner.checkpoint import CheckpointError
from agent.learner.config import DDPGConfig
from agent.learner.networks import Actor, Critics
from agent.learner.noise import GaussianNoise, OUNoise, PinkNoise
from agent.learner.replay import ReplayBuffer, n_step_rows
from agent.learner.targets import smoothed_target_action, soft_update, td_target, twin_min

class DDPG:
    """DDPG (``cfg.algorithm == "ddpg"``) or TD3 (``"td3"``) on obs_dim → act_dim; see the module docstring.

    ``seeds``: K independent learners side by side (default: the one ``seed``). Each has its own
    networks (members of the stacked ones), replay buffer, noise, random streams and checkpoint;
    they share only the update's ops. Tensors inside carry a leading axis K.
    """

    def __init__(self, obs_dim: int, act_dim: int, cfg: DDPGConfig, seed: int = 0, seeds=None):
        cfg.validate()
        torch.set_num_threads(cfg.torch_threads)
        self.seeds = [int(s) for s in (seeds if seeds is not None else [seed])]
        if not self.seeds:
            raise ValueError("at least one seed")
        self.cfg, self.obs_dim, self.act_dim, self.seed = cfg, obs_dim, act_dim, self.seeds[0]
        K, C = len(self.seeds), (2 if cfg.twin else 1)
        self.K, self.C = K, C
        gens = [torch.Generator().manual_seed(s) for s in self.seeds]
        self.actor = Actor(obs_dim, act_dim, cfg.actor_hidden, gens)
        self.critic = Critics(obs_dim, act_dim, cfg.critic_hidden, gens, C, cfg.critic_action_layer)
        self.actor_target = copy.deepcopy(self.actor)
        self.critic_target = copy.deepcopy(self.critic)
        self._actor_opt = self._critic_opt = None      # made at first use (see actor_opt)
        self.replays = [ReplayBuffer(obs_dim, act_dim, cfg.replay_size, cfg.gamma) for _ in self.seeds]
        self.seed_rngs = []
        for s in self.seeds:
            noise_seq, warmup_seq, replay_seq = np.random.SeedSequence(s).spawn(3)
            self.seed_rngs.append({"noise": np.random.default_rng(noise_seq), "warmup": np.random.default_rng(warmup_seq),
                                   "replay": np.random.default_rng(replay_seq)})
        self.torch_gens = [torch.Generator().manual_seed(s + 1) for s in self.seeds]   # target-policy smoothing
        self.noises = [self.make_noise(r["noise"]) for r in self.seed_rngs]
        self._steps = 0           # transitions observed per seed (the schedule's clock)
        self.updates = 0          # critic updates done (pretrain() steps not included)
        self.actor_updates = 0    # actor updates done
        self.updates_owed = 0     # updates the schedule asks for and maybe_update has not run yet
        self.rl_start_update = 0  # self.updates when the last pretrain() ended: actor delay and λ_BC count from here
        self.pretrain_steps = 0   # pretrain() steps done (agent/learner/demos.py)
        self.exploring = True     # set_exploration(False): the thesis's noise-off phase
        self._obs_t = torch.zeros(obs_dim)   # reused input buffer of the single-observation forward

    # one learner's names (seed 0)
    @property
    def replay(self) -> ReplayBuffer:
        return self.replays[0]

    @property
    def rngs(self) -> dict:
        return self.seed_rngs[0]

    @property
    def torch_gen(self) -> torch.Generator:
        return self.torch_gens[0]

    @property
    def noise(self):
        return self.noises[0]

    @property
    def env_steps(self) -> int:
        """Transitions observed (per seed)."""
        return self._steps

    @env_steps.setter
    def env_steps(self, n: int) -> None:
        self._steps = int(n)

    @property
    def pass_weight(self) -> float:
        """w(t) of the pass curriculum now (module docstring): 0 before curriculum_steps[0] env
        steps, curriculum_pass_penalty from curriculum_steps[1], linear between."""
        w, (s0, s1) = self.cfg.curriculum_pass_penalty, self.cfg.curriculum_steps
        if not w or self._steps <= s0:
            return 0.0
        return w if self._steps >= s1 else w * (self._steps - s0) / (s1 - s0)

    @property
    def flying_actor(self) -> Actor:
        """The actor that flies the noise-free policy: μ, or its Polyak average μ' (``fly_target_actor``)."""
        return self.actor_target if self.cfg.fly_target_actor else self.actor

    # The optimizers are made at their first use: building one imports torch._dynamo (~2 s here),
    # which a pilot that only flies (agent-fly, a Ray worker) never needs. Adam is elementwise, so
    # one Adam over the stacked parameters is K·C independent Adams (and fused: one op a step).
    @property
    def actor_opt(self) -> torch.optim.Adam:
        if self._actor_opt is None:
            self._actor_opt = torch.optim.Adam(self.actor.parameters(), lr=self.cfg.actor_lr, **ADAM)
        return self._actor_opt

    @property
    def critic_opt(self) -> torch.optim.Adam:
        if self._critic_opt is None:
            self._critic_opt = torch.optim.Adam(self.critic.parameters(), lr=self.cfg.critic_lr,
                                                weight_decay=self.cfg.critic_weight_decay, **ADAM)
        return self._critic_opt

    @actor_opt.setter
    def actor_opt(self, opt: torch.optim.Optimizer) -> None:
        self._actor_opt = opt

    @critic_opt.setter
    def critic_opt(self, opt: torch.optim.Optimizer) -> None:
        self._critic_opt = opt

    # --- acting ---------------------------------------------------------------------------------
    def _uniform_warmup(self, explore: bool) -> bool:
        return explore and self.env_steps < self.cfg.warmup_steps and self.cfg.warmup == "uniform"

    def act(self, obs: np.ndarray, explore: bool = True) -> np.ndarray:
        """Action in [−1, 1]^act_dim: μ(s) (+ noise if exploring; uniform random during a uniform warm-up)."""
        if self._uniform_warmup(explore):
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
        """:meth:`act` for a batch of vehicles (n × obs_dim) of one learner: one forward, then each
        row's own noise process ``noises[k]`` (default: this agent's one, for one row); the
        uniform warm-up draws all rows at once."""
        obs = np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim)
        if self._uniform_warmup(explore):
            return self.rngs["warmup"].uniform(-1.0, 1.0, (len(obs), self.act_dim))
        with torch.inference_mode():
            a = self.actor(torch.from_numpy(obs)).numpy().astype(np.float64)
        if explore and self.noise_active:
            sigma = self.current_sigma
            for k, noise in enumerate(noises if noises is not None else [self.noise]):
                noise.sigma = sigma
                a[k] = np.clip(a[k] + noise(), -1.0, 1.0)     # eq 2.35
        return a

    def act_batch(self, obs: np.ndarray, explore: bool = True, noises=None) -> np.ndarray:
        """Actions of every seed's vehicles at once: obs [K, N, obs_dim] → [K, N, act_dim] float32,
        one batched forward of all K actors. Exploring, seed k's rows get its own noise: Gaussian
        drawn for all its rows at once from its noise stream, or ``noises[k][i]`` (one process per
        vehicle, e.g. OU) where given; a uniform warm-up draws from each seed's warm-up stream."""
        obs = np.asarray(obs, dtype=np.float32)
        K, N = obs.shape[0], obs.shape[1]
        if self._uniform_warmup(explore):
            return np.stack([r["warmup"].uniform(-1.0, 1.0, (N, self.act_dim)) for r in self.seed_rngs]).astype(np.float32)
        with torch.inference_mode():
            a = self.actor(torch.from_numpy(obs)).numpy()
        if explore and self.noise_active:
            sigma = self.current_sigma
            for k in range(K):
                if noises is None and self.cfg.noise == "gaussian":
                    eps = sigma * self.seed_rngs[k]["noise"].standard_normal((N, self.act_dim))
                else:
                    procs = noises[k] if noises is not None else [self.noises[k]] * N
                    for p in procs:
                        p.sigma = sigma
                    eps = np.stack([p() for p in procs])
                a[k] = np.clip(a[k] + eps, -1.0, 1.0)          # eq 2.35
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
        the behaviour-cloning target (default: ``action``). Demonstration rows make no update due.
        """
        self.replay.add(obs, action, reward, next_obs, terminated, demo, demo_action, discount)
        self._stored(1, demo)

    def observe_rows(self, rows: list[dict], demo: bool = False, demo_actions=None, steps: int | None = None) -> None:
        """Store each seed's rows at once: ``rows[k]`` a dict of arrays obs, act, rew, next_obs,
        done, discount (:class:`~agent.learner.replay.NStepRows`' output) for seed k; ``steps``:
        the env steps (transitions) each seed flew to make them (default: seed 0's rows). The
        updates they make due are owed (:meth:`maybe_update` runs them). With n-step rows a step's
        rows come up to n − 1 steps later, and at different times for different seeds: counting
        the steps flown keeps every seed on the schedule it has alone."""
        if len(rows) != self.K:
            raise ValueError(f"rows for {len(rows)} seeds, this learner has {self.K}")
        for buf, r in zip(self.replays, rows):
            buf.add_rows(r["obs"], r["act"], r["rew"], r["next_obs"], r["done"], r["discount"], demo, demo_actions,
                         r.get("passes"))
        self._stored(len(rows[0]["obs"]) if steps is None else steps, demo)

    def _stored(self, steps: int, demo: bool) -> None:
        """Advance the clock by ``steps`` env steps and owe the update rounds they make due: a round of
        ``gradient_steps`` updates at every env step s divisible by ``update_every`` once s is past
        the warm-up and the replay holds a batch (Algorithm 1 at update_every 1; L2F's one critic
        update per 10 steps at 10). Counted over the steps spanned, so rows stored many at a
        time (N vehicles) owe what the same rows stored one by one would."""
        c = self.cfg
        s0 = self._steps
        self._steps += steps
        s1 = self._steps
        if demo or s1 <= s0:
            return
        held = min(len(b) for b in self.replays)            # rows held after this store
        first = max(s0 + 1, c.warmup_steps + 1, s1 - (held - c.batch_size))   # first step that may update
        if first <= s1:
            self.updates_owed += c.gradient_steps * (s1 // c.update_every - (first - 1) // c.update_every)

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
    def maybe_update(self, limit: int | None = None) -> dict | None:
        """Run the updates owed (:meth:`_stored`), at most ``limit`` of them (the rest stay owed);
        their mean losses (per seed: lists, K > 1), or None."""
        n = self.updates_owed if limit is None else max(0, min(limit, self.updates_owed))
        self.updates_owed -= n
        if n == 0:
            return None
        logs = [self.update() for _ in range(n)]
        keys = dict.fromkeys(k for d in logs for k in d)     # actor keys are absent on critic-only updates
        out = {k: torch.stack([d[k] for d in logs if k in d]).float().mean(0).tolist() for k in keys}
        return out if self.K > 1 else {k: v[0] for k, v in out.items()}

    def sample(self, demo_fraction: float | None = None) -> dict:
        """A mini-batch of every seed from its own replay: named tensors [K, B, …] (one gather a
        seed); ``demo_fraction`` of it from demo rows (default: the config's)."""
        c = self.cfg
        frac = c.demo_fraction if demo_fraction is None else demo_fraction
        idx = [buf.sample_indices(c.batch_size, r["replay"], frac)
               for buf, r in zip(self.replays, self.seed_rngs)]
        rows = self.replays[0].batch(idx[0])[None] if self.K == 1 else \
            np.stack([buf.batch(i) for buf, i in zip(self.replays, idx)])
        batch = self.replay.columns(torch.from_numpy(rows))
        batch["is_demo"] = torch.from_numpy(np.stack([buf.is_demo[i] for buf, i in zip(self.replays, idx)]))
        return batch

    def target_q(self, next_obs: torch.Tensor) -> torch.Tensor:
        """Q'(s', a') [K, B] with a' = μ'(s') (smoothed for TD3): the twin target critics' minimum
        (β-mixed with their mean, ``twin_min_weight``), or the one target critic."""
        a_next = self.actor_target(next_obs)
        sigma = self.current_target_noise
        if sigma:
            z = torch.stack([torch.randn(a_next.shape[1:], generator=g) for g in self.torch_gens])
            a_next = smoothed_target_action(a_next, sigma, self.cfg.target_noise_clip, z)
        q = self.critic_target(next_obs, a_next)                    # [K, C, B]
        return twin_min(q[:, 0], q[:, 1], weight=self.cfg.twin_min_weight) if self.C == 2 else q[:, 0]

    def critic_step(self, b: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """One Adam step on L(θ^Q) = 1/N Σ_i (Q_c(s,a) − y)² summed over the critics c (eq 2.30),
        y from the targets (eq 2.31); returns (Q [K, C, B], L per seed [K])."""
        w = self.pass_weight
        with torch.no_grad():
            r = b["rew"] - w * b["passes"] if w else b["rew"]
            y = td_target(r, b["done"], self.target_q(b["next_obs"]), b["discount"])             # [K, B]
        q = self.critic(b["obs"], b["act"])                                                    # [K, C, B]
        loss = ((q - y.unsqueeze(1)) ** 2).mean(dim=2).sum(dim=1)                              # [K]
        self.critic_opt.zero_grad(set_to_none=True)
        loss.sum().backward()                # seed k's loss reaches seed k's members only
        self.critic_opt.step()
        return q.detach(), loss.detach()

    def actor_objective(self, b: dict, a_pi, q_pi) -> tuple[torch.Tensor, dict]:
        """The actor's loss per seed [K], −mean Q_1(s, μ(s)) (eq 2.33); agent/learner/demos.py adds its BC term here."""
        return -q_pi.mean(dim=1), {}

    def caps_terms(self, obs, a_pi, next_obs) -> tuple[torch.Tensor, dict]:
        """CAPS smoothness (Mysore et al. 2021, "Regularizing action policies for smooth control"):
        λ_T mean ‖μ(s) − μ(s')‖₂ + λ_S mean ‖μ(s) − μ(s̃)‖₂ with s̃ = s + N(0, caps_sigma²), per seed [K].

        Why: without it the actor learns to chatter — consecutive decisions flip thrust and moment
        between large opposite values (docs/learning.md) — which averages the thrust down and caps
        the tilt it can hold. s' is the successor the replay row stores (n decisions on with n-step
        rows): a flip every decision still differs there. Only the actor's gradient sees these
        terms; the critic and the reward are unchanged."""
        c = self.cfg
        loss, logs = torch.zeros(self.K), {}
        if c.caps_temporal:
            d_t = torch.linalg.vector_norm(a_pi - self.actor(next_obs), dim=-1).mean(dim=1)
            loss, logs["caps_temporal"] = loss + c.caps_temporal * d_t, d_t.detach()
        if c.caps_spatial:
            z = torch.stack([torch.randn(obs.shape[1:], generator=g) for g in self.torch_gens])
            d_s = torch.linalg.vector_norm(a_pi - self.actor(obs + c.caps_sigma * z), dim=-1).mean(dim=1)
            loss, logs["caps_spatial"] = loss + c.caps_spatial * d_s, d_s.detach()
        return loss, logs

    def update(self) -> dict:
        """One update of every seed: critic(s) (eq 2.30/2.31); every ``policy_delay``-th one also
        the actor (eq 2.33) and the targets (eq 2.34). Logs are per seed [K]; the logged
        ``actor_loss`` is −mean Q_1(s, μ(s))."""
        c = self.cfg
        b = self.sample()
        q, critic_loss = self.critic_step(b)
        logs = {"critic_loss": critic_loss, "q_mean": q[:, 0].mean(dim=1)}
        if (self.updates + 1) % c.policy_delay == 0:
            obs = b["obs"]
            if self.updates - self.rl_start_update < c.actor_delay_updates:
                with torch.no_grad():
                    logs["actor_loss"] = -self.critic(obs, self.actor(obs))[:, 0].mean(dim=1)
            else:
                a_pi = self.actor(obs)
                q_pi = self.critic(obs, a_pi, detach=True, first=True)[:, 0]     # Q_1; no gradient to the critics
                loss, extra = self.actor_objective(b, a_pi, q_pi)
                if c.caps_temporal or c.caps_spatial:
                    caps, caps_logs = self.caps_terms(obs, a_pi, b["next_obs"])
                    loss, extra = loss + caps, {**extra, **caps_logs}
                self.actor_opt.zero_grad(set_to_none=True)
                loss.sum().backward()
                self.actor_opt.step()
                self.actor_updates += 1
                logs.update(actor_loss=-q_pi.detach().mean(dim=1), **extra)
            soft_update(self.critic_target, self.critic, c.tau)
            soft_update(self.actor_target, self.actor, c.tau)
        self.updates += 1
        return logs

    # --- checkpoints ----------------------------------------------------------------------------
    def networks(self, k: int = 0) -> dict[str, dict]:
        """Seed k's networks by their checkpoint names, each in one nn.Linear network's layout:
        actor, actor_target, critic, critic_target and, for TD3, critic2, critic2_target."""
        nets = {"actor": self.actor.member_state_dict(k), "actor_target": self.actor_target.member_state_dict(k)}
        for c in range(self.C):
            name = "critic" if c == 0 else f"critic{c + 1}"
            nets[name] = self.critic.member_state_dict(k * self.C + c)
            nets[name + "_target"] = self.critic_target.member_state_dict(k * self.C + c)
        return nets

    def load_networks(self, state: dict, k: int = 0) -> None:
        """Set seed k's networks from a checkpoint's (:meth:`networks`' names and layout);
        KeyError or RuntimeError if they do not fit."""
        self.actor.load_member_state_dict(k, state["actor"])
        self.actor_target.load_member_state_dict(k, state["actor_target"])
        for c in range(self.C):
            name = "critic" if c == 0 else f"critic{c + 1}"
            self.critic.load_member_state_dict(k * self.C + c, state[name])
            self.critic_target.load_member_state_dict(k * self.C + c, state[name + "_target"])

    def _members(self, k: int) -> tuple[slice, slice]:
        """Seed k's members of the actor stack and of the critic stack."""
        return slice(k, k + 1), slice(k * self.C, (k + 1) * self.C)

    def state_dict(self, include_replay: bool = False, k: int = 0) -> dict:
        """Everything needed to resume seed k: weights, targets, optimizers, noise, RNGs, counters (+ replay)."""
        actor_m, critic_m = self._members(k)
        state = {
            "format": checkpoint.CHECKPOINT_FORMAT, "obs_dim": self.obs_dim, "act_dim": self.act_dim,
            "seed": self.seeds[k], "config": dataclasses.asdict(self.cfg),
            **self.networks(k),
            "actor_opt": _adam_members(self.actor_opt, actor_m),
            "critic_opt": _adam_members(self.critic_opt, critic_m),
            "noise": self.noises[k].state_dict(),
            "rngs": {name: g.bit_generator.state for name, g in self.seed_rngs[k].items()},
            "torch_gen": self.torch_gens[k].get_state(),
            "env_steps": self.env_steps, "updates": self.updates, "actor_updates": self.actor_updates,
            "updates_owed": self.updates_owed,
            "exploring": self.exploring, "rl_start_update": self.rl_start_update,
            "pretrain_steps": self.pretrain_steps,
            "replay": self.replays[k].state_dict() if include_replay else None,
        }
        return state

    def load_state_dict(self, state: dict, source: str = "state", acting: bool = False, k: int = 0) -> None:
        """Restore :meth:`state_dict` into seed k; CheckpointError (naming ``source``) if it does
        not fit this agent. ``acting``: only what flying needs (no optimizers, no replay buffer).
        Files of the formats before /3 (one Adam per critic) are converted as they load."""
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
            self.load_networks(state, k)
            if not acting:
                stacked = state["format"] == checkpoint.CHECKPOINT_FORMAT
                actor_m, critic_m = self._members(k)
                _load_adam_members(self.actor_opt, actor_m, state["actor_opt"], 1, stacked)
                _load_adam_members(self.critic_opt, critic_m, state["critic_opt"], self.C, stacked)
            self.noises[k].load_state_dict(state["noise"])
            for name, g in self.seed_rngs[k].items():
                g.bit_generator.state = state["rngs"][name]
            if "torch_gen" in state:
                self.torch_gens[k].set_state(state["torch_gen"])
            if state.get("replay") is not None and not acting:
                self.replays[k].load_state_dict(state["replay"])
            self.env_steps, self.updates = int(state["env_steps"]), int(state["updates"])
            self.actor_updates = int(state.get("actor_updates", self.updates))   # /1 files: one per update
            self.updates_owed = int(state.get("updates_owed", 0))
            self.exploring = bool(state["exploring"])
            self.rl_start_update = int(state.get("rl_start_update", 0))
            self.pretrain_steps = int(state.get("pretrain_steps", 0))
        except (KeyError, ValueError, RuntimeError, TypeError, IndexError) as e:
            raise CheckpointError(f"{source}: incompatible or damaged checkpoint: {e}") from None

    def save(self, path: str | os.PathLike, include_replay: bool = False, extra: dict | None = None,
             k: int = 0) -> None:
        """Write seed k's checkpoint atomically (agent/learner/checkpoint.py). ``extra``: the caller's own data
        (plain values and tensors: e.g. the observation builder's ``state_dict()``, the task
        config), returned by :meth:`load`."""
        state = self.state_dict(include_replay, k)
        state["extra"] = extra or {}
        checkpoint.write_atomic(state, path)

    def load(self, path: str | os.PathLike, k: int = 0) -> dict:
        """Restore a checkpoint written by :meth:`save` into seed k; returns its ``extra`` dict."""
        state = checkpoint.read(path)
        self.load_state_dict(state, source=str(path), k=k)
        return state.get("extra", {})


# Adam over the stacked parameters, one fused op a step where this torch has it (bench/bench_ddpg.py).
ADAM = {"fused": True}


def _adam_members(opt: torch.optim.Adam, members: slice) -> dict:
    """The Adam state of some members of a stack (every parameter's leading axis sliced), in
    torch's Adam state_dict layout: what one seed's checkpoint holds."""
    full = opt.state_dict()
    state = {i: {name: (v[members].clone() if name != "step" else v.clone()) for name, v in s.items()}
             for i, s in full["state"].items()}
    return {"state": state, "param_groups": full["param_groups"]}


def _load_adam_members(opt: torch.optim.Adam, members: slice, saved: dict, per_seed: int, stacked: bool) -> None:
    """Set some members' Adam state from one seed's saved state. ``stacked`` False: a file of
    the formats before /3, one Adam parameter per network and layer (critic 1's, then critic
    2's; nn.Linear shapes), stacked here the way the networks are."""
    params = opt.param_groups[0]["params"]
    old = saved["state"]
    for i, p in enumerate(params):
        if stacked:
            s = old.get(i, old.get(str(i)))
            if s is None:
                continue
            step, m, v = s["step"], s["exp_avg"], s["exp_avg_sq"]
        else:
            parts = [old.get(c * len(params) + i) for c in range(per_seed)]
            if any(x is None for x in parts):
                continue
            step = parts[0]["step"]
            m = torch.stack([torch.as_tensor(x["exp_avg"]) for x in parts])
            v = torch.stack([torch.as_tensor(x["exp_avg_sq"]) for x in parts])
        own = opt.state[p]
        if not own:
            own.update(step=torch.zeros((), dtype=torch.float32), exp_avg=torch.zeros_like(p),
                       exp_avg_sq=torch.zeros_like(p))
        own["exp_avg"][members].copy_(m)
        own["exp_avg_sq"][members].copy_(v)
        own["step"].copy_(torch.as_tensor(step, dtype=own["step"].dtype))
