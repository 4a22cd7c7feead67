"""T_min: the time-optimal bound to reach the target, for a point mass (docs/time-optimal-bound.md).

Model (NED, SI): a point mass starting at rest at ``start_ned``, thrust acceleration ``u`` of any
direction with ‖u‖ ≤ k·g (k = thrust-to-weight), gravity +g along z (down), per-axis speed
limits |v_i| ≤ v_max_i, free final velocity (it may pass through the target). A quadrotor is a
restriction of this model (it must also rotate to tilt its thrust, its thrust lags, it cannot
push down), so T_min is a lower bound on its time to the target and T / T_min measures how
close a pilot flies to the limit.

No speed limits (closed form, §5.1): by Pontryagin the optimal thrust direction is constant and
full, so the net acceleration is constant and along the unit vector d̂ to the target, of
magnitude A(φ) = g(√(k² − cos²φ) − sin φ) with φ the elevation of d̂ (sin φ = −d̂_z, up is −z),
and T = √(2r / A).

With speed limits the constant-direction solution is optimal only while its final speed A·T·d̂
stays inside the box. Once a velocity component saturates, the optimum is not a constant
direction any more (e.g. toward a far horizontal target, it pays to tilt past the level-flight
angle, dropping while accelerating, and climb back while cruising at v_max with thrust to spare),
so a 1-D search over directions would overestimate T. We compute it exactly for piecewise-
constant controls on N equal intervals instead:

* With σ = 1/T² and time normalised to [0, 1] (N equal pieces, net acceleration w_k = u_k + g ẑ
  constant on piece k), the end position is p = T² Σ_k β_k w_k with β_k = (N − k − ½)/N², and
  the node velocities are V_k = T·Y_k with Y_k = (1/N) Σ_{j≤k} w_j (velocity is linear inside a
  piece, so the nodes suffice). Then "reach Δ = target − start at time T" reads::

      maximize σ  subject to  Σ_k β_k w_k = σ Δ,  ‖w_k − g ẑ‖ ≤ k g,  Y_k,i² ≤ v_max,i² σ,

  a convex program (the last constraint is a rotated second-order cone) in 3N + 1 variables,
  so its optimum σ* is global and T_min = 1/√σ*. No bisection on T is needed: every T above
  the optimum is feasible too (a mass at rest can hover first, k > 1).
* We solve it with a primal log-barrier Newton method with equality constraints (Boyd &
  Vandenberghe §11.3), from a strictly feasible slow straight flight, to a relative duality
  gap in σ below rtol/2 (T within rtol/4). The unknowns are the node velocities Y_k and σ
  (w_k = N (Y_k − Y_{k−1})): the thrust ball then couples only neighbouring nodes and the
  speed box none, so each Newton system is block-tridiagonal (3x3 blocks) plus the σ column
  and the three equality rows, solved by block cyclic reduction and a 4x4 Schur complement.

Restricting the controls to N pieces can only lengthen T; with N = 48 the result is within
0.2 % of N = 192 over the sphere of radius 10 m with the Iris (tests/test_tmin.py checks 1 %).
Many starts are solved side by side (:func:`t_min_many`: each problem takes its own steps, so
its value is the same bits alone or in any batch); ~50 Newton steps a start, ~100 ms alone
and ~15-20 ms a start in a batch of 24-48 on the slow 2-core VM (30 in a batch of 8: a batch's
cost is mostly numpy's per-call overhead, the same for 8 starts as for 48), microseconds when no limit
binds (the dense solve it replaced: ~60-80 ms a start). No torch here: a pilot that only
flies never imports it, agent/pilots/policy.py.

Caveat: the simulator enforces its speed limits by clamping velocity (sitl/dynamics.py), which
acts like drag: descending at the vertical limit, the clamp holds the weight for free. A point
mass here must hold it with thrust, so for a descent that rides the vertical limit the
simulated vehicle could in principle beat this bound slightly.
"""
from __future__ import annotations

import math
import os
import select
import signal
import struct
from dataclasses import dataclass

import numpy as np

UP = np.array([0.0, 0.0, -1.0])   # NED: up is −z
N_STEPS, RTOL = 48, 1e-4          # t_min's defaults: control pieces, relative tolerance on T
AHEAD_FIRST, AHEAD_BATCH = 24, 32  # Ahead's first and largest batches (t_min_many): ~6x cheaper a start than one alone


def t_min_unlimited(start_ned, target_ned, k_twr: float, g: float) -> float:
    """Closed form without speed limits: T = √(2r / A(φ)), A(φ) = g(√(k² − cos²φ) − sin φ)."""
    delta = np.asarray(target_ned, dtype=float) - np.asarray(start_ned, dtype=float)
    r = float(np.linalg.norm(delta))
    if r == 0.0:
        return 0.0
    sin_phi = float(np.dot(delta, UP)) / r           # elevation of the target seen from the start
    cos2 = max(0.0, 1.0 - sin_phi ** 2)
    A = g * (math.sqrt(k_twr ** 2 - cos2) - sin_phi)
    return math.sqrt(2.0 * r / A)


def sphere_job(start_ned, target_ned, radius_m: float, k_twr: float, g: float, v_max_xyz) -> tuple:
    """The arguments of :func:`t_min` from rest at ``start_ned`` to the nearest point of the
    success sphere of ``radius_m`` around ``target_ned`` (success is declared there, so a bound to
    the target itself would not bound the completion time): (start, goal, k, g, v_max_xyz)."""
    key = tuple(float(c) for c in start_ned)
    target = np.asarray(target_ned, dtype=float)
    delta = target - np.asarray(key)
    r = float(np.linalg.norm(delta))
    goal = np.asarray(key) + delta * max(0.0, 1.0 - radius_m / r) if r > 0 else target
    return key, tuple(float(c) for c in goal), k_twr, g, tuple(v_max_xyz)


def t_min(start_ned, target_ned, k_twr: float, g: float, v_max_xyz=None, n_steps: int = N_STEPS,
          rtol: float = RTOL) -> float:
    """Time-optimal bound (s) from rest at ``start_ned`` to pass through ``target_ned`` (module docstring).

    ``k_twr``: thrust-to-weight ratio T_max/(m g) > 1; ``g``: m/s²; ``v_max_xyz``: per-axis NED
    speed limits (m/s), None or inf for none; ``n_steps``: control pieces of the numerical
    solution; ``rtol``: relative tolerance on T.
    """
    return t_min_many([(start_ned, target_ned, k_twr, g, v_max_xyz, n_steps, rtol)])[0]


def t_min_many(jobs) -> list[float]:
    """:func:`t_min` of each job (its argument tuple), the numerical ones solved side by side.

    Each program takes its own Newton steps, step sizes and barrier stages, and the batch
    arithmetic is per problem (element-wise, or per problem's own small matrices), so a value
    is the same bits whatever else is in the batch (tests/test_tmin.py checks it): one start's
    T_min does not depend on which evaluation, fleet or helper computed it.
    """
    out: list[float] = [math.nan] * len(jobs)
    groups: dict[tuple, list] = {}
    for i, job in enumerate(jobs):
        value, key, delta = _closed_form_or_program(*job)
        if key is None:
            out[i] = value
        else:
            groups.setdefault(key, []).append((i, delta))
    for (k, g, vmax, n, rtol), members in groups.items():
        T = _t_min_numeric(np.array([d for _, d in members]), k, g, np.array(vmax), n, rtol)
        for (i, _), value in zip(members, T):
            out[i] = float(value)
    return out


def _closed_form_or_program(start_ned, target_ned, k_twr, g, v_max_xyz=None, n_steps=N_STEPS, rtol=RTOL):
    """One job of :func:`t_min_many`: (T, None, None) where no speed limit binds (the closed form),
    else (None, the program's parameters, Δ = target − start) for the numerical solution."""
    if not k_twr > 1.0:
        raise ValueError(f"thrust-to-weight ratio must be > 1 (the mass must be able to hover), got {k_twr}")
    delta = np.asarray(target_ned, dtype=float) - np.asarray(start_ned, dtype=float)
    if float(np.linalg.norm(delta)) == 0.0:
        return 0.0, None, None
    T_free = t_min_unlimited(start_ned, target_ned, k_twr, g)
    vmax = np.full(3, np.inf) if v_max_xyz is None else np.asarray(v_max_xyz, dtype=float)
    if np.any(vmax <= 0):
        raise ValueError(f"speed limits must be > 0, got {vmax.tolist()}")
    # Constant net acceleration A d̂ for T_free ends at velocity 2Δ/T_free: optimal if inside the box.
    if np.all(np.abs(2.0 * delta / T_free) <= vmax):
        return T_free, None, None
    return None, (float(k_twr), float(g), tuple(vmax.tolist()), int(n_steps), float(rtol)), delta


def _solve_spd3(A, B):
    """X = A⁻¹ B for stacks of symmetric positive definite 3x3 matrices A (..., 3, 3) and
    right-hand sides B (..., 3, m): the Cholesky factor L (A = L Lᵀ) written out, then forward and
    back substitution, element-wise over the stack (numpy's batched solve calls LAPACK once per
    tiny matrix; Cholesky needs no pivoting on SPD matrices). Element-wise, so each problem's
    bits do not depend on the rest of the batch."""
    l00 = np.sqrt(A[..., 0, 0])
    l10, l20 = A[..., 1, 0] / l00, A[..., 2, 0] / l00
    l11 = np.sqrt(A[..., 1, 1] - l10 * l10)
    l21 = (A[..., 2, 1] - l20 * l10) / l11
    l22 = np.sqrt(A[..., 2, 2] - l20 * l20 - l21 * l21)
    l00, l10, l20, l11, l21, l22 = (x[..., None] for x in (l00, l10, l20, l11, l21, l22))
    y0 = B[..., 0, :] / l00                                  # L y = B
    y1 = (B[..., 1, :] - l10 * y0) / l11
    y2 = (B[..., 2, :] - l20 * y0 - l21 * y1) / l22
    x2 = y2 / l22                                            # Lᵀ x = y
    x1 = (y1 - l21 * x2) / l11
    x0 = (y0 - l10 * x1 - l20 * x2) / l00
    return np.stack([x0, x1, x2], axis=-2)


def _solve_block_tridiagonal(D, O, R):
    """Solve symmetric positive definite block-tridiagonal systems (one per problem b): diagonal
    blocks D[b, k] (3x3), O[b, k] at (k, k+1) and its transpose at (k+1, k), right-hand sides
    R[b, k] (3 x m). Block cyclic reduction: the odd unknowns are eliminated all at once, which
    leaves a system of the same form in the even ones (half as many), solved the same way; then
    the odd ones are substituted back. log2(N) levels of a few batched operations each instead
    of a loop of N steps (a Python loop over tiny blocks is what a step cost here).
    """
    N = D.shape[1]
    if N == 1:
        return _solve_spd3(D[:, 0], R[:, 0])[:, None]
    b, m = D.shape[0], R.shape[-1]
    n_odd, n_even = N // 2, (N + 1) // 2
    # Row k = 2j+1 (odd j): O_{k−1}ᵀ z_{k−1} + D_k z_k + O_k z_{k+1} = r_k.
    left = np.swapaxes(O[:, 0::2][:, :n_odd], -1, -2)    # O_{k−1}ᵀ
    right = O[:, 1::2]                                   # O_k (none for a last odd unknown)
    if right.shape[1] < n_odd:
        right = np.concatenate([right, np.zeros((b, 1, 3, 3))], axis=1)
    X = _solve_spd3(D[:, 1::2], np.concatenate([left, right, R[:, 1::2]], axis=-1))
    X_left, X_right, X_r = X[..., :3], X[..., 3:6], X[..., 6:]
    # Even row i sees odd j = i on its right (through leftᵀ) and odd j = i − 1 on its left (rightᵀ).
    left_t, right_t = np.swapaxes(left, -1, -2), np.swapaxes(right, -1, -2)
    D_even, R_even = D[:, 0::2].copy(), R[:, 0::2].copy()
    D_even[:, :n_odd] -= left_t @ X_left
    R_even[:, :n_odd] -= left_t @ X_r
    D_even[:, 1:] -= (right_t @ X_right)[:, :n_even - 1]
    R_even[:, 1:] -= (right_t @ X_r)[:, :n_even - 1]
    O_even = -(left_t @ X_right)[:, :n_even - 1]         # (i, i+1), through odd j = i
    Z_even = _solve_block_tridiagonal(D_even, O_even, R_even)
    Z_next = Z_even[:, 1:]
    if Z_next.shape[1] < n_odd:
        Z_next = np.concatenate([Z_next, np.zeros((b, 1, 3, m))], axis=1)
    Z = np.empty((b, N, 3, m))
    Z[:, 0::2] = Z_even
    Z[:, 1::2] = X_r - X_left @ Z_even[:, :n_odd] - X_right @ Z_next
    return Z


class _Program:
    """The convex program of one group of starts (same k, g, speed limits, N) in the unknowns of
    :func:`_t_min_numeric`: the node velocities over T, Y (B x N x 3), and σ (B). Its methods work on
    any stack of problems, each row on its own (the same bits alone or in any batch)."""

    def __init__(self, k: float, g: float, vmax: np.ndarray, n: int):
        self.k, self.g, self.vmax, self.n = k, g, vmax, n
        self.box = box = np.isfinite(vmax)                # axes with a speed limit
        self.on = box.astype(float)
        self.c2 = np.where(box, vmax, 1.0) ** 2
        self.R2 = (k * g) ** 2
        self.gz = np.array([0.0, 0.0, g])
        self.eye = np.eye(3)
        self.a = np.full(n, 1.0 / n)                      # end position over T² = Σ_k a_k Y_k (trapezoid)
        self.a[-1] = 0.5 / n
        self.m = n + n * int(box.sum())                   # number of inequality constraints

    def slacks(self, Y, sigma):
        """X_k = w_k − g ẑ, the thrust ball's slack q_k = R² − ‖X_k‖², the speed box's
        v_max_i² σ − Y_ki² (1 on an axis without a limit)."""
        X = self.n * np.diff(Y, axis=1, prepend=0.0) - self.gz
        q = self.R2 - (X[..., 0] ** 2 + X[..., 1] ** 2 + X[..., 2] ** 2)
        return X, q, np.where(self.box, self.c2 * sigma[:, None, None] - Y ** 2, 1.0)

    def barrier(self, Y, sigma):
        """φ per problem: −Σ log(R² − ‖w_k − g ẑ‖²) − Σ log(v_max_i² σ − Y_ki²); inf outside."""
        _, q, sv = self.slacks(Y, sigma)
        inside = np.all(q > 0, axis=1) & np.all(sv > 0, axis=(1, 2))
        with np.errstate(invalid="ignore", divide="ignore"):
            phi = -np.log(q).sum(axis=1) - np.log(sv).reshape(len(Y), 3 * self.n).sum(axis=1)
        return np.where(inside, phi, math.inf)

    def derivatives(self, Y, sigma, t):
        """Gradient and Hessian of −tσ + φ: ∇_Y, ∂/∂σ, the Hessian's diagonal blocks D_k and blocks
        O_k at (k, k+1) in Y, its σ column h = ∂²φ/∂Y∂σ and ∂²φ/∂σ²."""
        n, on, c2, eye = self.n, self.on, self.c2, self.eye
        b = len(Y)
        X, q, sv = self.slacks(Y, sigma)
        gX = 2.0 * X / q[..., None]                         # ∂(−log q_k)/∂X_k
        gX_next = np.concatenate([gX[:, 1:], np.zeros((b, 1, 3))], axis=1)
        gY = n * (gX - gX_next) + on * 2.0 * Y / sv
        g_sigma = -t - (on * c2 / sv).reshape(b, 3 * n).sum(axis=1)
        G = (2.0 / q)[..., None, None] * eye + (4.0 / q ** 2)[..., None, None] * (X[..., :, None] * X[..., None, :])
        G_next = np.concatenate([G[:, 1:], np.zeros((b, 1, 3, 3))], axis=1)
        D = n * n * (G + G_next) + (on * (2.0 / sv + 4.0 * Y ** 2 / sv ** 2))[..., None] * eye
        O = -n * n * G[:, 1:]                               # block (k, k+1): ∂²/∂Y_k∂Y_{k+1}
        h = on * (-2.0 * Y * c2 / sv ** 2)                  # ∂²φ/∂Y∂σ
        h_ss = (on * c2 ** 2 / sv ** 2).reshape(b, 3 * n).sum(axis=1)
        return gY, g_sigma, D, O, h, h_ss

    def newton_step(self, Y, sigma, t, delta):
        """Newton step (dY, dσ) of −tσ + φ on the equality Σ a_k Y_k = σ Δ, and its decrement λ²:
        the block-tridiagonal part by cyclic reduction, then the 4x4 Schur complement in (dσ, ν)."""
        n, a = self.n, self.a
        b = len(Y)
        gY, g_sigma, D, O, h, h_ss = self.derivatives(Y, sigma, t)
        # Right-hand sides: −∇_Y, the σ column, and the three equality columns a_k e_i.
        rhs = np.zeros((b, n, 3, 5))
        rhs[..., 0] = -gY
        rhs[..., 1] = h
        rhs[..., 2:] = a[None, :, None, None] * self.eye
        Z = _solve_block_tridiagonal(D, O, rhs)
        # The remaining 4x4 system in (dσ, ν): the σ row and the equality rows, dY = Z0 − Z1 dσ − Z_{2+i} ν_i.
        hZ = (h[..., None] * Z).reshape(b, -1, 5).sum(axis=1)            # hᵀ Z_j
        AZ = (a[None, :, None, None] * Z).sum(axis=1)                    # (b, 3, 5): A Z_j
        M = np.empty((b, 4, 4))
        rhs4 = np.empty((b, 4))
        M[:, 0, 0] = h_ss - hZ[:, 1]
        M[:, 0, 1:] = -hZ[:, 2:] - delta
        rhs4[:, 0] = -g_sigma - hZ[:, 0]
        M[:, 1:, 0] = -AZ[:, :, 1] - delta
        M[:, 1:, 1:] = -AZ[:, :, 2:]
        rhs4[:, 1:] = -AZ[:, :, 0]
        sol = np.linalg.solve(M, rhs4[..., None])[..., 0]
        d_sigma, nu = sol[:, 0], sol[:, 1:]
        dY = Z[..., 0] - Z[..., 1] * d_sigma[:, None, None] - (Z[..., 2:] * nu[:, None, None, :]).sum(axis=-1)
        lam2 = -((gY * dY).reshape(b, 3 * n).sum(axis=1) + g_sigma * d_sigma)
        return dY, d_sigma, lam2


@dataclass
class _Iterate:
    """Where the barrier method stands, one row per problem: the unknowns Y and σ, the barrier
    stage's weight t, the objective F = −tσ + φ there, the Newton steps of this stage, and whether
    the problem is still being solved."""
    Y: np.ndarray
    sigma: np.ndarray
    t: np.ndarray
    F: np.ndarray
    newton: np.ndarray
    live: np.ndarray


def _feasible_start(prog: _Program, deltas: np.ndarray) -> _Iterate:
    """Strictly feasible start: a slow straight flight, constant w = 2 r σ0 d̂ for a long T0 (above
    the hover-limited and speed-limited times, doubled until inside), as the first barrier stage t = 1/σ0."""
    vmax, box, k, g = prog.vmax, prog.box, prog.k, prog.g
    r = np.sqrt(deltas[:, 0] ** 2 + deltas[:, 1] ** 2 + deltas[:, 2] ** 2)
    d_hat = deltas / r[:, None]
    nodes = (np.arange(prog.n) + 1.0) / prog.n
    T0 = 2.0 * np.maximum(np.sqrt(4.0 * r / ((k - 1.0) * g)),
                          2.0 * r * np.max(np.abs(d_hat[:, box]) / vmax[box], axis=1))
    while True:
        sigma = 1.0 / T0 ** 2
        Y = nodes[None, :, None] * (2.0 * sigma[:, None] * deltas)[:, None, :]
        bad = prog.barrier(Y, sigma) == math.inf
        if not bad.any():
            break
        T0 = np.where(bad, 2.0 * T0, T0)
    t = 1.0 / sigma
    B = len(deltas)
    return _Iterate(Y, sigma, t, -t * sigma + prog.barrier(Y, sigma), np.zeros(B, dtype=int), np.ones(B, dtype=bool))


def _line_search(prog: _Program, it: _Iterate, s, dY, d_sigma, lam2):
    """Backtracking for problems ``s`` along their steps: halve α from 1 until the point is feasible
    and F drops by ¼ α λ² (Armijo), or α ≤ 1e-12. Returns α and F at the accepted points."""
    alpha = np.ones(len(s))
    todo = np.ones(len(s), dtype=bool)
    F_new = np.empty(len(s))
    t, sigma, Y, F = it.t, it.sigma, it.Y, it.F
    while todo.any():
        j = np.flatnonzero(todo)
        sj = s[j]
        f = -t[sj] * (sigma[sj] + alpha[j] * d_sigma[j]) + prog.barrier(Y[sj] + alpha[j, None, None] * dY[j],
                                                                        sigma[sj] + alpha[j] * d_sigma[j])
        ok = (f <= F[sj] - 0.25 * alpha[j] * lam2[j]) | (alpha[j] <= 1e-12)
        F_new[j[ok]] = f[ok]
        todo[j[ok]] = False
        alpha[j[~ok]] *= 0.5
    return alpha, F_new


def _newton_round(prog: _Program, it: _Iterate, deltas: np.ndarray) -> np.ndarray:
    """One damped Newton step of every live problem not yet centred in its stage; returns the
    problems that are centred (λ²/2 < 1e-6, 100 steps, or no descent left)."""
    i = np.flatnonzero(it.live)
    dY, d_sigma, lam2 = prog.newton_step(it.Y[i], it.sigma[i], it.t[i], deltas[i])
    # Centred when λ²/2 (the centring objective's suboptimality) < 1e-6: σ is then off its central
    # point by ~1e-6 / t, negligible beside the stopping gap m / t (1e-9 took ~20 % more steps for
    # T the same to 5e-11 relative).
    centred = (lam2 / 2 < 1e-6) | (it.newton[i] >= 100)
    s = i[~centred]
    dYs, dss = dY[~centred], d_sigma[~centred]
    alpha, F_new = _line_search(prog, it, s, dYs, dss, lam2[~centred])
    stuck = alpha <= 1e-12                            # no descent left: centred as far as it goes
    go = ~stuck
    it.Y[s[go]] += alpha[go, None, None] * dYs[go]
    it.sigma[s[go]] += alpha[go] * dss[go]
    it.F[s[go]] = F_new[go]
    it.newton[s[go]] += 1
    return np.concatenate([i[centred], s[stuck]])


def _next_stage(prog: _Program, it: _Iterate, c: np.ndarray, rtol: float) -> None:
    """Centred problems ``c``: done when the duality gap m/t puts σ within rtol/2 of optimal (T
    within rtol/4), else on to the next barrier stage (t × 50, F there, Newton count reset)."""
    finished = prog.m / it.t[c] < 0.5 * rtol * it.sigma[c]
    it.live[c[finished]] = False
    nxt = c[~finished]
    it.t[nxt] *= 50.0
    it.F[nxt] = -it.t[nxt] * it.sigma[nxt] + prog.barrier(it.Y[nxt], it.sigma[nxt])
    it.newton[nxt] = 0


def _t_min_numeric(deltas, k, g, vmax, n, rtol) -> np.ndarray:
    """Minimum times for N-piece controls, one convex program (module docstring) per row of
    ``deltas`` (B x 3), by a barrier method, all rows side by side (:func:`t_min_many`).

    Unknowns per problem: the node velocities over T, Y_k = V(t_{k+1}) / T (k < N), and σ; the
    piece accelerations are w_k = N (Y_k − Y_{k−1}) (Y_{−1} = 0) and the end position over T²
    is the trapezoid (1/N)(Σ_{k<N−1} Y_k + ½ Y_{N−1}). In these unknowns the barrier's Hessian is
    block-tridiagonal (the thrust ball couples neighbouring nodes, the speed box is diagonal),
    so a Newton step costs O(N) instead of the O(N³) of a dense solve.
    """
    deltas = np.atleast_2d(np.asarray(deltas, dtype=float))
    prog = _Program(k, g, vmax, n)
    it = _feasible_start(prog, deltas)
    while it.live.any():
        _next_stage(prog, it, _newton_round(prog, it, deltas), rtol)
    return 1.0 / np.sqrt(it.sigma)


class Ahead:
    """T_min of known starts computed ahead, in a forked helper process, while the pilot flies.

    ``jobs``: argument tuples of :func:`t_min` (start, goal, k, g, speed limits), in the order
    they will be asked for. The helper is a fork of this process (the same code and inputs, so
    the same bits as a call here) that writes each value, in order, down a pipe; :meth:`get`
    reads up to the one asked for (waiting for it if the helper is behind, unless told not to).
    Without ``os.fork``, if the helper fails or is silent for ``patience_s``, :meth:`get` answers
    None and the caller computes the value itself. One evaluation's T_min (~15-20 ms a start in
    a batch when a limit binds) then no longer holds up the vehicles of a fleet.
    """

    RECORD = struct.Struct("<Id")

    def __init__(self, jobs, patience_s: float = 10.0):
        self.jobs = list(dict.fromkeys(jobs))
        self._index = {job: i for i, job in enumerate(self.jobs)}
        self.values: dict[tuple, float] = {}
        self.patience_s = patience_s
        self._pid = None
        self._fd = None
        self._buf = b""
        if not self.jobs or not hasattr(os, "fork"):
            return
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:                                      # the helper: compute, write, leave
            status = 0
            try:
                os.close(r)
                i, size = 0, AHEAD_FIRST
                while i < len(self.jobs):                 # batches of 24, 32, 32 ...: a 24-episode evaluation in one
                    chunk = self.jobs[i:i + size]
                    rec = b"".join(self.RECORD.pack(i + j, value) for j, value in enumerate(t_min_many(chunk)))
                    while rec:
                        rec = rec[os.write(w, rec):]
                    i, size = i + len(chunk), min(2 * size, AHEAD_BATCH)
            except BaseException:
                status = 1
            finally:
                os._exit(status)
        os.close(w)
        self._pid, self._fd = pid, r

    def get(self, job, wait: bool = True) -> float | None:
        """T_min of ``job`` from the helper, or None: not one of its jobs, the helper is gone, or
        (``wait=False``) not computed yet — then it only takes in what the helper has sent."""
        if job in self.values:
            return self.values[job]
        if job not in self._index:
            return None
        while job not in self.values and self._fd is not None:
            ready, _, _ = select.select([self._fd], [], [], self.patience_s if wait else 0.0)
            if not ready and not wait:
                break
            chunk = os.read(self._fd, 4096) if ready else b""
            if not chunk:                                 # finished early, failed or silent: no more
                self.close()
                break
            self._buf += chunk
            n = len(self._buf) // self.RECORD.size * self.RECORD.size
            for i, value in self.RECORD.iter_unpack(self._buf[:n]):
                self.values[self.jobs[i]] = value
            self._buf = self._buf[n:]
        return self.values.get(job)

    def close(self) -> None:
        """Stop the helper (if still computing) and reap it."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if self._pid is not None:
            try:
                os.kill(self._pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            os.waitpid(self._pid, 0)
            self._pid = None
