"""Env steps/s of the vector env (agent/vector_env.py) with a zero policy, side by side: N vehicles
in one ``sitl-run --lockstep --vehicles N`` against N ``sitl-run --lockstep`` processes.

    python bench/bench_vector_env.py                 # N = 1, 4, 16; ~4 s of stepping each
    python bench/bench_vector_env.py --n 1 4 16 64 --seconds 5

An env step is one agent decision of one vehicle (``action_repeat`` control periods, the task's
default 2). Training mode (exploring starts, training's rules), T_min off, the policy's cost
left out (zero actions): what the pilot's side of the link and the vehicles cost. Each row runs
after a warm-up of 20 rounds; episodes that end are reset by the vector env's autoreset, so the
resets are in the figure. Prints the CPU model and one line per (layout, N).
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

from agent.fleet import Fleet                   # noqa: E402
from agent.spawn import SpawnedVehicles         # noqa: E402
from agent.task import load_task_config         # noqa: E402
from agent.vector_env import VehicleVectorEnv   # noqa: E402


def cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def rate(n: int, per_process: bool, seconds: float, log_dir: str) -> tuple[float, float]:
    """(env steps/s, rounds/s) of the vector env over ``n`` spawned vehicles."""
    task = load_task_config()
    with SpawnedVehicles(n, log_dir=log_dir, record=False, per_process=per_process) as spawned:
        fleet = Fleet.connect(spawned.addresses, task, n=n, training=True, compute_t_min=False, log=lambda t: None)
        envs = VehicleVectorEnv(fleet)
        try:
            envs.reset(seed=1)
            zeros = np.zeros((n, 3))
            for _ in range(20):
                envs.step(zeros)
            rounds, t0 = 0, time.perf_counter()
            while (elapsed := time.perf_counter() - t0) < seconds:
                envs.step(zeros)
                rounds += 1
        finally:
            envs.close()
    return rounds * n / elapsed, rounds / elapsed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[1, 4, 16])
    ap.add_argument("--seconds", type=float, default=4.0)
    args = ap.parse_args(argv)
    print(f"CPU: {cpu_model()} ({os.cpu_count()} logical CPUs); zero policy, training mode, action_repeat 2")
    print(f"{'N':>4} {'one sitl-run --vehicles N':>28} {'N sitl-run processes':>24}")
    with tempfile.TemporaryDirectory(prefix="bench-vector-env-") as logs:
        for n in args.n:
            one, one_r = rate(n, False, args.seconds, logs)
            many, many_r = rate(n, True, args.seconds, logs)
            print(f"{n:>4} {one:>14.0f} steps/s ({one_r:5.0f} r/s) {many:>10.0f} steps/s ({many_r:5.0f} r/s)"
                  f"   one/many {one / many:4.2f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
