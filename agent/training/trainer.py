"""The trainer: fly the vehicles, store their transitions, learn, evaluate on held-out starts, checkpoint, resume.

`agent-train` (agent/cli/train.py) is the command line around :class:`Trainer`; tests drive the
pieces in-process. One training run over N vehicles (agent/vehicles/vector_env.py), CleanRL-style::

    trainer = Trainer(envs, agent, task, out, RunSettings(steps=300_000), meta)
    trainer.run()                      # = loop of:
        a = agent.act_batch(obs)                          # one actor forward for all N vehicles (+ noise)
        obs, r, term, trunc, info = envs.step(a)          # one decision of every vehicle
        agent.observe_rows(nstep.push(...))               # each vehicle's n-step rows into its seed's replay
        # the updates the schedule owes (update_every, gradient_steps) run during the NEXT envs.step,
        # while the vehicles fly it (envs.meanwhile): the pilot's core learns, the vehicles' core steps
        trainer.record(...)                               # each ended episode: curves, training log, progress line
        trainer.maybe_evaluate()                          # held-out starts, thesis rules → best.pt, last.pt

``envs`` is a :class:`~agent.vehicles.vector_env.VehicleVectorEnv` (one ``SitlEnv`` or a ``Fleet`` is
made one). A vehicle's transition goes to the replay the step it is flown, its episode's last one
with the real final observation (SAME_STEP autoreset: ``info["final_obs"]``), a time-limit
truncation bootstrapped, a terminal state not; a vehicle interrupted by its link (``info
["interrupted"]``) gives no transition and its episode's open rows are dropped.

Seeds side by side (``agent`` with K seeds, agent/learner/ddpg.py): the N vehicles are split in K
equal groups, seed k flying vehicles k·N/K … (k+1)·N/K − 1 with its own actor and noise, its
rows into its own replay; one update round updates all K. Each seed has its own folder
(``out/seed<S>``: checkpoints, curves, training log) and its own evaluations, and the run ends
with a table of them all (:meth:`Trainer.summary`). Ray workers (agent/vehicles/ray_workers.py) deliver
whole episodes instead, stored as they come (one seed).

Training and evaluation are separate (DESIGN §5): training episodes follow the task's ``train:``
part (exploring starts, some in motion, training's own rules and reward); every evaluation flies
FIXED held-out starts (seeded from the seed, a stream the training starts never use) under the
thesis rules, without noise, on all the vehicles (agent/vehicles/rollouts.py); the episodes in flight are
cut first and stored as truncated, and training starts afresh after it.

Under ``out`` (each seed's folder): ``last.pt`` (every ``checkpoint_every_s`` of wall clock, after
each evaluation, at the end) and ``best.pt`` (best held-out evaluation: success rate, then mean
completion time), written atomically; ``episodes.csv``, ``evals.csv``, ``curves.png``;
``train-*.mcap`` (agent/training/trainlog.py). Each checkpoint's ``extra`` says what flew
(:meth:`Trainer.policy_facts`). With ``final_episodes`` the run ends flying each seed's best.pt on
that many fresh starts (another stream again) and writes ``summary.json`` beside the seeds.

Over 500 lines on purpose: one run loop read top to bottom (flying, storing, learning, evaluating,
checkpointing and resuming share the run's state and its seeds' books); its pieces are tested apart.
"""
from __future__ import annotations

import collections
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agent.mdp import evaluate
from agent.training.curves import CurveWriter
from agent.vehicles.fleet import Fleet
from agent.learner.ddpg import DDPG
from agent.learner.replay import NStepRows
from agent.vehicles.link import LinkError, LinkLost, VehicleDisarmed, VehicleRestarted
from agent.mdp.observation import describe as describe_observation
from agent.pilots.policy import POLICY_KIND, MLPPolicy
from agent.vehicles.rollouts import Episode, evaluation_mode, fly_episodes, vehicle_seed
from agent.mdp.task import TaskConfig
from agent.training.trainlog import TrainLog
from agent.vehicles.vector_env import VehicleVectorEnv, final_observations
from sitl import config

INTERRUPTIONS = (LinkLost, VehicleRestarted, VehicleDisarmed)
FINAL_STREAM = 0xF17A1      # the starts of the final evaluation: a stream neither training nor the evaluations use
MILESTONES = (0.90, 0.95)   # held-out success rates whose first step and wall time the summary reports
__all__ = ["Trainer", "RunSettings", "Episode", "POLICY_KIND", "INTERRUPTIONS", "Progress", "Quiet", "eval_score"]


@dataclass
class RunSettings:
    """How long and how a run goes (the command line's options; not the learner's hyper-parameters)."""
    steps: int | None = 300_000
    """stop after this many env steps (agent decisions) per seed; None = no step limit"""
    episodes: int | None = None
    """stop after this many training episodes (of seed 0); None = no episode limit"""
    wall_s: float | None = None
    """stop after this many seconds of wall clock, evaluations included (and a resumed run's earlier
    time); the final evaluation comes after. None = no time limit; with a step or episode limit,
    whichever comes first"""
    eval_every: int = 10_000
    """env steps between held-out evaluations (0 = none)"""
    eval_episodes: int = 20
    """held-out starts per evaluation"""
    stop_at_success: float | None = None
    """stop once a held-out evaluation reaches this success rate (every seed)"""
    checkpoint_every_s: float = 60.0
    """wall-clock seconds between last.pt checkpoints"""
    save_replay: bool = True
    """keep the replay buffer in last.pt (for --resume)"""
    link_wait_s: float = 120.0
    """how long to wait for a vehicle that stopped answering"""
    demo_episodes: int = 0
    """PD-baseline episodes that seed the replay first (agent/learner/demos.py; 0 = none)"""
    final_episodes: int = 0
    """at the end, fly each seed's best.pt on this many fresh held-out starts (0 = not)"""


class Quiet:
    """The progress sink of a trainer nobody watches (tests): ``update`` and ``line`` do nothing."""

    def update(self, text: str, force: bool = False) -> None:
        pass

    def line(self, text: str) -> None:
        pass


def eval_score(summary: dict) -> tuple:
    """Higher is better: success rate, then shorter mean completion time, then closer mean distance."""
    t = summary["completion_time_s"]["mean"]
    return (summary["success_rate"], -(t if t is not None else math.inf), -summary["final_distance_m"]["mean"])


class SeedBook:
    """What one seed of a run writes and keeps: its folder, curves, training log, counters, best."""

    def __init__(self, k: int, seed: int, out: Path, header: dict, settings: RunSettings, resumed: dict | None):
        self.k, self.seed, self.out = k, seed, out
        self.state = {"episodes": 0, "wall_s": 0.0, "best": None, "evals": 0, "demo_episodes": 0,
                      "next_eval": settings.eval_every, "reached": {}}
        if resumed:
            self.state.update(resumed)
        out.mkdir(parents=True, exist_ok=True)
        self.curves = CurveWriter(out, keep_until_episode=self.state["episodes"] if resumed else None)
        self.log = TrainLog(out, header)
        self.recent = collections.deque(maxlen=100)      # (success, return) of recent training episodes
        self.losses: dict[str, list[float]] = collections.defaultdict(list)
        self.last_eval: dict | None = None
        self.final: dict | None = None


class Trainer:
    """One training run of ``agent`` (one seed or K side by side) on ``env`` (see the module docstring)."""

    def __init__(self, env, agent: DDPG, task: TaskConfig, out: str | Path, settings: RunSettings, meta: dict,
                 progress=None, resumed: dict | list | None = None, live=None, rollouts=None):
        self.agent, self.task, self.settings = agent, task, settings
        self.meta = meta                         # seed, preset, udp, init: what started this run
        self.progress = progress or Quiet()
        self.rollouts = rollouts                 # Ray workers (agent/vehicles/ray_workers.py), or None: the vector env
        self.vec = None
        if rollouts is None:
            self.vec = env if isinstance(env, VehicleVectorEnv) else \
                VehicleVectorEnv(env if isinstance(env, Fleet) else Fleet([env]))
            if self.vec.num_envs % agent.K:
                raise ValueError(f"{self.vec.num_envs} vehicles do not split into {agent.K} seeds evenly")
            self.per_seed = self.vec.num_envs // agent.K
            self.fleet = self.vec.fleet
            self.env = self.fleet.envs[0]        # vehicle 0 (demonstrations, what a checkpoint says flew)
        else:
            if agent.K != 1:
                raise ValueError("Ray workers train one seed at a time")
            if agent.cfg.curriculum_pass_penalty:
                raise ValueError("agent.curriculum_pass_penalty: Ray workers' episodes do not count their passes; "
                                 "train on the vehicles of sitl-run (--udp / --spawn) for the pass curriculum")
            self.per_seed, self.fleet, self.env = 0, None, None
        self.live = live                         # agent.training.live.TrainingLiveView (agent-train --foxglove) or None
        self.out = Path(out)
        resumed = resumed if isinstance(resumed, list) else [resumed] * agent.K
        self.books: list[SeedBook] = []         # filled below; the headers' policy facts read it
        for k, seed in enumerate(agent.seeds):
            header = {"task": config.to_dict(task), "agent": dataclasses.asdict(agent.cfg),
                      "train": dict(meta, seed=seed), "vehicle": dataclasses.asdict(self.info_vehicle),
                      "policy": dict(self.policy_facts(), demonstrations=settings.demo_episodes), "resumed": bool(resumed[k])}
            self.books.append(SeedBook(k, seed, self.seed_dir(k), header, settings, resumed[k]))
        for book in self.books:                  # each seed its own held-out starts (as it would have alone)
            book.eval_starts = evaluate.heldout_starts(task, settings.eval_episodes, book.seed)
        self._wall_before = float(self.state["wall_s"])
        self._t_start = time.monotonic()
        self._last_ckpt = self._t_start
        self._rate_from = (agent.env_steps, self._t_start)   # steps/s counts from here (after demonstrations)
        self._episodes_at_start = self.state["episodes"]
        self._pd = None
        self.eval_s = 0.0                         # wall clock spent in held-out evaluations
        self._obs = None                          # the vector env's last observations (N × obs_dim)
        self._seeded = any(resumed)               # a resumed run's vehicles get their saved generators
        if self.vec is not None:
            n = self.vec.num_envs
            self.nstep = NStepRows(n, agent.obs_dim, agent.act_dim, agent.cfg.n_step, agent.cfg.gamma)
            self._returns = np.zeros(n)
            self._paths = [[] for _ in range(n)] if live is not None else None
            if live is not None:
                for e in self.fleet.envs:
                    e.record_path = True          # the live view draws each episode's path

    # --- what flew -------------------------------------------------------------------------------
    def seed_dir(self, k: int) -> Path:
        """Seed k's folder: ``out`` itself for one seed, ``out/seed<S>`` beside others."""
        return self.out if self.agent.K == 1 else self.out / f"seed{self.agent.seeds[k]}"

    @property
    def state(self) -> dict:
        """Seed 0's counters (the run's, for one seed)."""
        return self.books[0].state

    @property
    def eval_starts(self) -> list:
        """Seed 0's held-out starts."""
        return self.books[0].eval_starts

    @property
    def curves(self) -> CurveWriter:
        return self.books[0].curves

    @property
    def log(self) -> TrainLog:
        return self.books[0].log

    @property
    def info_vehicle(self):
        return self.env.info_vehicle if self.env is not None else self.rollouts.info_vehicle

    @property
    def obs_builder(self):
        return self.fleet.stepper.obs_builder if self.fleet is not None else self.rollouts.obs_builder

    @property
    def action_repeat(self) -> int:
        return self.fleet.stepper.action_repeat if self.fleet is not None else self.rollouts.action_repeat

    @property
    def demonstrations(self) -> int:
        """Demonstration episodes that went into the replay buffer (0 = learned from its own flights)."""
        return int(self.state.get("demo_episodes", 0))

    def policy_facts(self) -> dict:
        """The ``policy`` block of agent-fly --json, the checkpoint and the training log."""
        return {"algorithm": self.agent.cfg.algorithm, "preset": self.meta.get("preset"),
                "env_steps": self.agent.env_steps,
                "demonstrations": int(self.books[0].state.get("demo_episodes", 0)) if self.books else 0,
                "observation": describe_observation(self.task)}

    @property
    def wall_s(self) -> float:
        return self._wall_before + (time.monotonic() - self._t_start)

    # --- pieces ----------------------------------------------------------------------------------
    def vehicles_of(self, k: int) -> slice:
        """Seed k's vehicles (rows of the vector env)."""
        return slice(k * self.per_seed, (k + 1) * self.per_seed)

    def demonstrator(self):
        """The PD baseline plus the learner's exploration noise, as ``act(obs) -> (executed, pd_action)``:
        the executed action trains the critic, the noise-free PD action is the behaviour-cloning
        target. PD computes coefficients; the env scales the moments, so PD's are divided back."""
        if self._pd is None:
            from agent.pilots.pd_pilot import PDPilot
            self._pd = PDPilot(self.env.info_vehicle)
        env, agent, scale = self.env, self.agent, self.env.moment_scale

        def act(obs):
            s = env.state
            c = self._pd.act(s.position, s.velocity, s.euler, (s.P, s.Q, s.R), env.target)
            a = np.clip(np.array([c[0], c[1] / scale, c[2] / scale]), -1.0, 1.0)
            agent.noise.sigma = agent.current_sigma
            return np.clip(a + agent.noise(), -1.0, 1.0), a
        return act

    def collect_episode(self, policy) -> Episode:
        """Fly one training episode on vehicle 0 with ``policy(obs) -> (action, demo_action or None)``."""
        env = self.env
        env.training = True
        obs, info = env.reset()
        self.agent.reset_noise()
        ep = Episode([], [], [], [], False, info, [])
        while True:
            a, a_demo = policy(obs)
            next_obs, r, terminated, truncated, info = env.step(a)
            ep.obs.append(obs)
            ep.actions.append(a)
            ep.rewards.append(r)
            ep.next_obs.append(next_obs)
            ep.demo_actions.append(a if a_demo is None else a_demo)
            obs = next_obs
            if terminated or truncated:
                ep.terminated, ep.info = bool(terminated), info
                return ep

    def learn(self, ep: Episode, demo: bool = False) -> list[dict]:
        """Store a whole episode (n-step rows) and run the updates its steps owe; their losses."""
        logs = self.agent.observe_episode(ep.obs, ep.actions, ep.rewards, ep.next_obs, ep.terminated,
                                          demo=demo, demo_actions=ep.demo_actions if demo else None)
        for d in logs:
            self._losses(d)
        return logs

    def _losses(self, logs: dict | None) -> None:
        for key, v in (logs or {}).items():
            for k, book in enumerate(self.books):
                book.losses[key].append(v[k] if isinstance(v, list) else v)

    # --- the vector env: one step of every vehicle -------------------------------------------------
    def _start_vehicles(self) -> None:
        """Fresh training episodes on every vehicle (after the start of the run or an evaluation).
        At a new run's start vehicle j of seed S draws its starts from vehicle_seed(S, j), as the
        same vehicle of that seed alone would."""
        self.fleet.stepper.training[:] = True
        seed = None
        if not self._seeded:
            seed = [vehicle_seed(s, j) for s in self.agent.seeds for j in range(self.per_seed)]
            self._seeded = True
        self._obs, _ = self.vec.reset(seed=seed)
        self._returns[:] = 0.0
        for noise in self.agent.noises:
            noise.reset()

    def vector_step(self) -> list[tuple[int, dict]]:
        """One decision of every vehicle, its transitions stored, the updates they owe run; the
        episodes that ended, as (vehicle, record) (:meth:`record` has counted them).

        The updates owed by the rows stored so far run while the vehicles fly this decision
        (:meth:`_learn_meanwhile`), spread over its control periods: the pilot's process learns on
        its core while the vehicles' process steps on the other, where they used to take turns.
        So a decision's actions come from weights one decision behind the data, as in any
        collect-then-train loop; the schedule (which update sees which rows) is fixed by the step
        counts, never by timing, so a run is as reproducible as before. (A thread was measured
        instead: on the shared 2-core VM it made a 20k-step run 1.7-2.5x slower, the GIL and the
        cores contended.)"""
        agent, K, n = self.agent, self.agent.K, self.per_seed
        obs = self._obs
        actions = agent.act_batch(obs.reshape(K, n, -1)).reshape(K * n, -1)
        self.vec.meanwhile = self._learn_meanwhile        # only for this step: the env may be the caller's
        try:
            next_obs, reward, terminated, truncated, info = self.vec.step(actions)
        finally:
            self.vec.meanwhile = None
        final = final_observations(next_obs, terminated, truncated, info)
        lost = np.asarray(info.get("_interrupted", np.zeros(len(reward), bool)), bool)
        rows = self.nstep.push(obs, actions, reward, final, terminated, truncated & ~lost, valid=~lost,
                               passes=info["passes"])
        if lost.any():
            self.nstep.drop(lost)
        flown = int(np.min((~lost).reshape(K, n).sum(axis=1)))        # transitions each seed flew now
        agent.observe_rows(self._split(rows), steps=flown)     # their updates run during the next step
        self._returns += reward
        ended = []
        for i in np.flatnonzero(terminated | truncated):
            if lost[i]:
                self._vehicle_interrupted(i, info["final_info"]["interrupted"][i])
            else:
                ended.append((i, self.record(i // n, self._episode_record(i, info["final_info"]))))
            self._returns[i] = 0.0
        self._obs = next_obs
        return ended

    def _learn_meanwhile(self, period: int, periods: int) -> None:
        """The share of the updates still owed that falls to control period ``period`` of ``periods``
        (vector_step; nothing is stored during a step, so they are those owed at its start less
        those run in its earlier periods): an even split, the rest at the last; what a decision
        cut short leaves stays owed for the next."""
        left = self.agent.updates_owed
        share = -(-left // (periods - period)) if period < periods - 1 else left
        if share:
            self._losses(self.agent.maybe_update(limit=share))

    def _split(self, rows: dict) -> list[dict]:
        """The rows of a step (NStepRows: they carry their vehicle) per seed."""
        if self.agent.K == 1:
            return [rows]
        seed_of = rows["vehicle"] // self.per_seed
        return [{key: v[seed_of == k] for key, v in rows.items()} for k in range(self.agent.K)]

    def _episode_record(self, i: int, final_info: dict) -> dict:
        return {"return": float(self._returns[i]), "final_distance_m": float(final_info["distance"][i]),
                "t_s": float(final_info["t"][i]), "reason": str(final_info["reason"][i]),
                "success": bool(final_info["success"][i]), "T_min_s": math.nan,
                "path": list(self.fleet.envs[i].path) if self.live is not None else []}

    def cut(self) -> None:
        """The episodes in flight ended here as truncated (before an evaluation takes the vehicles):
        their rows are as valid as at a time limit (they bootstrap from the last state)."""
        if self.vec is None:
            for ep in self.rollouts.cut():
                self.learn(ep)
            return
        self.agent.observe_rows(self._split(self.nstep.cut(self._obs)), steps=0)    # steps already counted
        self._losses(self.agent.maybe_update())

    # --- evaluation ------------------------------------------------------------------------------------
    def evaluate(self, k: int = 0, starts=None) -> dict:
        """Seed k's noise-free flying policy from the fixed held-out starts (or ``starts``) under the
        thesis rules, flown on every vehicle at once (agent/vehicles/rollouts.py: the same results as on one);
        the summary plus the mean return. Open training episodes are cut first."""
        self.cut()
        items = [(j, start, None) for j, start in enumerate(self.books[k].eval_starts if starts is None else starts)]
        if self.vec is None:
            results = self.rollouts.evaluate(items)
        else:
            policy = MLPPolicy.of(self.agent.flying_actor, member=k)
            with evaluation_mode(self.fleet.envs):
                results = fly_episodes(self.fleet, lambda obs, envs: policy.act_rows(obs), items)
            self._obs = None                                  # the vehicles start afresh
        summary = evaluate.summarize(results, self.task)
        summary["mean_return"] = float(np.mean([r.ret for r in results]))
        return summary

    def maybe_evaluate(self) -> bool:
        """Evaluate every seed if ``eval_every`` steps have passed; True if the run should stop
        (every seed has reached ``stop_at_success``)."""
        s = self.settings
        if not (s.eval_every and s.eval_episodes) or self.agent.env_steps < self.state["next_eval"]:
            return False
        for book in self.books:
            while book.state["next_eval"] <= self.agent.env_steps:
                book.state["next_eval"] += s.eval_every
            self._evaluate_seed(book)
        self.checkpoint_last()
        if self.vec is not None:
            self._start_vehicles()
        return s.stop_at_success is not None and all(
            b.last_eval["success_rate"] >= s.stop_at_success for b in self.books)

    def _evaluate_seed(self, book: SeedBook) -> None:
        t0 = time.monotonic()
        summary = self.evaluate(book.k)
        took = time.monotonic() - t0
        self.eval_s += took
        book.state["evals"] += 1
        book.last_eval = summary
        ep, step = book.state["episodes"], self.agent.env_steps
        t_mean, ratio = summary["completion_time_s"]["mean"], summary["time_over_tmin"]["mean"]
        erec = {"episode": ep, "step": step, "wall_s": self.wall_s, "success_rate": summary["success_rate"],
                "mean_return": summary["mean_return"], "mean_final_distance_m": summary["final_distance_m"]["mean"],
                "mean_completion_time_s": t_mean, "mean_time_over_tmin": ratio}
        book.curves.evaluation(erec)
        if self.live is not None and book.k == 0:
            self.live.evaluation(erec)
        book.log.evaluation(episode=ep, step=step, episodes=summary["episodes"], success_rate=summary["success_rate"],
                            mean_return=summary["mean_return"], final_distance_m=summary["final_distance_m"],
                            completion_time_s=summary["completion_time_s"], time_over_tmin_mean=ratio)
        for rate in MILESTONES:
            if summary["success_rate"] >= rate and str(rate) not in book.state["reached"]:
                book.state["reached"][str(rate)] = {"step": step, "wall_s": self.wall_s}
        best = book.state["best"]
        is_best = best is None or eval_score(summary) > tuple(best["score"])
        who = "" if self.agent.K == 1 else f" seed {book.seed}"
        self.progress.line(f"agent-train:{who} eval @ step {step} (ep {ep}, {self.wall_s:.0f} s): success "
                           f"{100 * summary['success_rate']:.0f} %, mean distance "
                           f"{summary['final_distance_m']['mean']:.3f} m, mean time "
                           + ("-" if t_mean is None else f"{t_mean:.2f} s")
                           + ", T/T_min " + ("-" if ratio is None else f"{ratio:.2f}")
                           + f"  [{took:.1f} s]" + ("  (best)" if is_best else ""))
        if is_best:
            book.state["best"] = {"episode": ep, "step": step, "score": list(eval_score(summary)),
                                  "success_rate": summary["success_rate"], "mean_time_s": t_mean}
            self.checkpoint(book, "best.pt", include_replay=False)
        book.curves.plot()

    # --- checkpoints -------------------------------------------------------------------------------------
    def extra(self, book: SeedBook | None = None) -> dict:
        """What agent-fly needs beside the weights (and --resume beside the learner's own state)."""
        book = book or self.books[0]
        book.state["wall_s"] = self.wall_s
        if self.vec is not None:
            rngs = {"envs": [r.bit_generator.state for r in self.vec._rngs[self.vehicles_of(book.k)]]}
        else:
            rngs = self.rollouts.rng_state()
        return {"kind": POLICY_KIND, "task": config.to_dict(self.task), "observation": self.obs_builder.state_dict(),
                "env": {"action_repeat": self.action_repeat}, "vehicle": dataclasses.asdict(self.info_vehicle),
                "progress": dict(book.state), "train": dict(self.meta, seed=book.seed), "policy": self.policy_facts(),
                "env_rng": rngs["envs"][0] if rngs.get("envs") else None, "fleet_rng": rngs}

    def load_rng_state(self, states: list[dict]) -> None:
        """Each seed's vehicles' start generators as its checkpoint saved them (--resume)."""
        if self.vec is None:
            self.rollouts.load_rng_state(states[0])
            return
        for k, state in enumerate(states):
            for rng, s in zip(self.vec._rngs[self.vehicles_of(k)], state.get("envs", [])):
                rng.bit_generator.state = s

    def checkpoint(self, book: SeedBook, name: str, include_replay: bool) -> None:
        self.agent.save(book.out / name, include_replay=include_replay, extra=self.extra(book), k=book.k)

    def checkpoint_last(self) -> None:
        for book in self.books:
            self.checkpoint(book, "last.pt", include_replay=self.settings.save_replay)
        self._last_ckpt = time.monotonic()

    # --- bookkeeping -----------------------------------------------------------------------------
    def steps_per_s(self) -> float:
        """Env steps per second of wall clock since the start (all seeds' vehicles together)."""
        steps0, t0 = self._rate_from
        return self.agent.K * (self.agent.env_steps - steps0) / max(time.monotonic() - t0, 1e-9)

    def record(self, k: int, rec: dict) -> dict:
        """Count a training episode of seed k: curves, training log, the progress line."""
        book, agent = self.books[k], self.agent
        book.state["episodes"] += 1
        n = book.state["episodes"]
        sps = self.steps_per_s()
        path = rec.pop("path", [])
        rec = {"episode": n, "step": agent.env_steps, **rec, "steps_per_s": sps}
        book.curves.episode(rec)
        book.log.episode(**rec)
        if self.live is not None and k == 0:
            self.live.episode(rec)
            self.live.trajectory(path, np.asarray(self.task.target_ned, dtype=float))
        if book.losses:
            book.log.loss(step=agent.env_steps, updates=agent.updates,
                          **{key: float(np.mean(v)) for key, v in book.losses.items()})
            book.losses.clear()
        book.recent.append((rec["success"], rec["return"]))
        if k == 0:
            self._progress(sps)
        return rec

    def record_episode(self, ep: Episode) -> dict:
        """Count a whole training episode (Ray workers, demonstrations aside)."""
        info = ep.info
        return self.record(0, {"return": ep.ret, "final_distance_m": info["distance"], "t_s": info["t"],
                               "reason": info["reason"], "success": bool(info["success"]),
                               "T_min_s": info.get("T_min", math.nan), "path": ep.path})

    def _progress(self, sps: float) -> None:
        s, agent, book = self.settings, self.agent, self.books[0]
        n = book.state["episodes"]
        if s.episodes is not None:
            done = max(n - self._episodes_at_start, 1)
            eta = (s.episodes - n) * (time.monotonic() - self._rate_from[1]) / done
        else:
            eta = ((s.steps or agent.env_steps) - agent.env_steps) * agent.K / max(sps, 1e-9)
        if s.wall_s is not None:                      # the time left, or the sooner of it and the steps'
            left = s.wall_s - self.wall_s
            eta = min(eta, left) if s.steps is not None or s.episodes is not None else left
        succ = [100.0 * np.mean([x for x, _ in b.recent]) if b.recent else 0.0 for b in self.books]
        text = f"{succ[0]:5.1f} %" if agent.K == 1 else f"{np.median(succ):5.1f} % (median of {agent.K} seeds)"
        self.progress.update(f"ep {n}  step {agent.env_steps}  train success {text}  "
                             f"return {np.mean([r for _, r in book.recent]):8.2f}  {sps:6.0f} steps/s  "
                             f"ETA {_eta(eta)}" + ("" if agent.noise_active else "  (noise off)"))

    def _vehicle_interrupted(self, i: int, e) -> None:
        """A training episode of vehicle ``i`` lost to link trouble: said, logged; the fleet recovered it."""
        self.progress.line(f"agent-train: vehicle {i}: {e}; episode discarded")
        self.books[i // max(self.per_seed, 1)].log.event(self.agent.env_steps, f"vehicle {i}: {e}")

    def _interrupted(self, e: Exception) -> None:
        self.progress.line(f"agent-train: {e}; episode discarded")
        self.log.event(self.agent.env_steps, f"{type(e).__name__}: {e}")
        if isinstance(e, (LinkLost, VehicleRestarted)):
            self.env.recover(self.settings.link_wait_s)      # wait for it; a new vehicle's parameters are read again

    def _seed_with_demonstrations(self) -> None:
        """``demo_episodes`` PD-baseline episodes into the replay first (not counted as training episodes)."""
        n, ok = self.settings.demo_episodes, []
        act = self.demonstrator()
        while self.demonstrations < n:
            try:
                ep = self.collect_episode(act)
            except INTERRUPTIONS as e:
                self._interrupted(e)
                continue
            self.learn(ep, demo=True)
            self.state["demo_episodes"] += 1
            ok.append(bool(ep.info["success"]))
            self.progress.update(f"demonstrations: {self.demonstrations}/{n} PD episodes, {self.agent.env_steps} steps")
        text = (f"replay seeded with {n} PD-baseline episodes ({self.agent.env_steps} steps, "
                f"{100 * np.mean(ok):.0f} % successful)")
        if self.agent.cfg.pretrain_updates:       # DDPGfD: clone the demonstrator, fit the critic
            pre = self.agent.pretrain()
            text += (f"; pre-trained {self.agent.cfg.pretrain_updates} updates (behaviour-cloning loss "
                     f"{pre['bc_loss']:.4f}, critic loss {pre['critic_loss']:.4f})")
        self.progress.line(f"agent-train: {text}; learning from its own flights from now on")
        self.log.event(self.agent.env_steps, text)
        self._rate_from = (self.agent.env_steps, time.monotonic())

    def _done(self) -> bool:
        s = self.settings
        return ((s.episodes is not None and self.state["episodes"] >= s.episodes)
                or (s.steps is not None and self.agent.env_steps >= s.steps)
                or (s.wall_s is not None and self.wall_s >= s.wall_s))

    # --- the loop --------------------------------------------------------------------------------
    def run(self) -> None:
        """Train until the step/episode/wall-clock budget, ``stop_at_success``, Ctrl-C/SIGTERM (KeyboardInterrupt)
        or a link that stays lost (LinkError, re-raised after last.pt is written)."""
        try:
            if self.demonstrations < self.settings.demo_episodes:
                self._seed_with_demonstrations()
            while not self._done():
                if self.vec is not None:
                    if self._obs is None:
                        self._start_vehicles()
                    self.vector_step()
                else:
                    for ep in self.rollouts.next_episodes():      # the episodes that ended this round
                        if self._done():
                            break
                        self.learn(ep)
                        self.record_episode(ep)
                if self.maybe_evaluate():
                    self.progress.line(f"agent-train: held-out success reached "
                                       f"{100 * self.settings.stop_at_success:.0f} %; stopping")
                    break
                if time.monotonic() - self._last_ckpt >= self.settings.checkpoint_every_s:
                    self.checkpoint_last()
            self._losses(self.agent.maybe_update())     # the last decision's updates (they wait for the next one)
        except KeyboardInterrupt:
            self.progress.line("agent-train: interrupted; saving last.pt")
        except LinkError as e:
            self.progress.line(f"agent-train: {e}")
            self.close()
            raise
        self.close()

    def final_evaluation(self) -> None:
        """Each seed's best.pt flown on ``final_episodes`` fresh held-out starts (its own stream)."""
        n = self.settings.final_episodes
        if not n or self.vec is None:
            return
        starts = evaluate.heldout_starts(self.task, n, 0, stream=FINAL_STREAM)     # the same for every seed
        for book in self.books:
            from agent.pilots.policy import load
            policy = load(book.out / "best.pt").policy
            items = [(j, s, None) for j, s in enumerate(starts)]
            with evaluation_mode(self.fleet.envs):
                results = fly_episodes(self.fleet, lambda obs, envs: policy.act_rows(obs), items)
            book.final = evaluate.summarize(results, self.task)
            ratio = book.final["time_over_tmin"]["mean"]
            self.progress.line(f"agent-train: seed {book.seed} best.pt on {n} fresh starts: success "
                               f"{100 * book.final['success_rate']:.0f} %, T/T_min " + ("-" if ratio is None else f"{ratio:.2f}"))

    def summary(self) -> dict:
        """Per seed: env steps and wall time to the first held-out evaluation at ≥ 90 % and ≥ 95 %,
        the last evaluation, the final one (``final_episodes``); and the median and range over seeds."""
        seeds = []
        for b in self.books:
            row = {"seed": b.seed, "env_steps": self.agent.env_steps, "wall_s": self.wall_s,
                   "last_eval_success": b.last_eval["success_rate"] if b.last_eval else None}
            for rate in MILESTONES:
                hit = b.state["reached"].get(str(rate))
                row[f"steps_to_{int(rate * 100)}"] = hit["step"] if hit else None
                row[f"wall_s_to_{int(rate * 100)}"] = hit["wall_s"] if hit else None
            if b.final is not None:
                row["final_success"] = b.final["success_rate"]
                row["final_time_over_tmin"] = b.final["time_over_tmin"]["mean"]
                row["final_episodes"] = b.final["episodes"]
            seeds.append(row)
        spread = {}
        for key in seeds[0]:
            values = [r[key] for r in seeds if isinstance(r.get(key), (int, float)) and key != "seed"]
            if values and len(values) == len(seeds):
                spread[key] = {"median": float(np.median(values)), "min": float(min(values)), "max": float(max(values))}
        return {"seeds": seeds, "over_seeds": spread, "env_steps_per_s": self.steps_per_s(), "eval_s": self.eval_s,
                "vehicles": self.vec.num_envs if self.vec is not None else None}

    def summary_table(self, s: dict) -> str:
        def fmt(v, spec):
            return "-" if v is None else format(v, spec)
        lines = [f"{'seed':>6} {'steps to 90%':>12} {'s to 90%':>9} {'steps to 95%':>12} {'s to 95%':>9} "
                 f"{'final success':>13} {'T/T_min':>8}"]
        for r in s["seeds"]:
            lines.append(f"{r['seed']:>6} {fmt(r['steps_to_90'], 'd'):>12} {fmt(r['wall_s_to_90'], '.0f'):>9} "
                         f"{fmt(r['steps_to_95'], 'd'):>12} {fmt(r['wall_s_to_95'], '.0f'):>9} "
                         f"{fmt(r.get('final_success'), '.0%'):>13} {fmt(r.get('final_time_over_tmin'), '.2f'):>8}")
        o = s["over_seeds"]
        for label, pick in (("median", "median"), ("min", "min"), ("max", "max")):
            get = lambda key, spec: fmt(o[key][pick], spec) if key in o else "-"     # noqa: E731
            lines.append(f"{label:>6} {get('steps_to_90', '.0f'):>12} {get('wall_s_to_90', '.0f'):>9} "
                         f"{get('steps_to_95', '.0f'):>12} {get('wall_s_to_95', '.0f'):>9} "
                         f"{get('final_success', '.0%'):>13} {get('final_time_over_tmin', '.2f'):>8}")
        return "\n".join(lines)

    def close(self) -> Path | None:
        """last.pt (and best.pt if no evaluation wrote one), curves, the training logs closed; with
        ``final_episodes`` the final evaluation and the summary (summary.json, a table per seed).
        The episodes in flight are cut first: their rows stored as truncated, as before an evaluation."""
        if self.vec is not None:
            try:
                self.fleet.finish_steps()          # a step Ctrl-C/SIGTERM cut short (training's or an
                if self._obs is not None:          # evaluation's): its replies are waited out first
                    self.cut()
            except LinkError:
                pass
        self.checkpoint_last()
        for book in self.books:
            if not (book.out / "best.pt").exists():
                self.checkpoint(book, "best.pt", include_replay=False)
        try:
            self.final_evaluation()
        except LinkError as e:
            self.progress.line(f"agent-train: final evaluation not flown: {e}")
        finally:                                   # whatever the final evaluation does, the logs are finished
            pngs = [b.curves.plot() if b.state["episodes"] else None for b in self.books]
            for book in self.books:
                book.curves.close()
                book.log.close()
            if self.live is not None:
                self.live.close()
        summary = self.summary()
        (self.out / "summary.json").write_text(json.dumps(summary, indent=1))
        self.progress.line(f"agent-train: {self.state['episodes']} episodes, {self.agent.env_steps} steps"
                           + (f" per seed ({self.agent.K} seeds)" if self.agent.K > 1 else "")
                           + f", {self.agent.updates} updates in {self.wall_s:.0f} s of wall clock "
                           f"({self.steps_per_s():.0f} steps/s); checkpoints {self.books[0].out / 'last.pt'}, "
                           f"{self.books[0].out / 'best.pt'}" + (f"; curves {pngs[0]}" if pngs[0] else ""))
        if self.agent.K > 1 or self.settings.final_episodes:
            self.progress.line(self.summary_table(summary))
        return pngs[0]


def _eta(seconds: float) -> str:
    if not math.isfinite(seconds) or seconds < 0:
        return "--:--"
    m, s = divmod(int(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


class Progress:
    """One refreshing line on a terminal; a line every ``every_s`` seconds otherwise."""

    def __init__(self, every_s: float, stream=sys.stderr):
        self.stream = stream
        self.tty = stream.isatty()
        self.every_s = 0.5 if self.tty else every_s
        self._last = 0.0
        self._shown = False

    def update(self, text: str, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last < self.every_s:
            return
        self._last = now
        if self.tty:
            self.stream.write("\r" + text[:200] + "\x1b[K")
            self._shown = True
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def line(self, text: str) -> None:
        """A permanent line (evaluation results, events)."""
        if self.tty and self._shown:
            self.stream.write("\r\x1b[K")
        self.stream.write(text + "\n")
        self.stream.flush()
        self._shown = False
