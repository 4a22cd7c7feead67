"""Many vehicles, many workers: collection, evaluation and training side by side in one run (ratios).

1. **Collection**: env steps/s (agent decisions) of training rollouts — TD3's behaviour policy,
   no learning — with 1, 2, 4 vehicles in one pilot process (agent/fleet.py) and with 1, 2 Ray
   workers (agent/ray_workers.py), against the 1-vehicle figure of the same run.
2. **Evaluation**: the wall time of an ``--eval-episodes`` evaluation (default 100) of the shipped
   policy, on the same configurations; every summary must equal the 1-vehicle one.
3. **Training**: ``--train-steps`` steps of agent-train's loop (agent/trainer.py, td3 preset,
   no evaluations): learner updates/s, env steps/s, and the learner's idle share (wall time not
   spent in updates) with N = 1, 2, 4 vehicles and on the Ray workers.
4. **Sample efficiency** (``--efficiency-steps``, 0 = skip): held-out success and mean final
   distance vs env steps for N = 1 and N = 4 at the same updates-per-step ratio (one update per
   stored step, the preset's), evaluated every fifth of the run on 20 held-out starts.
5. **Ray's own cost**: start-up of a local runtime, the memory of its processes (before and with
   the workers), and the per-batch overhead (driver round trip − the worker's own flying time).

Vehicles are spawned here (agent/spawn.py, not recorded). ``--no-ray`` leaves Ray out.

    python bench/bench_fleet.py [--vehicles 1 2 4] [--workers 1 2] [--collect-steps 3000]
                                [--eval-episodes 100] [--train-steps 4000] [--efficiency-steps 10000]
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

from agent import evaluate, fly
from agent.ddpg import DDPG, load_preset
from agent.fleet import Fleet
from agent.observation import ObservationBuilder
from agent.rollouts import TrainingRollouts, actor_policy, fly_episodes, vehicle_seed
from agent.spawn import SpawnedVehicles
from agent.task import load_task_config
from agent.trainer import RunSettings, Trainer


def fleet_here(n: int, task, tmp: Path, **env_kwargs):
    spawned = SpawnedVehicles(n, log_dir=tmp / f"v{n}", record=False).start()
    fleet = Fleet.connect(spawned.addresses, task, revive=spawned.restart, log=lambda text: None, **env_kwargs)
    return fleet, spawned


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
    """Processes of Ray's runtime and workers (by command line), other than ``exclude``."""
    out = set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) in exclude or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if "ray" in cmd and ("raylet" in cmd or "gcs_server" in cmd or "ray::" in cmd or "/ray/" in cmd
                             or "default_worker" in cmd or "dashboard" in cmd or "log_monitor" in cmd):
            out.add(int(d.name))
    return out


# -- 1. collection -----------------------------------------------------------------------------------
def collect(rollouts, agent, steps: int, warmup: int = 300) -> float:
    """Env steps/s of training rollouts until ``steps`` are flown (nothing is learned), after
    ``warmup`` untimed steps (first forwards, caches)."""
    n = 0
    while n < warmup:
        for ep in rollouts.next_episodes():
            n += len(ep.rewards)
    t0, n = time.perf_counter(), 0
    while n < steps:
        for ep in rollouts.next_episodes():
            n += len(ep.rewards)
    return n / (time.perf_counter() - t0)


# -- 3. training -------------------------------------------------------------------------------------
def train(fleet_or_none, agent, task, out: Path, steps: int, rollouts=None, eval_every=0, eval_episodes=20,
          seed=0):
    """agent-train's loop for ``steps``; (env steps/s, updates/s, idle share, trainer), the rates
    counted from the first update on (after the preset's warm-up steps)."""
    busy = [0.0]
    first = []                          # (time, env steps, updates) at the first update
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
    settings = RunSettings(steps=steps, eval_every=eval_every, eval_episodes=eval_episodes, checkpoint_every_s=1e9,
                           save_replay=False)
    trainer = Trainer(fleet_or_none, agent, task, out, settings, {"seed": seed, "preset": "td3", "udp": None,
                                                                  "init": None}, rollouts=rollouts)
    trainer.run()
    t1 = time.perf_counter()
    if not first:
        return float("nan"), float("nan"), float("nan"), trainer
    t0, s0, u0 = first[0]
    wall = t1 - t0
    return (agent.env_steps - s0) / wall, (agent.updates - u0) / wall, 1.0 - busy[0] / wall, trainer


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--vehicles", type=int, nargs="+", default=[1, 2, 4])
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--collect-steps", type=int, default=3000)
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--train-steps", type=int, default=4000)
    p.add_argument("--efficiency-steps", type=int, default=20000)
    p.add_argument("--no-ray", action="store_true")
    args = p.parse_args(argv)

    print(f"host: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"load {' '.join(f'{x:.2f}' for x in os.getloadavg())} at start")
    task_train = load_task_config()
    tmp = Path(tempfile.mkdtemp(prefix="bench-fleet-"))
    ray = None
    rows_collect, rows_eval, rows_train = [], [], []
    fly_task, shipped, _, extra = fly.load_pilot(fly.build_parser().parse_args(["--udp", "1"]), None)
    starts = evaluate.heldout_starts(fly_task, args.eval_episodes, 0, stream=fly.FLY_STREAM)
    items = [(k, s, None) for k, s in enumerate(starts)]

    for n in args.vehicles:
        fleet, spawned = fleet_here(n, task_train, tmp, compute_t_min=False, training=True)
        try:
            for i, env in enumerate(fleet.envs):
                env.reset(seed=vehicle_seed(0, i))
            agent = learner(task_train)
            agent.env_steps = agent.cfg.warmup_steps       # the behaviour policy past warm-up: actor + noise
            rows_collect.append((f"{n} vehicle{'s' * (n > 1)}", collect(TrainingRollouts(fleet, agent, 0), agent,
                                                                        args.collect_steps)))
        finally:
            fleet.close()
            spawned.stop()
        fleet, spawned = fleet_here(n, fly_task, tmp)
        try:
            fleet.envs[0].obs_builder.load_state_dict(extra["observation"])
            fleet.envs[0].obs_builder.freeze()
            fly_episodes(fleet, actor_policy(shipped.actor), items[:2])       # warm-up, untimed
            t0 = time.perf_counter()
            results = fly_episodes(fleet, actor_policy(shipped.actor), items)
            rows_eval.append((f"{n} vehicle{'s' * (n > 1)}", time.perf_counter() - t0,
                              evaluate.summarize(results, fly_task)))
        finally:
            fleet.close()
            spawned.stop()
        fleet, spawned = fleet_here(n, task_train, tmp, compute_t_min=False, training=True)
        try:
            for i, env in enumerate(fleet.envs):
                env.reset(seed=vehicle_seed(0, i))
            rows_train.append((f"{n} vehicle{'s' * (n > 1)}",
                               *train(fleet, learner(task_train), task_train, tmp / f"train{n}", args.train_steps)[:3]))
        finally:
            fleet.close()
            spawned.stop()

    ray_cost = {}
    if not args.no_ray:
        from agent import ray_workers
        ray = ray_workers.import_ray()
        before = ray_pids()
        t0 = time.perf_counter()
        ray.init(num_cpus=max(args.workers), include_dashboard=False,
                 object_store_memory=ray_workers.LOCAL_OBJECT_STORE_BYTES, configure_logging=False,
                 log_to_driver=False)
        ray_cost["startup_s"] = time.perf_counter() - t0
        time.sleep(1.0)
        runtime = ray_pids(before)
        ray_cost["runtime_mb"] = rss_mb(runtime)
        batches = []
        for w in args.workers:
            agent = learner(task_train)
            agent.env_steps = agent.cfg.warmup_steps
            t0 = time.perf_counter()
            ro = ray_workers.RayRollouts("local", w, ray_workers.WorkerSpec.of(task_train, agent, 0,
                                                                              task_train.action_repeat),
                                         agent, log=lambda text: None)
            ray_cost[f"workers_up_s_{w}"] = time.perf_counter() - t0
            ray_cost[f"with_{w}_workers_mb"] = rss_mb(ray_pids(before))
            try:
                rows_collect.append((f"{w} Ray worker{'s' * (w > 1)}", collect(ro, agent, args.collect_steps)))
                for handle in list(ro._inflight):          # let the batches in flight land
                    ro._take(handle)
                batches += ro.batches
            finally:
                ro.close()
            ro = ray_workers.RayRollouts("local", w, ray_workers.WorkerSpec.of(fly_task, shipped, 0, fly_task.action_repeat,
                                                                              extra["observation"]),
                                         shipped, log=lambda text: None)
            try:
                ro.evaluate(items[:2 * w])                                       # warm-up, untimed
                t0 = time.perf_counter()
                results = ro.evaluate(items)
                rows_eval.append((f"{w} Ray worker{'s' * (w > 1)}", time.perf_counter() - t0,
                                  evaluate.summarize(results, fly_task)))
            finally:
                ro.close()
            agent = learner(task_train)
            ro = ray_workers.RayRollouts("local", w, ray_workers.WorkerSpec.of(task_train, agent, 0,
                                                                              task_train.action_repeat),
                                         agent, log=lambda text: None)
            try:
                rows_train.append((f"{w} Ray worker{'s' * (w > 1)}",
                                   *train(None, agent, task_train, tmp / f"rtrain{w}", args.train_steps, rollouts=ro)[:3]))
            finally:
                ro.close()
        overhead = [b["round_s"] - b["busy_s"] for b in batches]
        ray_cost["batch_overhead_ms"] = 1000 * statistics.median(overhead) if overhead else float("nan")
        ray_cost["batch_busy_ms"] = 1000 * statistics.median(b["busy_s"] for b in batches) if batches else float("nan")
        ray_cost["batch_steps"] = statistics.median(b["steps"] for b in batches) if batches else 0
        ray.shutdown()

    base = rows_collect[0][1]
    print(f"\n1. Collection ({args.collect_steps} env steps each; TD3 behaviour policy, no learning)")
    print(f"{'':<18}{'env steps/s':>14}{'vs 1 vehicle':>15}")
    for name, sps in rows_collect:
        print(f"{name:<18}{sps:>14.0f}{sps / base:>14.2f}x")
    base_t, base_summary = rows_eval[0][1], rows_eval[0][2]
    print(f"\n2. Evaluation of the shipped policy, {args.eval_episodes} episodes (seed 0)")
    print(f"{'':<18}{'wall s':>10}{'speed-up':>11}   summary = 1 vehicle's")
    for name, t, summary in rows_eval:
        print(f"{name:<18}{t:>10.2f}{base_t / t:>10.2f}x   {'yes' if summary == base_summary else 'NO'}")
    print(f"\n3. Training, {args.train_steps} env steps of agent-train's loop (td3 preset: 1 update per step "
          f"after {load_preset('td3').warmup_steps} warm-up steps; rates from the first update on; no evaluations)")
    print(f"{'':<18}{'env steps/s':>13}{'updates/s':>11}{'learner idle':>14}{'steps/s vs 1':>14}")
    for name, sps, ups, idle in rows_train:
        print(f"{name:<18}{sps:>13.0f}{ups:>11.0f}{100 * idle:>13.0f} %{sps / rows_train[0][1]:>13.2f}x")

    if args.efficiency_steps:
        print(f"\n4. Sample efficiency: held-out evaluation (20 thesis starts) vs env steps, "
              f"{args.efficiency_steps} steps, same updates per step")
        curves = {}
        for n in sorted({1, max(args.vehicles)}):
            fleet, spawned = fleet_here(n, task_train, tmp, compute_t_min=False, training=True)
            try:
                for i, env in enumerate(fleet.envs):
                    env.reset(seed=vehicle_seed(1, i))
                *_, trainer = train(fleet, learner(task_train, seed=1), task_train, tmp / f"eff{n}",
                                    args.efficiency_steps, eval_every=max(args.efficiency_steps // 5, 1), seed=1)
                rows = trainer.curves.evals_path.read_text().splitlines()[1:]
                curves[n] = [r.split(",") for r in rows]
            finally:
                fleet.close()
                spawned.stop()
        header = (Path(tmp / "eff1" / "evals.csv").read_text().splitlines()[0]).split(",")
        k_step, k_succ, k_dist = header.index("step"), header.index("success_rate"), header.index("mean_final_distance_m")
        print(f"{'':<12}" + "".join(f"{f'N = {n}: step, success, distance':>40}" for n in curves))
        for j in range(max(len(c) for c in curves.values())):
            cells = []
            for n, c in curves.items():
                if j < len(c):
                    r = c[j]
                    cells.append(f"{int(r[k_step]):>14} {100 * float(r[k_succ]):>8.0f} % {float(r[k_dist]):>10.3f} m")
                else:
                    cells.append(" " * 40)
            print(f"{'eval ' + str(j + 1):<12}" + "".join(f"{x:>40}" for x in cells))

    if ray_cost:
        print("\n5. Ray's own cost (local runtime on this machine)")
        print(f"start-up of a local runtime: {ray_cost['startup_s']:.1f} s; its processes: "
              f"{ray_cost['runtime_mb']:.0f} MB resident")
        for w in args.workers:
            print(f"  with {w} worker{'s' * (w > 1)} (each: torch + its own sitl-run): up in "
                  f"{ray_cost[f'workers_up_s_{w}']:.1f} s, Ray processes {ray_cost[f'with_{w}_workers_mb']:.0f} MB")
        print(f"per-batch overhead (driver round trip - worker's flying time), median: "
              f"{ray_cost['batch_overhead_ms']:.1f} ms per batch of ~{ray_cost['batch_steps']:.0f} steps "
              f"(flying it: {ray_cost['batch_busy_ms']:.0f} ms)")
    print(f"\nload {' '.join(f'{x:.2f}' for x in os.getloadavg())} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
