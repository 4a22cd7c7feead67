"""The trainer: collect an episode, learn from it, evaluate on held-out starts, checkpoint, resume.

`agent-train` (agent/train.py) is the command line around :class:`Trainer`; tests drive the
pieces in-process. One training run, CleanRL-style sections::

    trainer = Trainer(env, agent, task, out_dir, RunSettings(steps=300_000), meta)   # env: one, or a Fleet
    trainer.run()                      # = loop of:
        for ep in trainer.rollouts.next_episodes():     # act (actor + noise, batched) → step the vehicles
            trainer.learn(ep)                            # store (n-step rows) → the updates owed
            trainer.record(ep)                           # curves, training log, progress line
        trainer.maybe_evaluate()                         # held-out starts, thesis rules → best.pt, last.pt

The episodes come from ``rollouts``: the N vehicles of a fleet (agent/rollouts.py; one env is a
fleet of one, and ``collect_episode`` still flies one episode on it, as the demonstrations do)
or Ray workers (agent/ray_workers.py), the learner staying here either way.

Training and evaluation are separate (DESIGN §5): training episodes follow the task's ``train:``
part (``env.training = True``: exploring starts, some in motion, training's own rules and
reward); every evaluation flies FIXED held-out starts (seeded from the run's seed, a stream the
training starts never use) under the thesis rules, without noise.

An episode's transitions are stored when it ends, so an episode interrupted by link trouble
(:data:`INTERRUPTIONS`) leaves nothing in the replay buffer; the updates it owes run then.

Under ``out``: ``last.pt`` (every ``checkpoint_every_s`` of wall clock, after each evaluation,
at the end) and ``best.pt`` (best held-out evaluation: success rate, then mean completion
time), written atomically; ``episodes.csv``, ``evals.csv``, ``curves.png``; ``train-*.mcap``
(agent/trainlog.py). Each checkpoint's ``extra`` says what flew (:meth:`Trainer.policy_facts`).
"""
from __future__ import annotations

import collections
import dataclasses
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agent import evaluate
from agent.curves import CurveWriter
from agent.learner.ddpg import DDPG
from agent.env import SitlEnv
from agent.fleet import Fleet
from agent.link import LinkError, LinkLost, VehicleDisarmed, VehicleRestarted
from agent.observation import describe as describe_observation
from agent.policy import POLICY_KIND
from agent.rollouts import Episode, TrainingRollouts
from agent.task import TaskConfig
from agent.trainlog import TrainLog
from sitl import config

INTERRUPTIONS = (LinkLost, VehicleRestarted, VehicleDisarmed)
__all__ = ["Trainer", "RunSettings", "Episode", "POLICY_KIND", "INTERRUPTIONS", "Progress", "Quiet", "eval_score"]


@dataclass
class RunSettings:
    """How long and how a run goes (the command line's options; not the learner's hyper-parameters)."""
    steps: int | None = 300_000
    """stop after this many env steps (agent decisions); None = no step limit"""
    episodes: int | None = None
    """stop after this many training episodes; None = no episode limit"""
    eval_every: int = 10_000
    """env steps between held-out evaluations (0 = none)"""
    eval_episodes: int = 20
    """held-out starts per evaluation"""
    stop_at_success: float | None = None
    """stop once a held-out evaluation reaches this success rate"""
    checkpoint_every_s: float = 60.0
    """wall-clock seconds between last.pt checkpoints"""
    save_replay: bool = True
    """keep the replay buffer in last.pt (for --resume)"""
    link_wait_s: float = 120.0
    """how long to wait for a vehicle that stopped answering"""
    demo_episodes: int = 0
    """PD-baseline episodes that seed the replay first (agent/learner/demos.py; 0 = none)"""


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


class Trainer:
    """One training run of ``agent`` on ``env`` (see the module docstring)."""

    def __init__(self, env: SitlEnv | Fleet | None, agent: DDPG, task: TaskConfig, out: str | Path,
                 settings: RunSettings, meta: dict, progress=None, resumed: dict | None = None, live=None,
                 rollouts=None):
        self.agent, self.task, self.settings = agent, task, settings
        self.meta = meta                         # seed, preset, udp, init: what started this run
        self.progress = progress or Quiet()
        # where training episodes come from: the N vehicles of a fleet (agent/rollouts.py; one
        # env is a fleet of one) or, with ``env`` None, ``rollouts`` (Ray workers, agent/ray_workers.py)
        if rollouts is None:
            fleet = env if isinstance(env, Fleet) else Fleet([env])
            rollouts = TrainingRollouts(fleet, agent, meta["seed"], self._vehicle_interrupted)
        self.rollouts = rollouts
        self.env = getattr(rollouts, "envs", [None])[0]        # vehicle 0 (demonstrations); None on Ray
        self.live = live                         # agent.live.TrainingLiveView (agent-train --foxglove) or None
        if live is not None:
            for e in getattr(self.rollouts, "envs", []):
                e.record_path = True             # the live view draws each episode's path
        self.out = Path(out)
        self.state = {"episodes": 0, "wall_s": 0.0, "best": None, "evals": 0, "demo_episodes": 0,
                      "next_eval": settings.eval_every}
        if resumed:
            self.state.update(resumed)
        self.eval_starts = evaluate.heldout_starts(task, settings.eval_episodes, meta["seed"])
        self.out.mkdir(parents=True, exist_ok=True)
        self.curves = CurveWriter(self.out, keep_until_episode=self.state["episodes"] if resumed else None)
        planned = dict(self.policy_facts(), demonstrations=max(self.demonstrations, settings.demo_episodes))
        self.log = TrainLog(self.out, {"task": config.to_dict(task), "agent": dataclasses.asdict(agent.cfg),
                                       "train": meta, "vehicle": dataclasses.asdict(self.rollouts.info_vehicle),
                                       "policy": planned, "resumed": bool(resumed)})
        self.recent = collections.deque(maxlen=100)      # (success, return) of recent training episodes
        self._wall_before = float(self.state["wall_s"])
        self._t_start = time.monotonic()
        self._last_ckpt = self._t_start
        self._rate_from = (agent.env_steps, self._t_start)   # steps/s counts from here (after demonstrations)
        self._episodes_at_start = self.state["episodes"]
        self._losses: dict[str, list[float]] = collections.defaultdict(list)
        self._pd = None

    # --- what flew -------------------------------------------------------------------------------
    @property
    def demonstrations(self) -> int:
        """Demonstration episodes that went into the replay buffer (0 = learned from its own flights)."""
        return int(self.state.get("demo_episodes", 0))

    def policy_facts(self) -> dict:
        """The ``policy`` block of agent-fly --json, the checkpoint and the training log."""
        return {"algorithm": self.agent.cfg.algorithm, "preset": self.meta.get("preset"),
                "env_steps": self.agent.env_steps, "demonstrations": self.demonstrations,
                "observation": describe_observation(self.task)}

    @property
    def wall_s(self) -> float:
        return self._wall_before + (time.monotonic() - self._t_start)

    # --- pieces ----------------------------------------------------------------------------------
    def explore(self, obs):
        """The behaviour policy: μ(s) plus exploration noise; (action, None)."""
        return self.agent.act(obs, explore=True), None

    def demonstrator(self):
        """The PD baseline plus the learner's exploration noise, as ``act(obs) -> (executed, pd_action)``:
        the executed action trains the critic, the noise-free PD action is the behaviour-cloning
        target. PD computes coefficients; the env scales the moments, so PD's are divided back."""
        if self._pd is None:
            from agent.pd_pilot import PDPilot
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
        """Fly one training episode with ``policy(obs) -> (action, demo_action or None)``."""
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
        """Store the episode (n-step rows) and run the updates its steps owe; their losses."""
        logs = self.agent.observe_episode(ep.obs, ep.actions, ep.rewards, ep.next_obs, ep.terminated,
                                          demo=demo, demo_actions=ep.demo_actions if demo else None)
        for d in logs:
            for k, v in d.items():
                self._losses[k].append(v)
        return logs

    def evaluate(self) -> dict:
        """Noise-free episodes from the fixed held-out starts under the thesis rules, flown on every
        vehicle at once (agent/rollouts.py: the same results as on one); the summary plus the mean
        return. Open training episodes are cut first and stored as truncated."""
        for ep in self.rollouts.cut():
            self.learn(ep)
        items = [(k, start, None) for k, start in enumerate(self.eval_starts)]
        results = self.rollouts.evaluate(items)
        summary = evaluate.summarize(results, self.task)
        summary["mean_return"] = float(np.mean([r.ret for r in results]))
        return summary

    def extra(self) -> dict:
        """What agent-fly needs beside the weights (and --resume beside the learner's own state)."""
        self.state["wall_s"] = self.wall_s
        ro = self.rollouts
        rngs = ro.rng_state()
        return {"kind": POLICY_KIND, "task": config.to_dict(self.task), "observation": ro.obs_builder.state_dict(),
                "env": {"action_repeat": ro.action_repeat}, "vehicle": dataclasses.asdict(ro.info_vehicle),
                "progress": dict(self.state), "train": self.meta, "policy": self.policy_facts(),
                "env_rng": rngs["envs"][0] if rngs.get("envs") else None, "fleet_rng": rngs}

    def checkpoint(self, path: Path, include_replay: bool) -> None:
        self.agent.save(path, include_replay=include_replay, extra=self.extra())

    def checkpoint_last(self) -> None:
        self.checkpoint(self.out / "last.pt", include_replay=self.settings.save_replay)
        self._last_ckpt = time.monotonic()

    # --- bookkeeping -----------------------------------------------------------------------------
    def steps_per_s(self) -> float:
        steps0, t0 = self._rate_from
        return (self.agent.env_steps - steps0) / max(time.monotonic() - t0, 1e-9)

    def record(self, ep: Episode) -> dict:
        """Count a training episode: curves, training log, the progress line."""
        self.state["episodes"] += 1
        n, info, agent = self.state["episodes"], ep.info, self.agent
        sps = self.steps_per_s()
        rec = {"episode": n, "step": agent.env_steps, "return": ep.ret, "final_distance_m": info["distance"],
               "t_s": info["t"], "reason": info["reason"], "success": bool(info["success"]),
               "T_min_s": info.get("T_min", math.nan), "steps_per_s": sps}
        self.curves.episode(rec)
        self.log.episode(**rec)
        if self.live is not None:
            self.live.episode(rec)
            self.live.trajectory(ep.path, np.asarray(self.task.target_ned, dtype=float))
        if self._losses:
            self.log.loss(step=agent.env_steps, updates=agent.updates,
                          **{k: float(np.mean(v)) for k, v in self._losses.items()})
            self._losses.clear()
        self.recent.append((info["success"], ep.ret))
        s = self.settings
        if s.episodes is not None:
            done = max(n - self._episodes_at_start, 1)
            eta = (s.episodes - n) * (time.monotonic() - self._rate_from[1]) / done
        else:
            eta = ((s.steps or agent.env_steps) - agent.env_steps) / max(sps, 1e-9)
        succ = 100.0 * np.mean([x for x, _ in self.recent])
        self.progress.update(f"ep {n}  step {agent.env_steps}  train success {succ:5.1f} %  "
                             f"return {np.mean([r for _, r in self.recent]):8.2f}  {sps:6.0f} steps/s  "
                             f"ETA {_eta(eta)}" + ("" if agent.noise_active else "  (noise off)"))
        return rec

    def maybe_evaluate(self) -> bool:
        """Evaluate if ``eval_every`` steps have passed; True if the run should stop (stop_at_success)."""
        s = self.settings
        if not (s.eval_every and s.eval_episodes) or self.agent.env_steps < self.state["next_eval"]:
            return False
        while self.state["next_eval"] <= self.agent.env_steps:
            self.state["next_eval"] += s.eval_every
        summary = self.evaluate()
        self.state["evals"] += 1
        ep, step = self.state["episodes"], self.agent.env_steps
        t_mean, ratio = summary["completion_time_s"]["mean"], summary["time_over_tmin"]["mean"]
        erec = {"episode": ep, "step": step, "wall_s": self.wall_s, "success_rate": summary["success_rate"],
                "mean_return": summary["mean_return"], "mean_final_distance_m": summary["final_distance_m"]["mean"],
                "mean_completion_time_s": t_mean, "mean_time_over_tmin": ratio}
        self.curves.evaluation(erec)
        if self.live is not None:
            self.live.evaluation(erec)
        self.log.evaluation(episode=ep, step=step, episodes=summary["episodes"], success_rate=summary["success_rate"],
                            mean_return=summary["mean_return"], final_distance_m=summary["final_distance_m"],
                            completion_time_s=summary["completion_time_s"], time_over_tmin_mean=ratio)
        best = self.state["best"]
        is_best = best is None or eval_score(summary) > tuple(best["score"])
        self.progress.line(f"agent-train: eval @ step {step} (ep {ep}, {self.wall_s:.0f} s): success "
                           f"{100 * summary['success_rate']:.0f} %, mean distance "
                           f"{summary['final_distance_m']['mean']:.3f} m, mean time "
                           + ("-" if t_mean is None else f"{t_mean:.2f} s")
                           + ", T/T_min " + ("-" if ratio is None else f"{ratio:.2f}")
                           + ("  (best)" if is_best else ""))
        if is_best:
            self.state["best"] = {"episode": ep, "step": step, "score": list(eval_score(summary)),
                                  "success_rate": summary["success_rate"], "mean_time_s": t_mean}
            self.checkpoint(self.out / "best.pt", include_replay=False)
        self.checkpoint_last()
        self.curves.plot()
        return s.stop_at_success is not None and summary["success_rate"] >= s.stop_at_success

    def _interrupted(self, e: Exception) -> None:
        self.progress.line(f"agent-train: {e}; episode discarded")
        self.log.event(self.agent.env_steps, f"{type(e).__name__}: {e}")
        if isinstance(e, (LinkLost, VehicleRestarted)):
            self.env.recover(self.settings.link_wait_s)      # wait for it; a new vehicle's parameters are read again

    def _vehicle_interrupted(self, i: int, e: Exception) -> None:
        """A training episode of vehicle ``i`` lost to link trouble: said, logged; the fleet recovers it."""
        self.progress.line(f"agent-train: vehicle {i}: {e}; episode discarded")
        self.log.event(self.agent.env_steps, f"vehicle {i}: {type(e).__name__}: {e}")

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
                or (s.steps is not None and self.agent.env_steps >= s.steps))

    # --- the loop --------------------------------------------------------------------------------
    def run(self) -> None:
        """Train until the step/episode budget, ``stop_at_success``, Ctrl-C/SIGTERM (KeyboardInterrupt)
        or a link that stays lost (LinkError, re-raised after last.pt is written)."""
        try:
            if self.demonstrations < self.settings.demo_episodes:
                self._seed_with_demonstrations()
            while not self._done():
                for ep in self.rollouts.next_episodes():      # the episodes that ended this round
                    if self._done():
                        break
                    self.learn(ep)
                    self.record(ep)
                if self.maybe_evaluate():
                    self.progress.line(f"agent-train: held-out success reached "
                                       f"{100 * self.settings.stop_at_success:.0f} %; stopping")
                    break
                if time.monotonic() - self._last_ckpt >= self.settings.checkpoint_every_s:
                    self.checkpoint_last()
        except KeyboardInterrupt:
            self.progress.line("agent-train: interrupted; saving last.pt")
        except LinkError as e:
            self.progress.line(f"agent-train: {e}")
            self.close()
            raise
        self.close()

    def close(self) -> Path | None:
        """last.pt (and best.pt if no evaluation wrote one), curves, the training log renamed."""
        self.checkpoint_last()
        if not (self.out / "best.pt").exists():
            self.checkpoint(self.out / "best.pt", include_replay=False)
        png = self.curves.plot() if self.state["episodes"] else None
        self.curves.close()
        self.log.close()
        if self.live is not None:
            self.live.close()
        self.progress.line(f"agent-train: {self.state['episodes']} episodes, {self.agent.env_steps} steps, "
                           f"{self.agent.updates} updates in {self.wall_s:.0f} s of wall clock "
                           f"({self.steps_per_s():.0f} steps/s); checkpoints {self.out / 'last.pt'}, "
                           f"{self.out / 'best.pt'}" + (f"; curves {png}" if png else ""))
        return png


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
