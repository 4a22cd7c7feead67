"""The shortest open-loop flight of the full vehicle dynamics from a start into the success sphere.

T_min (agent/mdp/tmin.py) bounds a point mass that points its thrust anywhere at once; the quadcopter
must first rotate to tilt its thrust, its moments are capped (by the task's ``action_moment_scale``
too) and it decides every ``action_repeat`` control periods. This module searches, per start, the
fewest control periods N after which a sequence of such decisions (c_T, c_My, c_Mx) ends inside
the sphere: the dynamics of sitl/dynamics.py (eqs 3.18-3.28, the mixer's 3.34-3.41 with its
rotor clamps, one RK4 step per control period, the speed clamp of limit_speed) written again in
torch, so the final distance has a gradient in the decisions; a bisection on N, each step
answered by minimising that distance (L-BFGS from the last feasible sequence), all starts side by
side. It is a search, not a proof: a caller replays what it finds on the vehicle's own code
(bench/optimal_flight.py does, with sitl.vehicle.Vehicle) and only the replay counts.

``p`` is the vehicle's parameter set by attribute (sitl.vehicle.VehicleParams: mass_kg, g_mps2,
Ixx/Iyy/Izz_kgm2, arm_length_m, k_T, k_MT, omega_max_rad_s, T_min_N, T_max_N, Mx/My_max_Nm,
v_max_x/y/z_mps); nothing of the vehicle is imported here (DESIGN §1). States are B x 12 NED/FRD:
x, y, z, u, v, w, theta, phi, psi, P, Q, R (SI units).
"""
from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch

REACH_MARGIN_M = 1e-3            # inside the sphere by this much: a margin for the replay's own rounding


# -- the dynamics in torch (a batch of B vehicles; the same equations as sitl/) ---------------------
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
    """The body-to-NED rotation matrix's rows (eq 3.25)."""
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
    """Positions (periods x B x 3) after each control period of h s, from rest at ``starts`` (B x 3),
    decision k of ``c`` (B x K x 3) held for periods k·repeat .. (k+1)·repeat − 1."""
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


def parameters(c, moment_scale):
    """The inverse of :func:`coefficients` (K x 3 decisions -> parameters), ends clipped so it is finite."""
    c = np.array(c, dtype=np.float64)
    c[:, 1:] /= moment_scale
    return torch.atanh(torch.as_tensor(np.clip(c, -0.9999, 0.9999)))


def first_periods_inside(p, starts, target, raw, repeat, h, moment_scale, periods, radius):
    """Per start, the first control period (1-based) that ends inside the sphere in this model, 0 if none."""
    with torch.no_grad():
        d = (positions(p, starts, coefficients(raw, moment_scale), repeat, h, periods) - target).norm(dim=2).numpy()
    inside = d <= radius - REACH_MARGIN_M
    return np.where(inside.any(axis=0), inside.argmax(axis=0) + 1, 0)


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


def shortest_flights(p, starts, target, radius, raw, hi, lo, repeat, h, moment_scale, bisections, iters,
                     progress: Callable[[int, np.ndarray], None] | None = None):
    """Bisection per start on the number of periods N between ``lo`` (not reachable) and ``hi`` (reached
    by ``raw``, the first guesses, B x K x 3 parameters; 0: no first guess, that start is left out).

    Returns (best, hi): best[b] = (N, parameters of a flight reaching the sphere after N periods in this
    model) or None, and the final upper ends. ``progress(step, hi)`` is called after each bisection step.
    """
    raw, hi, lo = raw.clone(), np.array(hi), np.array(lo)
    ok = hi > 0
    best = {b: (int(hi[b]), raw[b].clone()) if ok[b] else None for b in range(len(starts))}
    for step in range(bisections):
        open_ = ok & (hi - lo > 1)
        if not open_.any():
            break
        mid = np.where(open_, (lo + hi) // 2, np.maximum(hi, 1))
        cand, d = closest(p, starts, target, raw, mid, repeat, h, moment_scale, iters)
        reach = d.numpy() <= radius - REACH_MARGIN_M
        for b in np.flatnonzero(open_):
            if reach[b]:
                hi[b] = mid[b]
                best[b] = (int(mid[b]), cand[b].clone())
                raw[b, :cand.shape[1]] = cand[b]
            else:
                lo[b] = mid[b]
        if progress is not None:
            progress(step + 1, hi)
    return best, hi
