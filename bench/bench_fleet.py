"""Many vehicles, many workers: collection, evaluation and training side by side in one run (ratios).

0. **The command line**: the wall time of ``agent-fly --episodes 24`` (the shipped policy) on one
   vehicle, ``--vehicles 2``, ``--spawn 1`` and ``--spawn 2``, the whole command (imports,
   connecting, flying; the spawned ones also starting, recording and stopping their vehicles, so
   ``--spawn 2`` is compared with ``--spawn 1`` as well); every summary must be the same.
1. **Collection**: env steps/s (agent decisions) of training rollouts — TD3's behaviour policy,
   no learning — with 1, 2, 4 vehicles in one pilot process (agent/vehicles/fleet.py) and with 1, 2 Ray
   workers (agent/vehicles/ray_workers.py), against the 1-vehicle figure of the same run.
2. **Evaluation**: the wall time of an ``--eval-episodes`` evaluation (default 100) of the shipped
   policy, on the same configurations; every summary must equal the 1-vehicle one. In one pilot
   process T_min is solved by a helper while the vehicles fly, as ``agent-fly`` does
   (agent.mdp.tmin.Ahead); each Ray worker solves its own starts' before flying them.
3. **Training**: ``--train-steps`` steps of agent-train's loop (agent/training/trainer.py, td3 preset, no
   evaluations): learner updates/s, env steps/s and the learner's idle share (wall time not spent
   in updates), counted from the first update on, with N = 1, 2, 4 vehicles and Ray workers.
4. **Sample efficiency** (``--efficiency-steps``, 0 = skip): held-out success and mean final
   distance vs env steps for N = 1 and N = max(--vehicles) at the same updates-per-step ratio
   (the preset's one update per stored step), evaluated every fifth of the run on 20 starts.
5. **Ray's own cost**: start-up of a local runtime, the memory of its processes (alone and with
   workers), and the per-batch overhead (driver round trip − the worker's own flying time).

This machine is shared, so sections 0–3 measure each configuration ``--reps`` times, the
configurations interleaved (A B C A B C …), and print the median (and the range). Vehicles are
spawned here (agent/vehicles/spawn.py, not recorded). ``--no-ray`` leaves Ray out. The default run takes
about 12 minutes on the 2-core VM (its output: README, Benchmarks).

    python bench/bench_fleet.py [--vehicles 1 2 4] [--workers 1 2] [--reps 3] [--collect-steps 2000]
                                [--eval-episodes 100] [--train-steps 3000] [--efficiency-steps 20000]
                                [--cli-only]   (section 0 only)
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from agent.mdp import evaluate
from agent.cli import fly
from agent.learner.config import load_preset
from agent.learner.ddpg import DDPG
from agent.learner.make import from_checkpoint
from agent.vehicles.env import SitlEnv
from agent.vehicles.fleet import Fleet
from agent.mdp.observation import ObservationBuilder
from agent.vehicles.rollouts import TrainingRollouts, actor_policy, fly_episodes, vehicle_seed
from agent.vehicles.spawn import SpawnedVehicles
from agent.mdp.task import load_task_config
from agent.training.trainer import RunSettings, Trainer
from sitl.launch import free_udp_port

def quiet(text: str) -> None:
    """A fleet's messages, unheard (a benchmark's output is its table)."""


def learner(task, seed=0) -> DDPG:
    return DDPG(ObservationBuilder(task).obs_dim, 3, load_preset("td3"), seed=seed)


def rss_mb(pids) -> float:
    total = 0
    for pid in pids:
        try:
            for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
        except OSError:
            pass
    return total / 1024


def ray_pids(exclude=()) -> set[int]:
    """Processes of Ray's runtime and its workers (by command line), other than ``exclude``."""
    out = set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) in exclude or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if any(k in cmd for k in ("raylet", "gcs_server", "ray::", "ray/_private", "ray/dashboard",
                                  "default_worker", "log_monitor")):
            out.add(int(d.name))
    return out


def median_range(values, digits: int = 2) -> str:
    return f"{statistics.median(values):.{digits}f} ({min(values):.{digits}f}-{max(values):.{digits}f})"


def interleaved(configs: dict, reps: int, measure) -> dict:
    """``measure(name, thing)`` for every configuration, ``reps`` rounds, interleaved."""
    out = {name: [] for name in configs}
    for _ in range(reps):
        for name, thing in configs.items():
            out[name].append(measure(name, thing))
    return out


# -- 0. the command line ---------------------------------------------------------------------------
def cli_rows(reps: int, episodes: int, tmp: Path) -> tuple[dict, bool]:
    """Wall time of agent-fly on 1 vehicle, --vehicles 2 (the vehicles at P, P + 10), --spawn 1 and
    --spawn 2 (the pilot starts, records and stops its vehicles: compared with --spawn 1 too)."""
    while True:
        base = free_udp_port()
        if base + 10 < 65536:
            break
    # recording, as sitl-run does by default (and as the spawned ones do): like for like
    spawned = SpawnedVehicles(2, log_dir=tmp / "cli", ports=[base, base + 10], per_process=True).start()
    try:
        Fleet.connect(spawned.addresses, load_task_config(), log=quiet).close()     # both answer
        common = ["--episodes", str(episodes), "--seed", "7"]
        commands = {"agent-fly --udp P": ["--udp", str(base)],
                    "agent-fly --udp P --vehicles 2": ["--udp", str(base), "--vehicles", "2"],
                    "agent-fly --spawn 1": ["--spawn", "1", "--spawn-log-dir", str(tmp / "cli-spawn")],
                    "agent-fly --spawn 2": ["--spawn", "2", "--spawn-log-dir", str(tmp / "cli-spawn")]}
        summaries = {}

        def measure(name, extra_args):
            js = tmp / "cli.json"
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "agent.cli.fly", *extra_args, *common, "--json", str(js)],
                               capture_output=True, text=True, timeout=600)
            dt = time.perf_counter() - t0
            assert r.returncode == 0, r.stderr
            summaries.setdefault(name, json.loads(js.read_text()))
            return dt
        times = interleaved(commands, reps, measure)
    finally:
        spawned.stop()
    same = len({json.dumps(s, sort_keys=True) for s in summaries.values()}) == 1
    return times, same


# -- 1. collection ---------------------------------------------------------------------------------
def collect(rollouts, steps: int) -> float:
    """Env steps/s of training rollouts until ``steps`` are flown (nothing is learned). Each window
    starts afresh: open episodes are cut, and Ray batches still in flight land uncounted."""
    rollouts.cut()
    if not isinstance(rollouts, TrainingRollouts):
        rollouts.next_episodes()                  # what was in flight: flown before this window
    t0, n = time.perf_counter(), 0
    while n < steps:
        for ep in rollouts.next_episodes():
            n += len(ep.rewards)
    return n / (time.perf_counter() - t0)


# -- 3. training -----------------------------------------------------------------------------------
def train(fleet_or_none, agent, task, out: Path, steps: int, rollouts=None, eval_every=0, eval_episodes=20,
          seed=0):
    """agent-train's loop for ``steps`` more env steps; (env steps/s, updates/s, idle share, trainer),
    the rates counted from the first update on (after the preset's warm-up steps)."""
    busy, first = [0.0], []                  # time in updates; (time, env steps, updates) at the first one
    update = agent.update

    def timed_update():
        t = time.perf_counter()
        if not first:
            first.append((t, agent.env_steps, agent.updates))
        try:
            return update()
        finally:
            busy[0] += time.perf_counter() - t
    agent.update = timed_update
    settings = RunSettings(steps=agent.env_steps + steps, eval_every=eval_every, eval_episodes=eval_episodes,
                           checkpoint_every_s=1e9, save_replay=False)
    trainer = Trainer(fleet_or_none, agent, task, out, settings,
                      {"seed": seed, "preset": "td3", "udp": None, "init": None}, rollouts=rollouts)
    trainer.run()
    t1 = time.perf_counter()
    agent.update = update
    if not first:
        return float("nan"), float("nan"), float("nan"), trainer
    t0, s0, u0 = first[0]
    wall = t1 - t0
    return (agent.env_steps - s0) / wall, (agent.updates - u0) / wall, 1.0 - busy[0] / wall, trainer


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--vehicles", type=int, nargs="+", default=[1, 2, 4])
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--cli-episodes", type=int, default=24)
    p.add_argument("--collect-steps", type=int, default=2000)
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--train-steps", type=int, default=3000)
    p.add_argument("--efficiency-steps", type=int, default=20000)
    p.add_argument("--no-ray", action="store_true")
    p.add_argument("--cli-only", action="store_true", help="section 0 only")
    args = p.parse_args(argv)

    print(f"host: {platform.machine()}, {os.cpu_count()} CPUs, load "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())} at start; medians of {args.reps} interleaved runs "
          f"(range in brackets)", flush=True)
    tmp = Path(tempfile.mkdtemp(prefix="bench-fleet-"))
    task = load_task_config()
    fly_task, _, _, extra = fly.load_pilot(fly.build_parser().parse_args(["--udp", "1"]), None)
    shipped, _ = from_checkpoint(fly.default_policy_path(), acting=True)    # Ray workers rebuild the learner
    items = [(k, s, None) for k, s in enumerate(evaluate.heldout_starts(fly_task, args.eval_episodes, 0,
                                                                        stream=fly.FLY_STREAM))]

    # 0 -------------------------------------------------------------------------------------------
    cli, cli_same = cli_rows(args.reps, args.cli_episodes, tmp)
    print(f"\n0. The command line: agent-fly, the shipped policy, {args.cli_episodes} episodes, whole command")
    t1, s1 = statistics.median(cli["agent-fly --udp P"]), statistics.median(cli["agent-fly --spawn 1"])
    print(f"{'command':<34}{'wall s, median (range)':>24}  {'vs --udp P':>10}  {'vs --spawn 1':>12}")
    for name, ts in cli.items():
        t = statistics.median(ts)
        print(f"{name:<34}{median_range(ts):>24}  {t1 / t:>9.2f}x  {s1 / t:>11.2f}x")
    print(f"the same summary (JSON) from all four: {'yes' if cli_same else 'NO'}", flush=True)
    if args.cli_only:
        return 0 if cli_same else 1

    spawned = {n: SpawnedVehicles(n, log_dir=tmp / f"v{n}", record=False).start() for n in args.vehicles}
    ray = ray_workers = None
    ray_cost, remote = {}, {}
    try:
        fleets = {n: Fleet.connect(spawned[n].addresses, task, n=n, log=quiet, compute_t_min=False, training=True)
                  for n in args.vehicles}
        for n, fleet in fleets.items():
            for i, env in enumerate(fleet.envs):
                env.reset(seed=vehicle_seed(0, i))
        collectors = {}
        for n, fleet in fleets.items():
            agent = learner(task)
            agent.env_steps = agent.cfg.warmup_steps        # the behaviour policy past warm-up: actor + noise
            collectors[f"{n} vehicle{'s' * (n > 1)}"] = TrainingRollouts(fleet, agent, 0)
        if not args.no_ray:
            from agent.vehicles import ray_workers
            ray = ray_workers.import_ray()
            before = ray_pids()
            t0 = time.perf_counter()
            ray.init(num_cpus=2 * sum(args.workers), include_dashboard=False, configure_logging=False,
                     object_store_memory=ray_workers.LOCAL_OBJECT_STORE_BYTES, log_to_driver=False)
            ray_cost["startup_s"] = time.perf_counter() - t0
            time.sleep(2.0)
            ray_cost["runtime_mb"] = rss_mb(ray_pids(before))
            for w in args.workers:
                agent = learner(task)
                agent.env_steps = agent.cfg.warmup_steps
                t0 = time.perf_counter()
                ro = ray_workers.RayRollouts("local", w, ray_workers.WorkerSpec.of(task, agent, 0, task.action_repeat),
                                             agent, log=quiet)
                ray_cost[f"up_{w}"] = time.perf_counter() - t0
                remote[w] = ro
                collectors[f"{w} Ray worker{'s' * (w > 1)}"] = ro
            ray_cost["with_workers_mb"] = rss_mb(ray_pids(before))
        for c in collectors.values():                        # warm-up, untimed: first forwards, caches
            collect(c, 200)

        # 1 ---------------------------------------------------------------------------------------
        sps = interleaved(collectors, args.reps, lambda name, c: collect(c, args.collect_steps))
        for ro in remote.values():
            ro.cut()                                     # the batches in flight land
            ro.close()
        batches = [b for ro in remote.values() for b in ro.batches]
        print(f"\n1. Collection ({args.collect_steps} env steps a run; TD3 behaviour policy, no learning)")
        print(f"{'':<18}{'env steps/s':>22}{'vs 1 vehicle':>15}")
        base = statistics.median(next(iter(sps.values())))
        for name, v in sps.items():
            print(f"{name:<18}{median_range(v, 0):>22}{statistics.median(v) / base:>14.2f}x")
        sys.stdout.flush()

        # 2 ---------------------------------------------------------------------------------------
        evaluators = {}
        for n, fleet in fleets.items():
            envs = [SitlEnv(env.link, fly_task) for env in fleet.envs]
            for env in envs[1:]:
                env.obs_builder = envs[0].obs_builder
            envs[0].obs_builder.load_state_dict(extra["observation"])
            envs[0].obs_builder.freeze()
            evaluators[f"{n} vehicle{'s' * (n > 1)}"] = Fleet(envs, log=quiet)
        eval_remote = {}
        if ray is not None:
            for w in args.workers:
                spec = ray_workers.WorkerSpec.of(fly_task, shipped, 0, fly_task.action_repeat, extra["observation"])
                eval_remote[w] = ray_workers.RayRollouts("local", w, spec, shipped, log=quiet)
                evaluators[f"{w} Ray worker{'s' * (w > 1)}"] = eval_remote[w]
        summaries = {}

        def evaluation(name, thing):
            t0 = time.perf_counter()
            if isinstance(thing, Fleet):
                results = fly_episodes(thing, actor_policy(shipped.flying_actor), items, t_min_ahead=True)
            else:
                results = thing.evaluate(items)
            dt = time.perf_counter() - t0
            summaries.setdefault(name, evaluate.summarize(results, fly_task))
            return dt
        for name, thing in evaluators.items():           # warm-up, untimed
            fly_episodes(thing, actor_policy(shipped.flying_actor), items[:2]) if isinstance(thing, Fleet) \
                else thing.evaluate(items[:2])
        walls = interleaved(evaluators, args.reps, evaluation)
        for ro in eval_remote.values():
            ro.close()
        first = next(iter(summaries.values()))
        print(f"\n2. Evaluation of the shipped policy, {args.eval_episodes} episodes (seed 0)")
        print(f"{'':<18}{'wall s':>22}{'speed-up':>11}   summary = 1 vehicle's")
        base = statistics.median(next(iter(walls.values())))
        for name, v in walls.items():
            print(f"{name:<18}{median_range(v):>22}{base / statistics.median(v):>10.2f}x   "
                  f"{'yes' if summaries[name] == first else 'NO'}")
        sys.stdout.flush()

        # 3 ---------------------------------------------------------------------------------------
        trainers = {}
        for n, fleet in fleets.items():
            trainers[f"{n} vehicle{'s' * (n > 1)}"] = (fleet, None)
        if ray is not None:
            for w in args.workers:
                agent = learner(task)
                spec = ray_workers.WorkerSpec.of(task, agent, 0, task.action_repeat)
                trainers[f"{w} Ray worker{'s' * (w > 1)}"] = (None, (spec, agent, w))
        runs = {}

        def training(name, thing):
            fleet, on_ray = thing
            if on_ray is None:
                agent = runs.setdefault(name, learner(task))
                out = train(fleet, agent, task, tmp / f"train-{name.replace(' ', '')}", args.train_steps)
            else:
                spec, agent, w = on_ray
                ro = ray_workers.RayRollouts("local", w, spec, agent, log=quiet)
                try:
                    out = train(None, agent, task, tmp / f"train-{name.replace(' ', '')}", args.train_steps,
                                rollouts=ro)
                finally:
                    ro.close()
            return out[:3]
        rates = interleaved(trainers, args.reps, training)
        print(f"\n3. Training, {args.train_steps} env steps a run of agent-train's loop (td3 preset: 1 update per "
              f"stored step after {load_preset('td3').warmup_steps} warm-up steps; the same learner goes on "
              f"run after run; rates from its first update on; no evaluations)")
        print(f"{'':<18}{'env steps/s':>22}{'updates/s':>11}{'learner idle':>14}{'steps/s vs 1':>14}")
        base = statistics.median([r[0] for r in next(iter(rates.values()))])
        for name, v in rates.items():
            steps_s = [r[0] for r in v]
            print(f"{name:<18}{median_range(steps_s, 0):>22}"
                  f"{statistics.median(r[1] for r in v):>11.0f}{100 * statistics.median(r[2] for r in v):>13.0f} %"
                  f"{statistics.median(steps_s) / base:>13.2f}x")
        sys.stdout.flush()
        overhead = [b["round_s"] - b["busy_s"] for b in batches]
        if overhead:
            ray_cost["batch_overhead_ms"] = 1000 * statistics.median(overhead)
            ray_cost["batch_busy_ms"] = 1000 * statistics.median(b["busy_s"] for b in batches)
            ray_cost["batch_steps"] = statistics.median(b["steps"] for b in batches)
    finally:
        for fleet in locals().get("fleets", {}).values():
            fleet.close()
        for s in spawned.values():
            s.stop()
        if ray is not None:
            ray.shutdown()

    # 4 -------------------------------------------------------------------------------------------
    if args.efficiency_steps:
        print(f"\n4. Sample efficiency: held-out evaluation (20 thesis starts) vs env steps, "
              f"{args.efficiency_steps} steps, the same updates per step, seed 1")
        curves = {}
        for n in sorted({1, max(args.vehicles)}):
            with SpawnedVehicles(n, log_dir=tmp / f"eff{n}", record=False) as sp:
                fleet = Fleet.connect(sp.addresses, task, n=n, log=quiet, compute_t_min=False, training=True)
                try:
                    for i, env in enumerate(fleet.envs):
                        env.reset(seed=vehicle_seed(1, i))
                    *_, trainer = train(fleet, learner(task, seed=1), task, tmp / f"eff{n}" / "run",
                                        args.efficiency_steps, eval_every=max(args.efficiency_steps // 5, 1), seed=1)
                    lines = trainer.curves.evals_path.read_text().splitlines()
                    header = lines[0].split(",")
                    curves[n] = [dict(zip(header, r.split(","))) for r in lines[1:]]
                finally:
                    fleet.close()
        print(f"{'':<9}" + "".join(f"{f'N = {n}: env steps  success  mean distance':>44}" for n in curves))
        for j in range(max(len(c) for c in curves.values())):
            cells = []
            for c in curves.values():
                r = c[j] if j < len(c) else None
                cells.append(" " * 44 if r is None else
                             f"{int(r['step']):>23} {100 * float(r['success_rate']):>7.0f} %"
                             f"{float(r['mean_final_distance_m']):>11.3f} m")
            print(f"{'eval ' + str(j + 1):<9}" + "".join(cells))

    # 5 -------------------------------------------------------------------------------------------
    if ray_cost:
        print("\n5. Ray's own cost (local runtime on this machine)")
        print(f"start-up of a local runtime: {ray_cost['startup_s']:.1f} s; its processes "
              f"{ray_cost['runtime_mb']:.0f} MB resident; with {sum(args.workers)} workers (each: torch and "
              f"its own sitl-run) {ray_cost['with_workers_mb']:.0f} MB")
        for w in args.workers:
            print(f"  {w} worker{'s' * (w > 1)} up and connected to their vehicles in {ray_cost[f'up_{w}']:.1f} s")
        if "batch_overhead_ms" in ray_cost:
            print(f"per-batch overhead (driver round trip - the worker's own flying time), median: "
                  f"{ray_cost['batch_overhead_ms']:.1f} ms for a batch of ~{ray_cost['batch_steps']:.0f} steps "
                  f"(flying it: {ray_cost['batch_busy_ms']:.0f} ms)")
    print(f"\nload {' '.join(f'{x:.2f}' for x in os.getloadavg())} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
