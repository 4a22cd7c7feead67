"""`agent-train`: the learner (agent/learner/: TD3 by default, DDPG) learning the task over the link to `sitl-run --lockstep`.

    agent-train (--udp PORT|HOST:PORT [--vehicles N] | --spawn N [--spawn-processes] | --ray ADDRESS [--workers N])
                [--config FILE] [--preset NAME] [--steps N | --episodes N]
                [--seed S] [--out DIR] [--resume] [--eval-every N] [--eval-episodes N]

With no other option it trains the ``td3`` preset from scratch for 300,000 env steps (agent
decisions), on the task's ``train:`` part (exploring starts, some in motion; training's own rules
and reward), evaluating every 10,000 steps on 20 held-out starts under the thesis rules. The
loop and its outputs are agent/trainer.py's; this module is the command line around it.

``--preset thesis`` reproduces the thesis setting (Lillicrap DDPG, every training episode a
thesis episode). ``--demo-episodes N`` (new runs) first fills the replay buffer with N episodes
flown by the PD baseline plus exploration noise (off by default; agent/learner/demos.py).

``--resume`` continues from ``OUT/last.pt``: weights, optimizers, noise, RNGs, step and episode
counters, the training-start sequence, and the replay buffer (unless it was saved with
``--no-save-replay``); its task and agent settings come from the checkpoint.

Link trouble is not a task outcome: a lost vehicle is waited for (``--link-wait`` s), a vehicle
that restarted under us is used afresh; either way the interrupted episode is discarded (its
transitions are not stored and it is not counted) and training continues.

Many vehicles (DESIGN §5, agent/rollouts.py): ``--udp PORT --vehicles N`` trains on the first N
vehicles found there at once (one ``sitl-run --vehicles N`` on PORT, or ``sitl-run --instance i``
at PORT + 10·i), ``--spawn N`` on one ``sitl-run --vehicles N`` it starts itself (stopped at exit;
``--spawn-processes``: one per vehicle): one batched actor
inference per round, each vehicle its own starts and noise, every episode into the one replay
buffer with the updates its steps owe (the updates-per-step ratio of one vehicle); a run with a
fixed N and seed is reproducible. A vehicle that stops answering is waited for briefly (a spawned
one restarted) or dropped; its episode is discarded and the others go on. Evaluations fly the
held-out starts on all vehicles (the same results as on one); open training episodes are cut
then and stored as truncated. ``--ray ADDRESS --workers N`` collects on Ray workers instead, the
learner staying here (agent/ray_workers.py; weights sent every ``--sync-every`` updates).

Config errors print one line naming the key and exit with status 2.
"""
from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path


from agent import ray_workers
from agent.learner import checkpoint
from agent.learner.checkpoint import CheckpointError
from agent.learner.config import load_preset, read_preset
from agent.learner.ddpg import DDPG
from agent.learner.make import from_checkpoint, learner_class
from agent.fleet import open_fleet
from agent.options import add_vehicle_arguments, vehicle_argument_error
from agent.link import LinkError
from agent.live import LiveViewError, TrainingLiveView
from agent.observation import ObservationBuilder
from agent.rollouts import vehicle_seed
from agent.task import TaskConfig, load_task_config
from agent.trainer import POLICY_KIND, Progress, RunSettings, Trainer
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
    p.add_argument("--seed", type=int, default=0, help="seed of the networks, noise, training and held-out starts")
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


def init_weights(agent: DDPG, path: str) -> None:
    """Copy the networks of checkpoint ``path`` into ``agent`` (the same networks, the same shapes)."""
    state = checkpoint.read(path)
    nets = agent.networks()
    try:
        theirs = {k for k, v in state.items() if isinstance(v, dict) and k.startswith(("actor", "critic"))
                  and not k.endswith("_opt")}
        if theirs != set(nets):
            raise KeyError(f"networks {sorted(theirs)} in the file, {sorted(nets)} here (DDPG has one critic, TD3 two)")
        agent.load_networks(state)
    except (KeyError, RuntimeError) as e:
        raise CheckpointError(f"{path}: networks do not fit this run's settings: {str(e).splitlines()[0]}") from None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    last_path = out / "last.pt"
    for name in ("steps", "episodes", "eval_episodes", "action_repeat", "demo_episodes", "eval_every", "sync_every"):
        v = getattr(args, name)
        low = 0 if name in ("eval_episodes", "demo_episodes", "eval_every") else 1
        if v is not None and v < low:
            print(f"agent-train: --{name.replace('_', '-')}: must be >= {low}, got {v}", file=sys.stderr)
            return 2
    if (why := vehicle_argument_error(args)) is not None:
        print(f"agent-train: {why}", file=sys.stderr)
        return 2
    if args.ray is not None and args.demo_episodes:
        print("agent-train: --demo-episodes flies the PD pilot here: not with --ray", file=sys.stderr)
        return 2
    resumed = None
    try:
        if args.resume:
            if not last_path.exists():
                raise CheckpointError(f"{last_path}: no checkpoint to resume from")
            agent, extra = from_checkpoint(last_path)
            if extra.get("kind") != POLICY_KIND:
                raise CheckpointError(f"{last_path}: not an agent-train checkpoint")
            task = config.from_dict(TaskConfig, extra["task"], "task")
            resumed = extra["progress"]
        else:
            task, agent_cfg = load_configs(args)
            agent = None
    except ConfigError as e:
        print(f"agent-train: {e}", file=sys.stderr)
        return 2
    except CheckpointError as e:
        print(f"agent-train: {e}", file=sys.stderr)
        return 1
    if args.ray is not None and task.obs_normalization == "running":
        print("agent-train: task.obs_normalization 'running' keeps statistics in one process: not with --ray "
              "(scale11 or scale01)", file=sys.stderr)
        return 2
    steps = args.steps if args.steps is not None or args.episodes is not None else DEFAULT_STEPS
    repeat = extra.get("env", {}).get("action_repeat") if args.resume else task.action_repeat
    obs_dim = ObservationBuilder(task).obs_dim

    if agent is None:
        agent = learner_class(agent_cfg)(obs_dim, 3, agent_cfg, seed=args.seed)
        if args.init:
            try:
                init_weights(agent, args.init)
            except CheckpointError as e:
                print(f"agent-train: {e}", file=sys.stderr)
                return 1
        meta = {"seed": args.seed, "preset": args.preset, "udp": args.udp, "init": args.init}
    else:
        meta = dict(extra["train"], udp=args.udp)
    meta.update(vehicles=args.vehicles if args.udp else args.spawn, spawn=args.spawn, ray=args.ray,
                workers=args.workers if args.ray else None)

    live = spawned = fleet = rollouts = None
    try:
        live = TrainingLiveView(args.foxglove) if args.foxglove is not None else None
        if args.ray is not None:
            spec = ray_workers.WorkerSpec.of(task, agent, args.seed, repeat,
                                             extra["observation"] if args.resume else None,
                                             link_wait_s=min(args.link_wait, 60.0))
            rollouts = ray_workers.RayRollouts(args.ray, args.workers, spec, agent, sync_every=args.sync_every)
        else:
            fleet, spawned = open_fleet(args, task, compute_t_min=False, action_repeat=repeat, training=True)
            fleet.reconnect_s = args.link_wait if len(fleet) == 1 else min(args.link_wait, 10.0)
    except (LinkError, ValueError, LiveViewError, ray_workers.RayUnavailable) as e:
        print(f"agent-train: {e}", file=sys.stderr)
        if live is not None:
            live.close()
        return 1

    if fleet is not None:
        if args.resume:
            fleet.envs[0].obs_builder.load_state_dict(extra["observation"])
        else:
            for i, env in enumerate(fleet.envs):
                env.reset(seed=vehicle_seed(args.seed, i))
    settings = RunSettings(steps=steps, episodes=args.episodes, eval_every=args.eval_every,
                           eval_episodes=args.eval_episodes, stop_at_success=args.stop_at_success,
                           checkpoint_every_s=args.checkpoint_every, save_replay=not args.no_save_replay,
                           link_wait_s=args.link_wait, demo_episodes=0 if args.resume else args.demo_episodes)
    bar = Progress(args.progress_every)
    trainer = Trainer(fleet, agent, task, out, settings, meta, progress=bar, resumed=resumed, live=live,
                      rollouts=rollouts)
    if args.resume:
        trainer.rollouts.load_rng_state(extra.get("fleet_rng") or {"envs": [extra["env_rng"]]})
        bar.line(f"agent-train: resumed from {last_path} at step {agent.env_steps}, episode {trainer.state['episodes']}")
        trainer.log.event(agent.env_steps, f"resumed from {last_path}")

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


if __name__ == "__main__":
    sys.exit(main())
