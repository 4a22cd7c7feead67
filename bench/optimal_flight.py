"""How fast can this vehicle fly each start at all? Open-loop optimal flights on the full dynamics.

T_min (agent/mdp/tmin.py) is the bound of a point mass that can point its thrust anywhere at once;
the quadcopter must first rotate to tilt its thrust, its moments are capped and it decides every
``action_repeat`` control periods. agent/mdp/optimal_flight.py searches, for each start, the shortest
flight the vehicle itself can fly (its dynamics in torch, a bisection on the number of periods);
this tool gives it the PD pilot's flights as first guesses and replays every flight it finds on
sitl.vehicle.Vehicle, the vehicle's own code: only the replay counts, so the times bound the best
possible completion time from above; a policy can do no better than the optimum, which is at or
below them.

    python bench/optimal_flight.py [--episodes 100] [--seed 2026] [--moment-scale 0.5] [--json PATH]

The starts are agent-fly's (``agent-fly --episodes E --seed S`` flies the same ones), so the
table compares with docs/learning.md's rows for those starts, and ``--json PATH`` writes each
start's flight time for ``agent-fly --optimal PATH`` (T/T_opt by elevation). Not a timed benchmark.
"""
from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.mdp import evaluate                                   # noqa: E402
from agent.cli.fly import FLY_STREAM                         # noqa: E402
from agent.vehicles.link import VehicleInfo                  # noqa: E402
from agent.mdp.optimal_flight import (coefficients, first_periods_inside, parameters,  # noqa: E402
                                  shortest_flights)
from agent.pilots.pd_pilot import PDPilot                    # noqa: E402
from agent.mdp.task import load_task_config                 # noqa: E402
from agent.mdp.tmin import sphere_job, t_min_many            # noqa: E402
from sitl.frames import Euler                                 # noqa: E402
from sitl.params import VEHICLE_PARAMS                        # noqa: E402
from sitl.settings import load_sim_settings                  # noqa: E402
from sitl.vehicle import Vehicle, load_vehicle_params        # noqa: E402

BINS = [(-90, -60), (-60, -30), (-30, 0), (0, 30), (30, 60), (60, 90)]


# -- flights on the vehicle's own code ---------------------------------------------------------
def fly(params, sim, start, target, repeat, radius, decide, max_periods):
    """Fly sitl.vehicle.Vehicle from rest at ``start``, ``decide(k, state)`` giving decision k's
    coefficients every ``repeat`` periods: (the first control period that ends inside the sphere
    (1-based) or None, the decisions, peak tilt deg, peak speed and speed on entering the sphere m/s)."""
    v, decisions = Vehicle(params, sim), []
    v.reset(tuple(start))
    s, tilt, peak = v.snapshot(), 0.0, 0.0
    for n in range(max_periods):
        if n % repeat == 0:
            c = decide(n // repeat, s)
            decisions.append(c)
            v.set_command(*(float(x) for x in c))
        v.step_control()
        s = v.snapshot()
        tilt = max(tilt, math.degrees(math.acos(max(-1.0, min(1.0, math.cos(s.theta) * math.cos(s.phi))))))
        speed = math.hypot(s.x_dot, s.y_dot, s.z_dot)
        peak = max(peak, speed)
        if math.dist((s.x, s.y, s.z), target) <= radius:
            return n + 1, decisions, tilt, peak, speed
    return None, decisions, tilt, peak, math.nan


def pd_decide(params, target, scale):
    """The PD pilot (agent/pilots/pd_pilot.py) as ``decide``, its moments within ``scale``."""
    pilot = PDPilot(VehicleInfo.from_params({name: getattr(params, f) for name, f in VEHICLE_PARAMS}))

    def decide(k, s):
        c = pilot.act((s.x, s.y, s.z), (s.x_dot, s.y_dot, s.z_dot), Euler(phi=s.phi, theta=s.theta, psi=s.psi),
                      (s.P, s.Q, s.R), target)
        c[1:] = np.clip(c[1:], -scale, scale)
        return c
    return decide


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--moment-scale", type=float, default=None, help="default: the task's action_moment_scale")
    ap.add_argument("--max-elevation", type=float, default=90.0, metavar="DEG",
                    help="only the starts whose target is within DEG of the horizontal (the slow ones)")
    ap.add_argument("--bisections", type=int, default=7)
    ap.add_argument("--iters", type=int, default=60, help="L-BFGS iterations per bisection step (25 stops short: docs/learning.md)")
    ap.add_argument("--json", metavar="PATH", help="write each start's flight time (for agent-fly --optimal PATH)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)

    task = load_task_config()
    params, sim = load_vehicle_params(), load_sim_settings()
    scale = task.action_moment_scale if args.moment_scale is None else args.moment_scale
    repeat, h = task.action_repeat, sim.physics.control_period_ms / 1000.0
    assert sim.physics.physics_substeps == 1 and sim.physics.integrator == "rk4", "the torch model is one RK4 step a period"
    radius, target = task.terminal_distance_m, np.array(task.target_ned)
    starts = np.array(evaluate.heldout_starts(task, args.episodes, args.seed, stream=FLY_STREAM))
    vmax = (params.v_max_x_mps, params.v_max_y_mps, params.v_max_z_mps)
    jobs = [sphere_job(st, target, radius, params.thrust_to_weight, params.g_mps2, vmax) for st in starts]
    elev = np.degrees(np.arcsin(-(target - starts)[:, 2] / np.linalg.norm(target - starts, axis=1)))
    keep = np.abs(elev) <= args.max_elevation
    starts, elev, jobs = starts[keep], elev[keep], [j for j, k in zip(jobs, keep) if k]
    T_min = np.array(t_min_many(jobs))

    B = len(starts)
    st_t, tg_t = torch.as_tensor(starts), torch.as_tensor(target)
    # The first feasible flight of each start: the PD pilot's, deciding every `repeat` periods
    # with the task's moment scale, replayed (the torch model must agree that it arrives).
    pd_pilot = pd_decide(params, tuple(target), scale)
    pd = [fly(params, sim, st, tuple(target), repeat, radius, pd_pilot, 1000)[:2] for st in starts]
    extra = 10                                      # periods past PD's arrival, its last decision held
    K = int(math.ceil((max(n or 0 for n, _ in pd) + extra) / repeat))
    raw = torch.zeros(B, K, 3, dtype=torch.float64)
    for b, (n, c) in enumerate(pd):
        if n is not None:
            c = np.array(c)
            raw[b] = parameters(np.vstack([c, np.repeat(c[-1:], K - len(c), axis=0)]), scale)
    hi = first_periods_inside(params, st_t, tg_t, raw, repeat, h, scale, K * repeat, radius)
    ok = (hi > 0) & np.array([n is not None for n, _ in pd])
    hi = np.where(ok, hi, 0)
    print(f"PD flights as first guesses: {int(ok.sum())}/{B}; PD's mean T/T_min {np.mean(hi[ok] * h / T_min[ok]):.3f}",
          file=sys.stderr, flush=True)
    lo = np.maximum(1, np.floor(0.9 * T_min / h)).astype(int)        # below the point-mass bound: not reachable
    best, hi = shortest_flights(
        params, st_t, tg_t, radius, raw, hi, lo, repeat, h, scale, args.bisections, args.iters,
        progress=lambda step, hi: print(f"bisection {step}: mean T/T_min so far {np.mean(hi[ok] * h / T_min[ok]):.3f}",
                                        file=sys.stderr, flush=True))

    # Only the replay on the vehicle's own code counts.
    T_fly, prof = np.full(B, np.nan), np.full((B, 3), np.nan)
    for b in range(B):
        if best[b] is None:
            continue
        c = coefficients(best[b][1], scale).numpy()
        n, _, *prof[b] = fly(params, sim, starts[b], tuple(target), repeat, radius,
                             lambda k, s, c=c: c[min(k, len(c) - 1)], int(hi.max()) + 20)
        if n is not None:
            T_fly[b] = n * h
    ratio = T_fly / T_min
    flown = np.isfinite(ratio)
    print(f"Open-loop optimal flights, full dynamics, {B} starts of agent-fly --episodes {args.episodes} "
          f"--seed {args.seed}" + (f" (|elevation| <= {args.max_elevation:g} deg)" if args.max_elevation < 90 else "") + "; "
          f"moment scale {scale:g}, a decision every {repeat} x {h * 1000:g} ms")
    print(f"replayed on sitl.vehicle.Vehicle into the {radius:g} m sphere: {int(flown.sum())}/{B}")
    print(f"T / T_min: mean {np.nanmean(ratio):.3f}, median {np.nanmedian(ratio):.3f}, "
          f"min {np.nanmin(ratio):.3f}, max {np.nanmax(ratio):.3f}")
    cols = []
    for a, b_ in BINS:
        m = flown & (elev >= a) & (elev < b_ if b_ < 90 else elev <= b_)
        cols.append(f"{np.mean(ratio[m]):.2f} ({int(m.sum())})" if m.any() else "-")
    print("by elevation " + " ".join(f"{a}..{b_}" for a, b_ in BINS) + ": " + "  ".join(cols))
    flat = flown & (np.abs(elev) < 30)
    if flat.any():
        print(f"near-horizontal (|elevation| < 30 deg, {int(flat.sum())}): T/T_min {np.mean(ratio[flat]):.3f}, "
              f"peak tilt {np.median(prof[flat, 0]):.0f} deg, peak speed {np.median(prof[flat, 1]):.1f} m/s, "
              f"entering the sphere at {np.median(prof[flat, 2]):.1f} m/s (medians)")
    if args.json:
        Path(args.json).write_text(json.dumps(evaluate.optima_json(
            task, starts, T_min, T_fly, moment_scale=scale, action_repeat=repeat, control_period_s=h,
            command=shlex.join(["python", *sys.argv])), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
