"""`agent-train`: the learner (agent/learner/: TD3 by default, DDPG) learning the task over the link to `sitl-run --lockstep`.

    agent-train (--udp PORT|HOST:PORT [--vehicles N] | --spawn N [--spawn-processes] | --ray ADDRESS [--workers N])
                [--config FILE] [--preset NAME] [--steps N | --episodes N] [--minutes M]
                [--seed S | --seeds S1,S2,...] [--out DIR] [--resume] [--eval-every N] [--eval-episodes N]
                [--final-episodes N]

With no other option it trains the ``td3`` preset from scratch for 300,000 env steps (agent
decisions), on the task's ``train:`` part (exploring starts, some in motion; training's own rules
and reward), evaluating every 10,000 steps on 20 held-out starts under the thesis rules. The
loop and its outputs are agent/training/trainer.py's; this module is the command line around it.

``--preset thesis`` reproduces the thesis setting (Lillicrap DDPG, every training episode a
thesis episode). ``--demo-episodes N`` (new runs) first fills the replay buffer with N episodes
flown by the PD baseline plus exploration noise (off by default; agent/learner/demos.py).

Many seeds at once: ``--seeds 41,42,43`` trains independent learners side by side on the same
vehicle process, the vehicles split evenly among them (``--spawn 48``: 16 each), one stacked learner
(agent/learner/ddpg.py: no seed's data reaches another). Each seed writes its own folder
``OUT/seed<S>`` (checkpoints, curves, training log); the run ends flying each seed's best.pt on
``--final-episodes`` (default 100) fresh held-out starts and prints a table per seed (env steps
and wall time to the first held-out evaluation at ≥ 90 % and ≥ 95 %, the final success and
T/T_min) with the median and range, also written to ``OUT/summary.json``.

``--resume`` continues from ``OUT/last.pt`` (each seed's, with ``--seeds``): weights, optimizers, noise, RNGs, step and episode
counters, the training-start sequence, and the replay buffer (unless it was saved with
``--no-save-replay``); its task and agent settings come from the checkpoint.

Link trouble is not a task outcome: a lost vehicle is waited for (``--link-wait`` s), a vehicle
that restarted under us is used afresh; either way the interrupted episode is discarded (its
transitions are not stored and it is not counted) and training continues.

Many vehicles (DESIGN §5, agent/vehicles/vector_env.py): ``--udp PORT --vehicles N`` trains on the first N
vehicles found there at once (one ``sitl-run --vehicles N`` on PORT, or ``sitl-run --instance i``
at PORT + 10·i), ``--spawn N`` on one ``sitl-run --vehicles N`` it starts itself (stopped at exit;
``--spawn-processes``: one per vehicle): one actor forward for all N a round, each vehicle its own
starts and noise, every vehicle's transitions into the replay buffer the step they are flown, the
updates at the preset's ratio (``update_every``/``gradient_steps`` per env step, counted over all
the vehicles' steps); a run with a fixed N and seed is reproducible. A vehicle that stops
answering is waited for briefly (a spawned one restarted); its episode is discarded and the
others go on. Evaluations fly the
held-out starts on all vehicles (the same results as on one); open training episodes are cut
then and stored as truncated. ``--ray ADDRESS --workers N`` collects on Ray workers instead, the
learner staying here (agent/vehicles/ray_workers.py; weights sent every ``--sync-every`` updates).

Config errors print one line naming the key and exit with status 2.
"""
from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path


from agent.vehicles import ray_workers
from agent.learner import checkpoint
from agent.learner.checkpoint import CheckpointError
from agent.learner.config import load_preset, read_preset
from agent.learner.ddpg import DDPG
from agent.learner.make import from_checkpoint, learner_class
from agent.vehicles.fleet import open_fleet
from agent.cli.options import add_vehicle_arguments, vehicle_argument_error
from agent.vehicles.link import LinkError
from agent.training.live import LiveViewError, TrainingLiveView
from agent.mdp.observation import ObservationBuilder
from agent.mdp.task import TaskConfig, load_task_config
from agent.training.trainer import POLICY_KIND, Progress, RunSettings, Trainer
from sitl import config
from sitl.config import ConfigError

DEFAULT_STEPS = 300_000


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="agent-train", description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_vehicle_arguments(p)
    p.add_argument("--sync-every", type=int, default=50, metavar="K",
                   help="with --ray: send the workers the actor's weights every K learner updates (default 50)")
    p.add_argument("--config", help="YAML file with 'task:' and/or 'agent:' sections overriding the defaults")
    p.add_argument("--preset", default="td3", help="learner preset: td3 (default), fast (DDPG), thesis, or a .yaml path")
    stop = p.add_mutually_exclusive_group()
    stop.add_argument("--steps", type=int, help=f"train until this many env steps (decisions) in total (default {DEFAULT_STEPS})")
    stop.add_argument("--episodes", type=int, help="train until this many episodes in total")
    p.add_argument("--minutes", type=float, metavar="M",
                   help="train until M minutes of wall clock have passed, evaluations included (a resumed run "
                        "counts its earlier time; the final evaluation comes after); alone: no step limit, "
                        "with --steps or --episodes: whichever comes first")
    p.add_argument("--seed", type=int, default=0, help="seed of the networks, noise, training and held-out starts")
    p.add_argument("--seeds", type=seed_list, metavar="S1,S2,...",
                   help="train one learner per seed side by side on the same vehicles (split evenly), "
                        "each in OUT/seed<S>; a table per seed at the end")
    p.add_argument("--final-episodes", type=int, metavar="N",
                   help="at the end, fly each seed's best.pt on N fresh held-out starts (default 100 with --seeds, else 0)")
    p.add_argument("--out", default="runs/train", help="folder for checkpoints, curves and the training log")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--eval-every", type=int, default=10_000, metavar="STEPS",
                   help="env steps between held-out evaluations (default 10000; 0 = none)")
    p.add_argument("--eval-episodes", type=int, default=20, help="held-out starts per evaluation (default 20)")
    p.add_argument("--stop-at-success", type=float, metavar="RATE",
                   help="stop once a held-out evaluation reaches this success rate (e.g. 0.95)")
    p.add_argument("--action-repeat", type=int, metavar="K",
                   help="new runs: the pilot decides every K control periods (default: the task's action_repeat)")
    p.add_argument("--init", metavar="CHECKPOINT",
                   help="new runs: start from this checkpoint's network weights (actor, critics and their targets); "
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


def seed_list(text: str) -> list[int]:
    """``41,42,43`` → [41, 42, 43] (distinct integers)."""
    try:
        seeds = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of integers: {text!r}") from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"give distinct seeds, got {text!r}")
    return seeds


def load_configs(args) -> tuple[TaskConfig, object]:
    """Task and agent settings from the shipped files, the preset (its agent: and task: sections)
    and the --config file (ConfigError names the key)."""
    user = None
    if args.config:
        user = config.read_yaml(args.config)
        config.check_sections(user, ("task", "agent"), args.config)
    preset = read_preset(args.preset)
    overrides = {"action_repeat": args.action_repeat}
    return load_task_config(user, overrides, preset), load_preset(args.preset, user)


def init_weights(agent: DDPG, path: str, k: int = 0) -> None:
    """Copy the networks of checkpoint ``path`` into ``agent`` (seed k's; the same networks, the same shapes)."""
    state = checkpoint.read(path)
    nets = agent.networks(k)
    try:
        theirs = {k for k, v in state.items() if isinstance(v, dict) and k.startswith(("actor", "critic"))
                  and not k.endswith("_opt")}
        if theirs != set(nets):
            raise KeyError(f"networks {sorted(theirs)} in the file, {sorted(nets)} here (DDPG has one critic, TD3 two)")
        agent.load_networks(state, k)
    except (KeyError, RuntimeError) as e:
        raise CheckpointError(f"{path}: networks do not fit this run's settings: {str(e).splitlines()[0]}") from None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    for name in ("steps", "episodes", "eval_episodes", "action_repeat", "demo_episodes", "eval_every", "sync_every",
                 "final_episodes"):
        v = getattr(args, name)
        low = 0 if name in ("eval_episodes", "demo_episodes", "eval_every", "final_episodes") else 1
        if v is not None and v < low:
            print(f"agent-train: --{name.replace('_', '-')}: must be >= {low}, got {v}", file=sys.stderr)
            return 2
    if args.minutes is not None and not args.minutes > 0:
        print(f"agent-train: --minutes: must be > 0, got {args.minutes}", file=sys.stderr)
        return 2
    if (why := vehicle_argument_error(args)) is not None:
        print(f"agent-train: {why}", file=sys.stderr)
        return 2
    if args.ray is not None and args.demo_episodes:
        print("agent-train: --demo-episodes flies the PD pilot here: not with --ray", file=sys.stderr)
        return 2
    seeds = args.seeds or [args.seed]
    if len(seeds) > 1 and (why := _seeds_error(args, len(seeds))) is not None:
        print(f"agent-train: --seeds: {why}", file=sys.stderr)
        return 2
    dirs = [out] if len(seeds) == 1 else [out / f"seed{s}" for s in seeds]
    resumed = extras = None
    try:
        if args.resume:
            states = []
            for d in dirs:
                if not (d / "last.pt").exists():
                    raise CheckpointError(f"{d / 'last.pt'}: no checkpoint to resume from")
                states.append(from_checkpoint(d / "last.pt"))
            agent, extra = states[0]
            if extra.get("kind") != POLICY_KIND:
                raise CheckpointError(f"{dirs[0] / 'last.pt'}: not an agent-train checkpoint")
            task = config.from_dict(TaskConfig, extra["task"], "task")
            extras = [e for _, e in states]
            resumed = [e["progress"] for e in extras]
            if len(seeds) > 1:                     # the seeds' own learners, stacked again
                stacked = DDPG(agent.obs_dim, agent.act_dim, agent.cfg, seeds=seeds)
                for k, d in enumerate(dirs):
                    stacked.load(d / "last.pt", k=k)
                agent = stacked
        else:
            task, agent_cfg = load_configs(args)
            agent = None
    except ConfigError as e:
        print(f"agent-train: {e}", file=sys.stderr)
        return 2
    except CheckpointError as e:
        print(f"agent-train: {e}", file=sys.stderr)
        return 1
    if task.obs_normalization == "running" and (args.ray is not None or len(seeds) > 1):
        print("agent-train: task.obs_normalization 'running' keeps statistics shared by every vehicle of one "
              "process: not with --ray or --seeds (scale11 or scale01)", file=sys.stderr)
        return 2
    given = args.steps is not None or args.episodes is not None or args.minutes is not None
    steps = args.steps if given else DEFAULT_STEPS
    repeat = extras[0].get("env", {}).get("action_repeat") if args.resume else task.action_repeat
    obs_dim = ObservationBuilder(task).obs_dim

    if agent is None:
        if len(seeds) > 1:
            if agent_cfg.uses_demonstrations:
                print("agent-train: --seeds: learning from demonstrations trains one seed at a time", file=sys.stderr)
                return 2
            agent = DDPG(obs_dim, 3, agent_cfg, seeds=seeds)
        else:
            agent = learner_class(agent_cfg)(obs_dim, 3, agent_cfg, seed=seeds[0])
        if args.init:
            try:
                for k in range(agent.K):
                    init_weights(agent, args.init, k)
            except CheckpointError as e:
                print(f"agent-train: {e}", file=sys.stderr)
                return 1
        meta = {"seed": seeds[0], "preset": args.preset, "udp": args.udp, "init": args.init}
    else:
        meta = dict(extras[0]["train"], udp=args.udp)
    meta.update(vehicles=args.vehicles if args.udp else args.spawn, spawn=args.spawn, ray=args.ray,
                workers=args.workers if args.ray else None, seeds=seeds if len(seeds) > 1 else None)

    live = spawned = fleet = rollouts = None
    try:
        live = TrainingLiveView(args.foxglove) if args.foxglove is not None else None
        if args.ray is not None:
            spec = ray_workers.WorkerSpec.of(task, agent, seeds[0], repeat,
                                             extras[0]["observation"] if args.resume else None,
                                             link_wait_s=min(args.link_wait, 60.0))
            rollouts = ray_workers.RayRollouts(args.ray, args.workers, spec, agent, sync_every=args.sync_every)
        else:
            fleet, spawned = open_fleet(args, task, compute_t_min=False, action_repeat=repeat, training=True)
            fleet.reconnect_s = args.link_wait if len(fleet) == 1 else min(args.link_wait, 10.0)
            if len(fleet) % len(seeds):
                raise ValueError(f"{len(fleet)} vehicles do not split evenly into {len(seeds)} seeds")
    except (LinkError, ValueError, LiveViewError, ray_workers.RayUnavailable) as e:
        print(f"agent-train: {e}", file=sys.stderr)
        for thing in (live, fleet, spawned):
            if thing is not None:
                (thing.stop if thing is spawned else thing.close)()
        return 1

    if fleet is not None and args.resume:
        fleet.envs[0].obs_builder.load_state_dict(extras[0]["observation"])
    final = args.final_episodes if args.final_episodes is not None else (100 if len(seeds) > 1 else 0)
    settings = RunSettings(steps=steps, episodes=args.episodes, eval_every=args.eval_every,
                           wall_s=None if args.minutes is None else 60.0 * args.minutes,
                           eval_episodes=args.eval_episodes, stop_at_success=args.stop_at_success,
                           checkpoint_every_s=args.checkpoint_every, save_replay=not args.no_save_replay,
                           link_wait_s=args.link_wait, demo_episodes=0 if args.resume else args.demo_episodes,
                           final_episodes=final)
    bar = Progress(args.progress_every)
    trainer = Trainer(fleet, agent, task, out, settings, meta, progress=bar, resumed=resumed, live=live,
                      rollouts=rollouts)
    if args.resume:
        trainer.load_rng_state([e.get("fleet_rng") or {"envs": [e["env_rng"]]} for e in extras])
        bar.line(f"agent-train: resumed from {dirs[0] / 'last.pt'}" + (f" (and {len(dirs) - 1} more seeds)" if len(dirs) > 1 else "")
                 + f" at step {agent.env_steps}, episode {trainer.state['episodes']}")
        for book in trainer.books:
            book.log.event(agent.env_steps, f"resumed from {book.out / 'last.pt'}")

    def on_sigterm(signum, frame):
        raise KeyboardInterrupt            # finish like Ctrl-C: last.pt, curves, the log renamed
    signal.signal(signal.SIGTERM, on_sigterm)
    try:
        trainer.run()
    except LinkError:
        return 1
    finally:
        if fleet is not None:
            fleet.close()
        if rollouts is not None:
            rollouts.close()
        if spawned is not None:
            spawned.stop()
            bar.line(f"agent-train: {spawned.report()}")
    return 0


def _seeds_error(args, k: int) -> str | None:
    """Why ``k`` seeds cannot train side by side with these options, or None."""
    if args.ray is not None:
        return "Ray workers train one seed at a time"
    if args.demo_episodes:
        return "--demo-episodes flies the PD pilot for one seed"
    n = args.spawn if args.spawn is not None else args.vehicles
    if n % k:
        return f"{n} vehicles do not split evenly into {k} seeds (give a multiple of {k})"
    return None


if __name__ == "__main__":
    sys.exit(main())
