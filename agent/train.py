"""`agent-train`: DDPG (agent/ddpg.py) learning the thesis task over the link to `sitl-run --lockstep`.

    agent-train --udp PORT|HOST:PORT [--config FILE] [--preset NAME] [--steps N | --episodes N]
                [--seed S] [--out DIR] [--resume] [--eval-every N] [--eval-episodes N]

Loop (CleanRL-style sections): act (actor + exploration noise) → step the vehicle → store the
transition → update per the preset's schedule; at an episode's end: record it, evaluate every
``--eval-every`` episodes without noise on FIXED held-out starts (seeded from --seed, a stream the
training starts never use), checkpoint.

Under ``--out`` (default runs/train):

* ``last.pt`` (every ``--checkpoint-every`` s of wall clock, after each evaluation and at the end)
  and ``best.pt`` (best held-out evaluation: success rate, then mean completion time) — written
  atomically (temp file + rename), so a kill -9 leaves the previous one whole;
* ``episodes.csv``, ``evals.csv``, ``curves.png`` (thesis Figs 8–9: moving averages of final
  score and final distance);
* ``train-*.mcap``: the training log (agent/trainlog.py).

``--resume`` continues from ``last.pt``: weights, optimizers, noise, RNGs, step and episode
counters, the training-start sequence, and the replay buffer (unless it was saved with
``--no-save-replay``); its task and agent settings come from the checkpoint.

``--demo-episodes N`` (new runs) first fills the replay buffer with N episodes flown by the PD
baseline plus exploration noise (off-policy demonstrations; not counted as training episodes).

Link trouble is not a task outcome: a lost vehicle is waited for (``--link-wait`` s), a vehicle
that restarted under us is used afresh; either way the interrupted episode is discarded (its
transitions are not stored and it is not counted) and training continues.

Config errors print one line naming the key and exit with status 2.
"""
from __future__ import annotations

import argparse
import collections
import dataclasses
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np

from agent import evaluate
from agent.curves import CurveWriter
from agent.ddpg import DDPG, CheckpointError, load_preset
from agent.env import SitlEnv
from agent.link import Link, LinkError, LinkLost, VehicleDisarmed, VehicleRestarted
from agent.live import LiveViewError, TrainingLiveView
from agent.task import TaskConfig, load_task_config
from agent.trainlog import TrainLog
from sitl import config
from sitl.config import ConfigError

POLICY_KIND = "quadsitl-policy/1"      # the ``extra`` of a checkpoint agent-fly can fly
INTERRUPTIONS = (LinkLost, VehicleRestarted, VehicleDisarmed)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="agent-train", description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--udp", required=True, help="vehicle address: PORT or HOST:PORT (sitl-run --lockstep)")
    p.add_argument("--config", help="YAML file with 'task:' and/or 'agent:' sections overriding the defaults")
    p.add_argument("--preset", default="fast", help="DDPG preset: fast (default), thesis, or a .yaml path")
    stop = p.add_mutually_exclusive_group()
    stop.add_argument("--steps", type=int, help="train until this many agent steps (decisions) in total (default 300000)")
    stop.add_argument("--episodes", type=int, help="train until this many episodes in total")
    p.add_argument("--seed", type=int, default=0, help="seed of the networks, noise, training and held-out starts")
    p.add_argument("--out", default="runs/train", help="folder for checkpoints, curves and the training log")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--eval-every", type=int, default=100, help="episodes between held-out evaluations (0 = none)")
    p.add_argument("--eval-episodes", type=int, default=20, help="held-out starts per evaluation")
    p.add_argument("--stop-at-success", type=float, metavar="RATE",
                   help="stop once a held-out evaluation reaches this success rate (e.g. 0.95)")
    p.add_argument("--action-repeat", type=int, default=1, metavar="K",
                   help="new runs: the pilot decides every K control periods (default 1: every period)")
    p.add_argument("--init", metavar="CHECKPOINT",
                   help="new runs: start from this checkpoint's network weights (actor, critic and their targets); "
                        "optimizers, noise and counters start fresh, task and agent settings come from this run")
    p.add_argument("--demo-episodes", type=int, default=0, metavar="N",
                   help="new runs: first seed the replay buffer with N episodes flown by the PD baseline "
                        "(plus the preset's exploration noise); learning starts after them (default 0)")
    p.add_argument("--checkpoint-every", type=float, default=60.0, metavar="S",
                   help="seconds of wall clock between last.pt checkpoints (default 60)")
    p.add_argument("--no-save-replay", action="store_true", help="leave the replay buffer out of last.pt")
    p.add_argument("--link-wait", type=float, default=120.0, metavar="S",
                   help="how long to wait for a vehicle that stopped answering (default 120 s)")
    p.add_argument("--progress-every", type=float, default=30.0, metavar="S",
                   help="seconds between progress lines when stderr is not a terminal (default 30)")
    p.add_argument("--foxglove", nargs="?", type=int, const=8765, metavar="PORT",
                   help="serve training progress live to Foxglove on ws://127.0.0.1:PORT (default 8765)")
    return p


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


def _eta(seconds: float) -> str:
    if not math.isfinite(seconds) or seconds < 0:
        return "--:--"
    m, s = divmod(int(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


def load_configs(args) -> tuple[TaskConfig, object]:
    """Task and agent settings from the shipped files, the --config file and --preset (ConfigError names the key)."""
    user = None
    if args.config:
        user = config.read_yaml(args.config)
        config.check_sections(user, ("task", "agent"), args.config)
    return load_task_config(user), load_preset(args.preset, user)


def policy_extra(env: SitlEnv, task: TaskConfig, progress: dict, train: dict) -> dict:
    """What agent-fly needs beside the weights (and agent-train --resume beside the agent's own state)."""
    return {"kind": POLICY_KIND, "task": config.to_dict(task), "observation": env.obs_builder.state_dict(),
            "env": {"action_repeat": env.action_repeat},
            "vehicle": dataclasses.asdict(env.info_vehicle), "progress": progress, "train": train,
            "env_rng": env.np_random.bit_generator.state}


def init_weights(agent: DDPG, path: str) -> None:
    """Copy the four networks of checkpoint ``path`` into ``agent`` (shapes must agree)."""
    state = DDPG.read_checkpoint(path)
    try:
        for name in ("actor", "critic", "actor_target", "critic_target"):
            getattr(agent, name).load_state_dict(state[name])
    except (KeyError, RuntimeError) as e:
        raise CheckpointError(f"{path}: networks do not fit this run's settings: {str(e).splitlines()[0]}") from None


def pd_policy(env: SitlEnv, agent: DDPG):
    """The PD baseline plus the agent's exploration noise, as ``act(obs) -> (executed, pd_action)``
    for demonstrations: the executed action trains the critic, the noise-free PD action is the
    behaviour-cloning target (cloning the noisy one would be biased)."""
    from agent.pd_pilot import PDPilot, VehicleInfo as PDVehicleInfo
    pd = PDPilot(PDVehicleInfo.from_params(env.link.params))

    def act(obs):
        s = env.state
        a = pd.act(s.position, s.velocity, (s.phi, s.theta, s.psi), (s.P, s.Q, s.R), env.target)
        agent.noise.sigma = agent.current_sigma
        return np.clip(a + agent.noise(), -1.0, 1.0), a
    return act


def _eval_score(summary: dict) -> tuple:
    """Higher is better: success rate, then shorter mean completion time, then closer mean distance."""
    t = summary["completion_time_s"]["mean"]
    return (summary["success_rate"], -(t if t is not None else math.inf), -summary["final_distance_m"]["mean"])


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    last_path, best_path = out / "last.pt", out / "best.pt"
    try:
        if args.resume:
            if not last_path.exists():
                raise CheckpointError(f"{last_path}: no checkpoint to resume from")
            agent, extra = DDPG.from_checkpoint(last_path)
            if extra.get("kind") != POLICY_KIND:
                raise CheckpointError(f"{last_path}: not an agent-train checkpoint")
            task = config.from_dict(TaskConfig, extra["task"], "task")
        else:
            task, agent_cfg = load_configs(args)
            agent = None
    except ConfigError as e:
        print(f"agent-train: {e}", file=sys.stderr)
        return 2
    except CheckpointError as e:
        print(f"agent-train: {e}", file=sys.stderr)
        return 1
    for name in ("steps", "episodes", "eval_episodes", "action_repeat"):
        v = getattr(args, name)
        if v is not None and v < (1 if name != "eval_episodes" else 0):
            print(f"agent-train: --{name.replace('_', '-')}: must be >= 1, got {v}", file=sys.stderr)
            return 2
    max_steps = args.steps if args.steps is not None or args.episodes is not None else 300_000

    try:
        live = TrainingLiveView(args.foxglove) if args.foxglove is not None else None
        link = Link(args.udp)
        link.connect()
        repeat = extra.get("env", {}).get("action_repeat", 1) if args.resume else args.action_repeat
        env = SitlEnv(link, task, compute_t_min=False, action_repeat=repeat)   # T_min for evaluations only
    except (LinkError, ValueError, LiveViewError) as e:
        print(f"agent-train: {e}", file=sys.stderr)
        return 1
    env.record_path = live is not None           # the live view draws each episode's path

    progress_state = {"episodes": 0, "wall_s": 0.0, "best": None, "evals": 0, "demo_episodes": 0}
    if agent is None:
        agent = DDPG(env.observation_space.shape[0], 3, agent_cfg, seed=args.seed)
        if args.init:
            try:
                init_weights(agent, args.init)
            except CheckpointError as e:
                print(f"agent-train: {e}", file=sys.stderr)
                return 1
        env.reset(seed=int(np.random.SeedSequence([args.seed, 1]).generate_state(1)[0]))
        preset, seed = args.preset, args.seed
    else:
        env.obs_builder.load_state_dict(extra["observation"])
        env.np_random.bit_generator.state = extra["env_rng"]
        progress_state.update(extra["progress"])
        preset, seed = extra["train"]["preset"], extra["train"]["seed"]
    train_meta = {"seed": seed, "preset": preset, "udp": args.udp,
                  "init": extra["train"].get("init") if args.resume else args.init}
    eval_starts = evaluate.heldout_starts(task, args.eval_episodes, seed)

    out.mkdir(parents=True, exist_ok=True)
    curves = CurveWriter(out, keep_until_episode=progress_state["episodes"] if args.resume else None)
    log = TrainLog(out, {"task": config.to_dict(task), "agent": dataclasses.asdict(agent.cfg), "train": train_meta,
                         "vehicle": dataclasses.asdict(env.info_vehicle), "resumed": args.resume})
    bar = Progress(args.progress_every)
    if args.resume:
        bar.line(f"agent-train: resumed from {last_path} at step {agent.env_steps}, "
                 f"episode {progress_state['episodes']}")
        log.event(agent.env_steps, f"resumed from {last_path}")

    def checkpoint(path: Path, include_replay: bool) -> None:
        progress_state["wall_s"] = wall_before + (time.monotonic() - t_start)
        agent.save(path, include_replay=include_replay, extra=policy_extra(env, task, dict(progress_state), train_meta))

    def interrupted(e: Exception) -> None:
        bar.line(f"agent-train: {e}; episode discarded")
        log.event(agent.env_steps, f"{type(e).__name__}: {e}")
        if isinstance(e, (LinkLost, VehicleRestarted)):
            env.recover(args.link_wait)      # wait for it; a new vehicle's parameters are read again

    def on_sigterm(signum, frame):
        raise KeyboardInterrupt            # finish like Ctrl-C: last.pt, curves, the log renamed
    signal.signal(signal.SIGTERM, on_sigterm)

    recent = collections.deque(maxlen=100)          # (success, return) of recent training episodes
    wall_before = float(progress_state["wall_s"])
    t_start = time.monotonic()
    last_ckpt = time.monotonic()
    steps_at_start = agent.env_steps
    t_start_rate = t_start                          # steps/s counts from here (after the demonstrations)
    episodes_at_start = progress_state["episodes"]
    demo_ok: list[bool] = []
    pd_act = pd_policy(env, agent) if args.demo_episodes and not args.resume else None
    loss_acc: dict[str, list[float]] = collections.defaultdict(list)
    try:
        while True:
            ep = progress_state["episodes"]
            if args.episodes is not None and ep >= args.episodes:
                break
            if max_steps is not None and agent.env_steps >= max_steps:
                break
            # ---- demonstrations first (new runs): PD episodes fill the replay buffer, not the curves
            demo = progress_state.get("demo_episodes", 0) < args.demo_episodes and not args.resume
            act = pd_act if demo else (lambda o: (agent.act(o, explore=True), None))
            # ---- one training episode; its transitions are stored when it ends, so an interrupted
            # episode leaves nothing in the replay buffer, and the updates it owes run then
            try:
                obs, info = env.reset()
                agent.reset_noise()
                transitions = []
                ret = 0.0
                while True:
                    a, a_demo = act(obs)
                    next_obs, r, terminated, truncated, info = env.step(a)
                    transitions.append((obs, a, r, next_obs, terminated, a_demo))
                    ret += r
                    obs = next_obs
                    if terminated or truncated:
                        break
            except INTERRUPTIONS as e:
                interrupted(e)
                continue
            for *tr, a_demo in transitions:
                agent.observe(*tr, demo=demo, demo_action=a_demo)
                losses = None if demo else agent.maybe_update()
                if losses:
                    for k, v in losses.items():
                        loss_acc[k].append(v)
            if demo:
                progress_state["demo_episodes"] += 1
                demo_ok.append(bool(info["success"]))
                bar.update(f"demonstrations: {progress_state['demo_episodes']}/{args.demo_episodes} PD episodes, "
                           f"{agent.env_steps} steps")
                if progress_state["demo_episodes"] == args.demo_episodes:
                    text = (f"replay seeded with {args.demo_episodes} PD-baseline episodes ({agent.env_steps} steps, "
                            f"{100 * np.mean(demo_ok):.0f} % successful)")
                    if agent.cfg.pretrain_updates:       # DDPGfD: clone the demonstrator, fit the critic
                        pre = agent.pretrain()
                        text += (f"; pre-trained {agent.cfg.pretrain_updates} updates (behaviour-cloning loss "
                                 f"{pre['bc_loss']:.4f}, critic loss {pre['critic_loss']:.4f})")
                    bar.line(f"agent-train: {text}; DDPG from now on")
                    log.event(agent.env_steps, text)
                    steps_at_start, t_start_rate = agent.env_steps, time.monotonic()
                continue
            # ---- record the episode
            ep += 1
            progress_state["episodes"] = ep
            elapsed = time.monotonic() - t_start_rate
            sps = (agent.env_steps - steps_at_start) / max(elapsed, 1e-9)
            rec = {"episode": ep, "step": agent.env_steps, "return": ret, "final_distance_m": info["distance"],
                   "t_s": info["t"], "reason": info["reason"], "success": bool(info["success"]),
                   "T_min_s": info["T_min"], "steps_per_s": sps}
            curves.episode(rec)
            log.episode(**rec)
            if live is not None:
                live.episode(rec)
                live.trajectory(env.path, env.target)
            if loss_acc:
                log.loss(step=agent.env_steps, updates=agent.updates,
                         **{k: float(np.mean(v)) for k, v in loss_acc.items()})
                loss_acc.clear()
            recent.append((info["success"], ret))
            if args.episodes is not None:
                eta = (args.episodes - ep) * elapsed / max(ep - episodes_at_start, 1)
            else:
                eta = (max_steps - agent.env_steps) / max(sps, 1e-9)
            succ = 100.0 * np.mean([s for s, _ in recent])
            bar.update(f"ep {ep}  step {agent.env_steps}  success {succ:5.1f} %  return {np.mean([r for _, r in recent]):8.2f}"
                       f"  {sps:6.0f} steps/s  ETA {_eta(eta)}"
                       + ("" if agent.noise_active else "  (noise off)"))
            # ---- evaluate on the held-out starts, checkpoint
            stop = False
            if args.eval_every and args.eval_episodes and ep % args.eval_every == 0:
                summary = run_eval(env, agent, eval_starts, task)
                progress_state["evals"] += 1
                s = summary
                t_mean = s["completion_time_s"]["mean"]
                erec = {"episode": ep, "step": agent.env_steps, "success_rate": s["success_rate"],
                        "mean_return": s["mean_return"], "mean_final_distance_m": s["final_distance_m"]["mean"],
                        "mean_completion_time_s": t_mean, "mean_time_over_tmin": s["time_over_tmin"]["mean"]}
                curves.evaluation(erec)
                if live is not None:
                    live.evaluation(erec)
                log.evaluation(episode=ep, step=agent.env_steps, episodes=s["episodes"], success_rate=s["success_rate"],
                               mean_return=s["mean_return"], final_distance_m=s["final_distance_m"],
                               completion_time_s=s["completion_time_s"],
                               time_over_tmin_mean=s["time_over_tmin"]["mean"])
                best = progress_state["best"]
                is_best = best is None or _eval_score(s) > tuple(best["score"])
                ratio = s["time_over_tmin"]["mean"]
                bar.line(f"agent-train: eval @ ep {ep} step {agent.env_steps}: success {100 * s['success_rate']:.0f} %, "
                         f"mean distance {s['final_distance_m']['mean']:.3f} m, mean time "
                         + ("-" if t_mean is None else f"{t_mean:.2f} s")
                         + ", T/T_min " + ("-" if ratio is None else f"{ratio:.2f}")
                         + ("  (best)" if is_best else ""))
                if is_best:
                    progress_state["best"] = {"episode": ep, "step": agent.env_steps, "score": list(_eval_score(s)),
                                              "success_rate": s["success_rate"], "mean_time_s": t_mean}
                    checkpoint(best_path, include_replay=False)
                checkpoint(last_path, include_replay=not args.no_save_replay)
                last_ckpt = time.monotonic()
                curves.plot()
                stop = args.stop_at_success is not None and s["success_rate"] >= args.stop_at_success
            if time.monotonic() - last_ckpt >= args.checkpoint_every:
                checkpoint(last_path, include_replay=not args.no_save_replay)
                last_ckpt = time.monotonic()
            if stop:
                bar.line(f"agent-train: held-out success reached {100 * args.stop_at_success:.0f} %; stopping")
                break
    except KeyboardInterrupt:
        bar.line("agent-train: interrupted; saving last.pt")
    except LinkError as e:
        bar.line(f"agent-train: {e}")
        checkpoint(last_path, include_replay=not args.no_save_replay)
        log.close()
        curves.close()
        if live is not None:
            live.close()
        return 1
    checkpoint(last_path, include_replay=not args.no_save_replay)
    if not best_path.exists():
        checkpoint(best_path, include_replay=False)
    png = curves.plot() if progress_state["episodes"] else None
    curves.close()
    log.close()
    if live is not None:
        live.close()
    wall = wall_before + time.monotonic() - t_start
    bar.line(f"agent-train: {progress_state['episodes']} episodes, {agent.env_steps} steps, {agent.updates} updates "
             f"in {wall:.0f} s of wall clock ({(agent.env_steps - steps_at_start) / max(time.monotonic() - t_start_rate, 1e-9):.0f} steps/s); "
             f"checkpoints {last_path}, {best_path}" + (f"; curves {png}" if png else ""))
    env.close()
    return 0


def run_eval(env: SitlEnv, agent: DDPG, starts, task: TaskConfig) -> dict:
    """Noise-free episodes from the fixed held-out starts; the summary plus the mean return."""
    builder = env.obs_builder
    saved = builder.update_stats
    builder.update_stats = False
    env.compute_t_min = True
    try:
        while True:
            try:
                results = [evaluate.run_episode(env, lambda obs, _env: agent.act(obs, explore=False), s)
                           for s in starts]
                break
            except INTERRUPTIONS as e:
                print(f"agent-train: {e}; evaluation restarted", file=sys.stderr)
                if isinstance(e, (LinkLost, VehicleRestarted)):
                    env.recover()
    finally:
        builder.update_stats = saved
        env.compute_t_min = False
    summary = evaluate.summarize(results, task)
    summary["mean_return"] = float(np.mean([r.ret for r in results]))
    return summary


if __name__ == "__main__":
    sys.exit(main())
