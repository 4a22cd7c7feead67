"""`agent-fly`: fly a pilot over the link without exploration noise and print thesis Table 1.

    agent-fly (--udp PORT [--vehicles N] | --spawn N | --ray ADDRESS [--workers N])
              [--policy PATH] [--pilot ddpg|pd] [--episodes N] [--seed S]
              [--scenario thesis|motion] [--json PATH] [--plot DIR] [--config FILE] [--optimal FILE ...]
    agent-fly (--udp PORT | --spawn 1) --mission [FILE] [--start N,E,D] [--pass-radius M] [--json PATH]

``--pilot ddpg`` (default) flies a checkpoint written by agent-train (``--policy``; without it the
shipped default policy, agent/policies/default.pt) with the task settings it was trained on;
``--pilot pd`` flies the classical PD baseline (agent/pilots/pd_pilot.py) through the same episodes, so
both appear in the same table. Starts are random on the task's sphere, drawn from ``--seed``
(a stream of their own: neither the training starts nor its held-out evaluation starts).
A ``--config`` file's ``task:`` section changes the scenario (radius, terminal distance, time
limit, target) but not what the policy observes.

``--scenario motion`` (thesis "future work"): the same starts, but each flight begins in motion —
random velocity, roll, pitch and rates (agent.mdp.evaluate.MOTION_SCENARIO, set by the vehicle's
reset in motion) — under the same rules; the table and the JSON name it. T_min is a bound from
rest, so time_over_tmin is null there.

``--json PATH`` writes exactly: episodes, success_rate, final_distance_m {min, max, mean, std},
completion_time_s {min, max, mean, std} (successful episodes; null if none), time_over_tmin
{mean, max}, scenario {name, radius_m, terminal_distance_m, time_limit_s, motion}, and policy
{algorithm, preset, env_steps, demonstrations, observation}: what flew (``--pilot pd``:
algorithm "pd", demonstrations 0, observation null); and per_episode, a row per episode in
episode order {index, start_ned, elevation_deg (of the target seen from the start), reason,
success, final_distance_m, time_s, T_min_s, time_over_tmin}; and by_elevation, printed beside
Table 1 too (agent.mdp.evaluate.elevation_bands): T/T_min by the target's elevation, and with
``--optimal FILE`` (``bench/optimal_flight.py --json FILE``, the search costs minutes a start) the
slack against the fastest flight the vehicle itself is known to fly from each start.
``--plot DIR`` writes 3-D trajectory figures like thesis Figs 10–12: ``trajectory-1..3.png``
(start, target, path of the first three episodes) and ``trajectories.png`` (all of them).

``--mission`` flies the mission on the vehicle (``--mission FILE``: a QGC .plan or WPL file,
uploaded first) leg by leg from one reset, each waypoint the policy's target from whatever motion
the last leg left, long legs split into sub-goals, and prints each leg's time against T_min beside
the onboard controller's flight of the same mission (agent/cli/mission.py; docs/autopilot.md).

Many vehicles (DESIGN §5): ``--udp PORT --vehicles N`` flies the first N vehicles found there at
once: the N systems of one ``sitl-run --lockstep --vehicles N`` on PORT, or those at PORT + 10·i
(``sitl-run --lockstep --instance i``); ``--spawn N`` starts one ``sitl-run --lockstep --vehicles N``
on a free loopback port itself (``--spawn-processes``: N ``sitl-run``, one per vehicle; recording
into ``--spawn-log-dir``) and stops it at exit; ``--ray ADDRESS --workers N`` flies on Ray
workers, each with its own vehicle (agent/vehicles/ray_workers.py).
Each episode's start is drawn by its index, so the per-episode results and the summary are the
same whatever flies them (agent/vehicles/rollouts.py); per-episode lines come as episodes end.
"""
from __future__ import annotations

import argparse
import json
import sys
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

from agent.cli.options import add_mission_arguments, add_vehicle_arguments, mission_argument_error, vehicle_argument_error
from sitl.launch import exit_without_teardown

# numpy, the link, the task and the rest are imported where they are used: --spawn N starts its
# vehicles first, so their start-up overlaps this process's imports (agent/cli/options.py)
if TYPE_CHECKING:
    from agent.mdp.task import TaskConfig

FLY_STREAM = 0xF1E5        # seeds agent-fly's starts apart from training and its held-out starts
SCENARIO_KEYS = ("radius_m", "terminal_distance_m", "time_limit_s", "target_ned", "start_sampling",
                 "divergence", "divergence_after_steps", "divergence_angle_deg")
# Task keys added after the first checkpoints were written, with the values those policies flew
# with (full moment authority, no near-field copy); a checkpoint that has them keeps its own.
LEGACY_TASK = {"action_moment_scale": 1.0, "obs_near_field_m": 0.0, "train": {"start": "task", "rules": {}}}


def default_policy_path() -> Path:
    return Path(str(resources.files("agent") / "policies" / "default.pt"))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="agent-fly", description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_vehicle_arguments(p)
    p.add_argument("--policy", help="checkpoint from agent-train (default: the shipped agent/policies/default.pt)")
    p.add_argument("--pilot", choices=("ddpg", "pd"), default="ddpg", help="ddpg (a policy) or pd (classical baseline)")
    p.add_argument("--episodes", type=int, default=100, help="episodes to fly (default 100, as thesis Table 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    p.add_argument("--scenario", choices=("thesis", "motion"), default="thesis",
                   help="thesis (at rest, level; default) or motion (random initial velocity, attitude, rates)")
    p.add_argument("--json", metavar="PATH", help="write the summary as JSON")
    p.add_argument("--plot", metavar="DIR", help="write 3-D trajectory figures (thesis Figs 10-12)")
    p.add_argument("--config", metavar="FILE", help="YAML with a 'task:' section changing the scenario")
    p.add_argument("--optimal", metavar="FILE", action="append",
                   help="bench/optimal_flight.py --json output: T/T_opt by elevation where known (repeatable)")
    add_mission_arguments(p)
    return p


def load_pilot(args, user: dict | None):
    """(task config, the policy or None for pd, title, the checkpoint's extra or None) for
    --pilot/--policy. The policy is an agent.pilots.policy.LoadedPolicy: read and flown without torch."""
    from agent.learner.checkpoint import CheckpointError
    from agent.mdp.task import TaskConfig, load_task_config
    from sitl import config
    from sitl.config import ConfigError
    if args.pilot == "pd":
        # PD computes the coefficients itself, every control period: no moment scale, no repeat
        task = load_task_config(user, {"action_moment_scale": 1.0, "action_repeat": 1})
        return task, None, "PD baseline (agent/pilots/pd_pilot.py)", None
    from agent.pilots import policy
    path = policy_path(args)
    loaded = policy.load(path)
    extra = loaded.extra
    if extra.get("kind") != policy.POLICY_KIND:
        raise CheckpointError(f"{path}: not a policy written by agent-train (no task/observation settings)")
    trained = {**LEGACY_TASK, "action_repeat": extra.get("env", {}).get("action_repeat", 1), **extra["task"]}
    if user and isinstance(user.get("task"), dict):
        for key, value in user["task"].items():
            if key not in SCENARIO_KEYS:
                raise ConfigError(f"task.{key}: cannot change when flying a trained policy "
                                  f"(scenario keys: {', '.join(SCENARIO_KEYS)})")
            trained[key] = value
    task = config.from_dict(TaskConfig, trained, "task")
    return task, loaded, f"{loaded.algorithm.upper()} policy {path}", extra


def policy_path(args) -> Path:
    """The checkpoint --policy names, or the shipped one; CheckpointError if it is not there."""
    from agent.learner.checkpoint import CheckpointError
    path = Path(args.policy) if args.policy else default_policy_path()
    if not path.exists():
        raise CheckpointError(f"{path}: policy not found" + ("" if args.policy else
                              " (no shipped default policy; train one with agent-train, or fly --pilot pd)"))
    return path


def policy_facts(loaded, task: TaskConfig, extra: dict | None) -> dict:
    """The ``policy`` block of the JSON: the checkpoint's own (agent-train writes it), or, for
    checkpoints older than that block, the same facts read from the rest of the checkpoint."""
    from agent.mdp.observation import describe as describe_observation
    if loaded is None:
        return {"algorithm": "pd", "preset": None, "env_steps": 0, "demonstrations": 0, "observation": None}
    if "policy" in extra:
        return extra["policy"]
    return {"algorithm": loaded.algorithm, "preset": extra.get("train", {}).get("preset"),
            "env_steps": loaded.env_steps, "demonstrations": int(extra.get("progress", {}).get("demo_episodes", 0)),
            "observation": describe_observation(task)}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.episodes < 1:
        print(f"agent-fly: --episodes: must be >= 1, got {args.episodes}", file=sys.stderr)
        return 2
    if (why := vehicle_argument_error(args) or mission_argument_error(args)) is not None:
        print(f"agent-fly: {why}", file=sys.stderr)
        return 2
    spawned = None
    if args.spawn is not None:
        # launched before the pilot and its modules are loaded: their start-up overlaps that;
        # open_fleet waits for them to listen
        from agent.vehicles.errors import LinkError
        from agent.vehicles.spawn import SpawnedVehicles
        try:
            spawned = SpawnedVehicles(args.spawn, log_dir=args.spawn_log_dir, config=args.spawn_config,
                                      per_process=args.spawn_processes).launch()
        except LinkError as e:
            print(f"agent-fly: {e}", file=sys.stderr)
            return 1
    try:
        if args.mission is not None:
            from agent.cli import mission
            return mission.main(args, spawned, load_pilot, policy_facts)
        return _main(args, spawned)
    finally:
        if spawned is not None and not spawned._stopped:
            spawned.stop()


def _main(args, spawned) -> int:
    from agent.mdp import evaluate
    from agent.learner.checkpoint import CheckpointError
    from agent.vehicles.link import LinkError
    from sitl import config
    from sitl.config import ConfigError
    try:
        user = None
        if args.config:
            user = config.read_yaml(args.config)
            config.check_sections(user, ("task",), args.config)
        task, loaded, title, extra = load_pilot(args, user)
        optima = evaluate.read_optima(args.optimal, task, args.scenario) if args.optimal else None
    except ConfigError as e:
        print(f"agent-fly: {e}", file=sys.stderr)
        return 2
    except CheckpointError as e:
        print(f"agent-fly: {e}", file=sys.stderr)
        return 1
    starts = evaluate.heldout_starts(task, args.episodes, args.seed, stream=FLY_STREAM)

    def report(index, r):
        print(f"episode {index + 1:3d}: {r.reason:<8} distance {r.final_distance_m:6.3f} m  time {r.t_s:6.2f} s  "
              f"T_min {r.T_min_s:5.2f} s", file=sys.stderr, flush=True)
    try:
        if args.ray is not None:
            results = fly_on_ray(args, task, loaded, extra, starts, report)
        else:
            results = fly_here(args, task, loaded, extra, starts, report, spawned)
    except LinkError as e:
        print(f"agent-fly: {e}", file=sys.stderr)
        return 1
    except FlyError as e:
        print(f"agent-fly: {e}", file=sys.stderr)
        return e.status
    summary = evaluate.summarize(results, task, args.scenario)
    summary["policy"] = policy_facts(loaded, task, extra)
    print(evaluate.format_table(summary, results, title=f"Pilot: {title}"))
    summary["per_episode"] = evaluate.episode_rows(results, task)
    summary["by_elevation"] = evaluate.elevation_bands(summary["per_episode"], optima=optima)
    print(evaluate.format_bands(summary["by_elevation"]))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(summary, indent=2) + "\n")
    if args.plot:
        for path in plot_trajectories(results, task, Path(args.plot)):
            print(f"wrote {path}")
    return 0


class FlyError(RuntimeError):
    """A problem that ends agent-fly with ``status`` and one line."""

    def __init__(self, text: str, status: int = 1):
        super().__init__(text)
        self.status = status


def flying_policy(pilot: str, env, loaded, extra):
    """The batch policy that flies ``env``'s vehicles: the PD baseline, or the loaded checkpoint's
    actor on the observation it was trained with (FlyError, status 2, if the sizes differ)."""
    from agent.pilots.pd_pilot import env_policy
    from agent.vehicles.rollouts import actor_policy, batch_policy
    if pilot == "pd":
        return batch_policy(env_policy(env.info_vehicle))
    if extra.get("observation") is not None:
        env.obs_builder.load_state_dict(extra["observation"])
    env.obs_builder.freeze()
    if env.observation_space.shape[0] != loaded.obs_dim:
        raise FlyError(f"the policy observes {loaded.obs_dim} values, this task gives "
                       f"{env.observation_space.shape[0]}", 2)
    return actor_policy(loaded.policy)


def fly_here(args, task, loaded, extra, starts, report, spawned=None) -> list:
    """The episodes on this machine's vehicles (--udp [--vehicles N] or --spawn N)."""
    from agent.mdp import evaluate
    from agent.vehicles.fleet import open_fleet
    from agent.vehicles.rollouts import fly_episodes
    try:
        fleet, spawned = open_fleet(args, task, spawned=spawned, record_path=bool(args.plot))
    except ValueError as e:
        raise FlyError(str(e)) from None
    try:
        env = fleet.envs[0]
        policy = flying_policy(args.pilot, env, loaded, extra)
        motions = evaluate.scenario_motions(args.scenario, args.episodes, args.seed, env.v_max_mps)
        return fly_episodes(fleet, policy, list(zip(range(args.episodes), starts, motions)), on_result=report,
                            t_min_ahead=True)
    finally:
        fleet.close()
        if spawned is not None:
            spawned.stop()
            print(f"agent-fly: {spawned.report()}", file=sys.stderr)


def fly_on_ray(args, task, loaded, extra, starts, report) -> list:
    """The episodes on Ray workers (--ray ADDRESS --workers N), split over them."""
    from agent.mdp import evaluate
    from agent.vehicles import ray_workers
    from agent.mdp.observation import ObservationBuilder
    try:
        ray_workers.import_ray()
    except ray_workers.RayUnavailable as e:
        raise FlyError(str(e)) from None
    agent = None
    if loaded is not None:         # the workers rebuild the learner's actor from its config and weights
        from agent.learner.make import from_checkpoint
        agent, _ = from_checkpoint(policy_path(args), acting=True)
    observation = extra.get("observation") if agent is not None else None
    if agent is not None and ObservationBuilder(task).obs_dim != agent.obs_dim:
        raise FlyError(f"the policy observes {agent.obs_dim} values, this task gives "
                       f"{ObservationBuilder(task).obs_dim}", 2)
    spec = ray_workers.WorkerSpec.of(task, agent, args.seed, task.action_repeat, observation,
                                     record_path=bool(args.plot))
    rollouts = ray_workers.RayRollouts(args.ray, args.workers, spec, agent)
    try:
        v_max = rollouts.info_vehicle.v_max_mps
        motions = evaluate.scenario_motions(args.scenario, args.episodes, args.seed, v_max)
        results = rollouts.evaluate(list(zip(range(args.episodes), starts, motions)))
    finally:
        rollouts.close()
    for index, r in enumerate(results):
        report(index, r)
    return results


def plot_trajectories(results, task: TaskConfig, out_dir: Path) -> list[Path]:
    """3-D figures (N, E, altitude = −D) of start, target and path, like thesis Figs 10–12."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    tx, ty, tz = task.target_ned

    def draw(ax, episodes):
        for r in episodes:
            xs, ys, zs = zip(*r.path)
            ax.plot(xs, ys, [-z for z in zs], lw=1.2)
            ax.scatter([r.start[0]], [r.start[1]], [-r.start[2]], color="tab:blue", s=18)
        ax.scatter([tx], [ty], [-tz], color="tab:red", marker="*", s=120, label="target")
        ax.set_xlabel("N [m]")
        ax.set_ylabel("E [m]")
        ax.set_zlabel("altitude [m]")

    written = []
    for i, r in enumerate(results[:3], 1):
        fig = plt.figure(figsize=(6, 5))
        ax = fig.add_subplot(projection="3d")
        draw(ax, [r])
        ax.set_title(f"Episode {i}: {r.reason}, {r.t_s:.2f} s (T_min {r.T_min_s:.2f} s), "
                     f"final distance {r.final_distance_m:.2f} m", fontsize=9)
        ax.legend(["path", "start", "target"], loc="upper left", fontsize=8)
        path = out_dir / f"trajectory-{i}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    draw(ax, results)
    ax.set_title(f"{len(results)} episodes: start (blue), target (red star), path", fontsize=9)
    path = out_dir / "trajectories.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    return written


def cli() -> None:
    """The console script (and ``python -m agent.cli.fly``): :func:`main`, then out without the
    interpreter's module teardown (sitl.launch.exit_without_teardown; the same for any number of vehicles)."""
    exit_without_teardown(main())


if __name__ == "__main__":
    cli()
