"""How fast can this vehicle fly each start at all? Open-loop optimal flights on the full dynamics.

T_min (agent/tmin.py) is the bound of a point mass that can point its thrust anywhere at once;
the quadcopter must first rotate to tilt its thrust, its moments are capped (by the task's
``action_moment_scale`` too), and it decides every ``action_repeat`` control periods. This tool
searches, for each start, the shortest flight the vehicle itself can fly: a sequence of decisions
(c_T, c_My, c_Mx), each held ``action_repeat`` periods, from rest at the start into the success
sphere. It is a search, not a proof: the times it finds are flights the simulator really flies
(each is replayed on sitl.vehicle.Vehicle, the vehicle's own code, and only the replay counts),
so they bound the best possible completion time from above; a policy can do no better than the
optimum, which is at or below them.

Method: the dynamics (sitl/dynamics.py eqs 3.18-3.28, the mixer's 3.34-3.41 with its rotor
clamps, one 20 ms RK4 step per control period, the speed clamp of limit_speed) written again in
torch, so the final distance to the target after N periods has a gradient in the decisions; for
each start a bisection on N: "can the vehicle be inside the sphere after N periods?" is answered
by minimising that distance (L-BFGS from the last feasible sequence). All starts side by side.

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

from agent import evaluate                                   # noqa: E402
from agent.fly import FLY_STREAM                             # noqa: E402
from agent.link import VehicleInfo                           # noqa: E402
from agent.pd_pilot import PDPilot                           # noqa: E402
from agent.task import load_task_config                     # noqa: E402
from agent.tmin import sphere_job, t_min_many                # noqa: E402
from sitl.frames import Euler                                 # noqa: E402
from sitl.params import VEHICLE_PARAMS                        # noqa: E402
from sitl.settings import load_sim_settings                  # noqa: E402
from sitl.vehicle import Vehicle, load_vehicle_params        # noqa: E402

BINS = [(-90, -60), (-60, -30), (-30, 0), (0, 30), (30, 60), (60, 90)]


# -- the dynamics in torch (batch of B vehicles; the same equations as sitl/) ----------------------
def wrench(p, c):
    """(T, M_x, M_y, M_z) of coefficients c (B x 3: c_T, c_My, c_Mx): sitl/mixer.py mix + rotor_wrench."""
    T_target = p.T_min_N + 0.5 * (c[:, 0] + 1.0) * (p.T_max_N - p.T_min_N)          # 3.34
    a = T_target / (4.0 * p.k_T)
    b_y = c[:, 1] * p.My_max_Nm / (2.0 * p.k_T * p.arm_length_m)                      # 3.36
    b_x = c[:, 2] * p.Mx_max_Nm / (2.0 * p.k_T * p.arm_length_m)                      # 3.35
    hi = p.omega_max_rad_s ** 2
    w1, w2, w3, w4 = ((a + b_y).clamp(0, hi), (a - b_x).clamp(0, hi),
                      (a - b_y).clamp(0, hi), (a + b_x).clamp(0, hi))                 # 3.41, clamped
    L = p.arm_length_m
    return (p.k_T * (w1 + w2 + w3 + w4), p.k_T * (w4 - w2) * L, p.k_T * (w1 - w3) * L,
            p.k_MT * (w1 - w2 + w3 - w4))                                             # 3.37-3.40


def rotation(theta, phi, psi):
    st, ct, sp, cp, ss, cs = (torch.sin(theta), torch.cos(theta), torch.sin(phi), torch.cos(phi),
                              torch.sin(psi), torch.cos(psi))
    return ((ct * cs, sp * st * cs - cp * ss, cp * st * cs + sp * ss),                # 3.25
            (ct * ss, sp * st * ss + cp * cs, cp * st * ss - sp * cs),
            (-st, sp * ct, cp * ct))


def derivative(p, s, T, Mx, My, Mz):
    """ds/dt (B x 12): sitl/dynamics.py make_state_derivative."""
    x, y, z, u, v, w, theta, phi, psi, P, Q, R = s.unbind(1)
    (r11, r12, r13), (r21, r22, r23), (r31, r32, r33) = rotation(theta, phi, psi)
    g, a_T = p.g_mps2, T / p.mass_kg
    Ixx, Iyy, Izz = p.Ixx_kgm2, p.Iyy_kgm2, p.Izz_kgm2
    st, ct, sp, cp = torch.sin(theta), torch.cos(theta), torch.sin(phi), torch.cos(phi)
    q_r = Q * sp + R * cp
    psi_dot = q_r / ct
    return torch.stack([
        r11 * u + r12 * v + r13 * w, r21 * u + r22 * v + r23 * w, r31 * u + r32 * v + r33 * w,
        v * R - w * Q - g * st, w * P - u * R + g * ct * sp, u * Q - v * P + g * ct * cp - a_T,   # 3.18
        Q * cp - R * sp, P + psi_dot * st, psi_dot,                                              # 3.28
        Mx / Ixx - (Izz - Iyy) / Ixx * R * Q, My / Iyy - (Ixx - Izz) / Iyy * P * R,
        Mz / Izz - (Iyy - Ixx) / Izz * P * Q], dim=1)                                           # 3.19


def limit_speed(p, s, h):
    """sitl/dynamics.py limit_speed: NED velocity clamped per axis, the excess's ½·h taken back."""
    (r11, r12, r13), (r21, r22, r23), (r31, r32, r33) = rotation(s[:, 6], s[:, 7], s[:, 8])
    u, v, w = s[:, 3], s[:, 4], s[:, 5]
    xd, yd, zd = r11 * u + r12 * v + r13 * w, r21 * u + r22 * v + r23 * w, r31 * u + r32 * v + r33 * w
    xl, yl, zl = xd.clamp(-p.v_max_x_mps, p.v_max_x_mps), yd.clamp(-p.v_max_y_mps, p.v_max_y_mps), \
        zd.clamp(-p.v_max_z_mps, p.v_max_z_mps)
    return torch.stack([s[:, 0] - (xd - xl) * 0.5 * h, s[:, 1] - (yd - yl) * 0.5 * h, s[:, 2] - (zd - zl) * 0.5 * h,
                        r11 * xl + r21 * yl + r31 * zl, r12 * xl + r22 * yl + r32 * zl, r13 * xl + r23 * yl + r33 * zl,
                        s[:, 6], s[:, 7], s[:, 8], s[:, 9], s[:, 10], s[:, 11]], dim=1)


def positions(p, starts, c, repeat, h, periods):
    """Positions (periods x B x 3) after each control period of decisions c (B x K x 3)."""
    B = len(starts)
    s = torch.cat([starts, torch.zeros(B, 9, dtype=starts.dtype)], dim=1)
    out = []
    for n in range(periods):
        if n % repeat == 0:
            T, Mx, My, Mz = wrench(p, c[:, n // repeat])
        f = lambda s_: derivative(p, s_, T, Mx, My, Mz)      # noqa: E731
        k1 = f(s)
        k2 = f(s + 0.5 * h * k1)
        k3 = f(s + 0.5 * h * k2)
        k4 = f(s + h * k3)
        s = limit_speed(p, s + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4), h)     # RK4, then the clamp
        out.append(s[:, :3])
    return torch.stack(out)


# -- the search ----------------------------------------------------------------------------------
def coefficients(raw, moment_scale):
    """Unbounded parameters -> coefficients: c_T in (-1, 1), moments within the task's scale."""
    return torch.stack([torch.tanh(raw[..., 0]), moment_scale * torch.tanh(raw[..., 1]),
                        moment_scale * torch.tanh(raw[..., 2])], dim=-1)


def closest(p, starts, target, raw, N, repeat, h, moment_scale, iters):
    """Minimise each start's distance to the target after its own N[b] periods, from ``raw``;
    the optimised parameters and those distances."""
    raw = raw[:, :int(math.ceil(N.max() / repeat))].clone().requires_grad_(True)
    opt = torch.optim.LBFGS([raw], lr=1.0, max_iter=iters, line_search_fn="strong_wolfe")
    idx = torch.as_tensor(N - 1)
    periods = int(N.max())

    def distances():
        pos = positions(p, starts, coefficients(raw, moment_scale), repeat, h, periods)
        return (pos[idx, torch.arange(len(starts))] - target).norm(dim=1)

    def loss():
        opt.zero_grad()
        d = distances()
        total = (d ** 2).sum()
        total.backward()
        return total
    opt.step(loss)
    with torch.no_grad():
        return raw.detach(), distances()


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
    """The PD pilot (agent/pd_pilot.py) as ``decide``, its moments within ``scale``."""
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
            c[:, 1:] /= scale
            c = np.vstack([c, np.repeat(c[-1:], K - len(c), axis=0)])
            raw[b] = torch.atanh(torch.as_tensor(np.clip(c, -0.9999, 0.9999)))
    with torch.no_grad():
        d = (positions(params, st_t, coefficients(raw, scale), repeat, h, K * repeat) - tg_t).norm(dim=2).numpy()
    inside = d <= radius - 1e-3
    ok = inside.any(axis=0) & np.array([n is not None for n, _ in pd])
    hi = np.where(ok, inside.argmax(axis=0) + 1, 0)      # the first period inside, in the torch model
    print(f"PD flights as first guesses: {int(ok.sum())}/{B}; PD's mean T/T_min {np.mean(hi[ok] * h / T_min[ok]):.3f}",
          file=sys.stderr, flush=True)
    lo = np.maximum(1, np.floor(0.9 * T_min / h)).astype(int)        # below the point-mass bound: not reachable
    best = {b: (int(hi[b]), raw[b].clone()) if ok[b] else None for b in range(B)}
    for it in range(args.bisections):
        open_ = ok & (hi - lo > 1)
        if not open_.any():
            break
        mid = np.where(open_, (lo + hi) // 2, np.maximum(hi, 1))
        cand, d = closest(params, st_t, tg_t, raw, mid, repeat, h, scale, args.iters)
        reach = d.numpy() <= radius - 1e-3         # a margin for the replay's own rounding
        for b in np.flatnonzero(open_):
            if reach[b]:
                hi[b] = mid[b]
                best[b] = (int(mid[b]), cand[b].clone())
                raw[b, :cand.shape[1]] = cand[b]
            else:
                lo[b] = mid[b]
        print(f"bisection {it + 1}: mean T/T_min so far {np.mean(hi[ok] * h / T_min[ok]):.3f}", file=sys.stderr,
              flush=True)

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
