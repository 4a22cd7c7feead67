"""Where a pilot loses time: speed and tilt along flights from chosen starts (docs/learning.md).

For each pilot (trained policies given with --policy, and the PD baseline) it flies starts at the
given elevations (the target seen from the start: 0 horizontal, +90 straight up) and azimuths,
10 m out (the task's radius), under the evaluation's rules, on one spawned `sitl-run --lockstep`,
and prints per flight: outcome, T / T_min, peak speed, the speed 5 m and 2 m from the target and
on crossing the sphere, and the peak tilt and when it was reached.

    python bench/flight_profile.py [--policy PATH ...] [--elevations 0 15] [--azimuths 0 90 180 270]

Not a benchmark of speed: a diagnostic (it measures flights, not the machine).
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.mdp import evaluate                       # noqa: E402
from agent.cli import fly
from agent.vehicles.fleet import Fleet                 # noqa: E402
from agent.pilots.pd_pilot import env_policy           # noqa: E402
from agent.vehicles.spawn import SpawnedVehicles       # noqa: E402
from agent.mdp.task import tilt_deg                    # noqa: E402


def start_at(target, radius: float, elevation_deg: float, azimuth_deg: float) -> tuple[float, float, float]:
    """The start (NED) from which the target appears at this elevation (up positive) and azimuth."""
    e, a = math.radians(elevation_deg), math.radians(azimuth_deg)
    offset = radius * np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    return tuple(np.asarray(target, dtype=float) + offset)       # below the target (z down) when e > 0


def sample(env) -> tuple[float, float, float, float]:
    """Time, distance to the target, speed and tilt of the env's vehicle now."""
    s = env.state
    return env.t, math.dist(s.position, env.target), float(np.linalg.norm(s.velocity)), tilt_deg(s.phi, s.theta)


def pilot(name: str | None, address: str, log):
    """(title, fleet, policy(obs, env)) for a policy path, None (the shipped one) or 'pd'."""
    argv = ["--udp", "1"] + (["--pilot", "pd"] if name == "pd" else ["--policy", name] if name else [])
    task, agent, title, extra = fly.load_pilot(fly.build_parser().parse_args(argv), None)
    fleet = Fleet.connect([address], task, log=log)
    env = fleet.envs[0]
    if agent is None:
        return title, fleet, env_policy(env.info_vehicle)
    env.obs_builder.load_state_dict(extra["observation"])
    env.obs_builder.freeze()
    return title, fleet, lambda obs, env: agent.policy.act(obs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", action="append", default=None, help="a policy checkpoint (default: the shipped one)")
    ap.add_argument("--elevations", type=float, nargs="+", default=[0.0, 15.0])
    ap.add_argument("--azimuths", type=float, nargs="+", default=[0.0, 90.0, 180.0, 270.0])
    args = ap.parse_args(argv)
    names = (args.policy or [None]) + ["pd"]
    with tempfile.TemporaryDirectory() as tmp, SpawnedVehicles(1, log_dir=tmp, record=False) as spawned:
        for name in names:
            title, fleet, policy = pilot(name, spawned.addresses[0], log=lambda text: None)
            env = fleet.envs[0]
            rows: list[tuple[float, float, float, float]] = []    # t, distance, speed, tilt per decision

            def logged(obs, env, policy=policy):
                rows.append(sample(env))
                return policy(obs, env)
            print(title)
            print("  elev    az  outcome   T/T_min  peak v  v@5m  v@2m  v_cross  peak tilt (at)")
            for elevation in args.elevations:
                for azimuth in args.azimuths:
                    rows.clear()
                    r = evaluate.run_episode(env, logged, start=start_at(env.target, env.task.radius_m,
                                                                         elevation, azimuth))
                    rows.append(sample(env))                          # the state that ended it
                    t, d, v, tilt = np.array(rows).T
                    at = lambda m: v[np.argmin(abs(d - m))]       # noqa: E731
                    print(f"  {elevation:4.0f}  {azimuth:4.0f}  {r.reason:8s}  {r.t_s / r.T_min_s:6.2f}  {v.max():6.2f}"
                          f"  {at(5.0):4.1f}  {at(2.0):4.1f}  {v[-1]:7.2f}  {tilt.max():5.1f}° ({t[tilt.argmax()]:.2f} s)")
            fleet.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
