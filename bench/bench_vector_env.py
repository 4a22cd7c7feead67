"""Env steps/s of the vector env (agent/vehicles/vector_env.py) with a zero policy, side by side: N vehicles
in one ``sitl-run --lockstep --vehicles N`` against N ``sitl-run --lockstep`` processes.

    python bench/bench_vector_env.py                 # N = 1, 4, 16; 3 interleaved runs of ~3 s each
    python bench/bench_vector_env.py --n 1 4 16 64 --seconds 5 --repeats 5

An env step is one agent decision of one vehicle (``action_repeat`` control periods, the task's
default 2). Training mode (exploring starts, training's rules), T_min off, the policy's cost
left out (zero actions): what the pilot's side of the link and the vehicles cost. Each row runs
after a warm-up of 20 rounds; episodes that end are reset by the vector env's autoreset, so the
resets are in the figure. Prints the CPU model and, per N and layout, the median env steps/s of
the runs (min-max), and the CPU time per env step of the pilot and of the vehicles (medians).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.vehicles.fleet import Fleet          # noqa: E402
from agent.vehicles.spawn import SpawnedVehicles  # noqa: E402
from agent.mdp.task import load_task_config     # noqa: E402
from agent.vehicles.vector_env import VehicleVectorEnv  # noqa: E402
from machine import cpu_model, cpu_s   # bench/machine.py


def rate(n: int, per_process: bool, seconds: float, log_dir: str) -> tuple[float, float, float]:
    """(env steps/s, pilot CPU ms per env step, vehicles' CPU ms per env step) of the vector env
    over ``n`` spawned vehicles."""
    task = load_task_config()
    with SpawnedVehicles(n, log_dir=log_dir, record=False, per_process=per_process) as spawned:
        fleet = Fleet.connect(spawned.addresses, task, n=n, training=True, compute_t_min=False, log=lambda t: None)
        envs = VehicleVectorEnv(fleet)
        try:
            envs.reset(seed=1)
            zeros = np.zeros((n, 3))
            for _ in range(20):
                envs.step(zeros)
            pids = [p.pid for p in spawned.procs]
            vehicles0, pilot0 = sum(map(cpu_s, pids)), time.process_time()
            rounds, t0 = 0, time.perf_counter()
            while (elapsed := time.perf_counter() - t0) < seconds:
                envs.step(zeros)
                rounds += 1
            steps = rounds * n
            pilot, vehicles = time.process_time() - pilot0, sum(map(cpu_s, pids)) - vehicles0
        finally:
            envs.close()
    return steps / elapsed, pilot / steps * 1e3, vehicles / steps * 1e3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[1, 4, 16])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    print(f"CPU: {cpu_model()} ({os.cpu_count()} logical CPUs); load average {os.getloadavg()[0]:.1f}; "
          f"zero policy, training mode, action_repeat 2; {args.repeats} interleaved runs of {args.seconds:g} s")
    print(f"{'N':>4}  {'layout':<26} {'env steps/s (min-max)':>24}  {'pilot CPU':>10} {'vehicle CPU':>12} (ms/env step)")
    with tempfile.TemporaryDirectory(prefix="bench-vector-env-") as logs:
        for n in args.n:
            runs = {False: [], True: []}
            for _ in range(args.repeats):
                for per_process in (False, True):
                    runs[per_process].append(rate(n, per_process, args.seconds, logs))
            medians = {}
            for per_process, rs in runs.items():
                sps = sorted(r[0] for r in rs)
                medians[per_process] = float(np.median(sps))
                name = f"{n} sitl-run processes" if per_process else f"one sitl-run --vehicles {n}"
                print(f"{n:>4}  {name:<26} {medians[per_process]:>8.0f} ({sps[0]:.0f}-{sps[-1]:.0f}){'':>6}"
                      f"  {np.median([r[1] for r in rs]):>10.3f} {np.median([r[2] for r in rs]):>12.3f}", flush=True)
            print(f"{'':>6}one process / N processes: {medians[False] / medians[True]:.2f}x", flush=True)
    print(f"load average after: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
