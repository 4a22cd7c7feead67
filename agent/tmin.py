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
  gap in σ below rtol/2 (T within rtol/4).

Restricting the controls to N pieces can only lengthen T; with N = 48 the result is within
0.2 % of N = 192 over the sphere of radius 10 m with the Iris (tests/test_tmin.py checks 1 %).
One call costs ~25-60 ms when a limit binds and microseconds otherwise: once per episode. (The
Newton systems are solved by numpy with its BLAS held to one thread, threadpoolctl: threaded
OpenBLAS was 1.8x slower for these ~150x150 systems on a busy 2-core machine. No torch here: a
pilot that only flies never imports it, agent/policy.py.)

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

import numpy as np
from threadpoolctl import threadpool_limits

UP = np.array([0.0, 0.0, -1.0])   # NED: up is −z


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


def t_min(start_ned, target_ned, k_twr: float, g: float, v_max_xyz=None, n_steps: int = 48,
          rtol: float = 1e-4) -> float:
    """Time-optimal bound (s) from rest at ``start_ned`` to pass through ``target_ned`` (module docstring).

    ``k_twr``: thrust-to-weight ratio T_max/(m g) > 1; ``g``: m/s²; ``v_max_xyz``: per-axis NED
    speed limits (m/s), None or inf for none; ``n_steps``: control pieces of the numerical
    solution; ``rtol``: relative tolerance on T.
    """
    if not k_twr > 1.0:
        raise ValueError(f"thrust-to-weight ratio must be > 1 (the mass must be able to hover), got {k_twr}")
    delta = np.asarray(target_ned, dtype=float) - np.asarray(start_ned, dtype=float)
    r = float(np.linalg.norm(delta))
    if r == 0.0:
        return 0.0
    T_free = t_min_unlimited(start_ned, target_ned, k_twr, g)
    vmax = np.full(3, np.inf) if v_max_xyz is None else np.asarray(v_max_xyz, dtype=float)
    if np.any(vmax <= 0):
        raise ValueError(f"speed limits must be > 0, got {vmax.tolist()}")
    # Constant net acceleration A d̂ for T_free ends at velocity 2Δ/T_free: optimal if inside the box.
    if np.all(np.abs(2.0 * delta / T_free) <= vmax):
        return T_free
    # one BLAS thread: threaded OpenBLAS was 1.8x slower for these ~150x150 solves on a busy 2-core machine
    with threadpool_limits(limits=1, user_api="blas"):
        return _t_min_numeric(delta, k_twr, g, vmax, n_steps, rtol)


def _t_min_numeric(delta, k, g, vmax, n, rtol) -> float:
    """Minimum time for N-piece controls as one convex program (module docstring), by a barrier method."""
    r = float(np.linalg.norm(delta))
    d_hat = delta / r
    box = np.isfinite(vmax)
    c2 = np.where(box, vmax, 1.0) ** 2
    R2 = (k * g) ** 2
    gz = np.array([0.0, 0.0, g])
    beta = (n - np.arange(n) - 0.5) / n ** 2             # p(T) = T² Σ_k beta_k w_k
    idx = np.arange(n)
    upper = np.maximum.outer(idx, idx)                   # (Lᵀ D L)_jk = Σ_{m >= max(j,k)} D_m
    nv = 3 * n + 1                                       # x = [w_x (n), w_y (n), w_z (n), σ], σ = 1/T²

    def unpack(x):
        W = x[:3 * n].reshape(3, n).T
        Y = np.cumsum(W, axis=0) / n                     # V_k = T Y_k: node velocities / T
        return W, Y, x[-1]

    def barrier(x):
        """φ(x): −Σ log(R² − ‖w_k − g ẑ‖²) − Σ log(v_max_i² σ − Y_ki²); inf outside."""
        W, Y, sigma = unpack(x)
        X = W - gz
        q = R2 - np.einsum("ij,ij->i", X, X)
        sv = (c2 * sigma - Y ** 2)[:, box]
        if np.any(q <= 0) or np.any(sv <= 0):
            return math.inf
        return -np.sum(np.log(q)) - np.sum(np.log(sv))

    def derivatives(x):
        W, Y, sigma = unpack(x)
        X = W - gz
        q = R2 - np.einsum("ij,ij->i", X, X)
        sv = np.where(box, c2 * sigma - Y ** 2, 1.0)
        on = box.astype(float)
        gY = on * 2.0 * Y / sv                           # ∂φ/∂Y
        hYY = on * (2.0 / sv + 4.0 * Y ** 2 / sv ** 2)   # ∂²φ/∂Y² (diagonal)
        hYs = on * (-2.0 * Y * c2 / sv ** 2)             # ∂²φ/∂Y∂σ
        grad = np.empty(nv)
        grad[:3 * n] = (2.0 * X / q[:, None] + np.cumsum(gY[::-1], axis=0)[::-1] / n).T.reshape(-1)
        grad[-1] = -np.sum(on * c2 / sv)
        H = np.zeros((nv, nv))
        S = np.cumsum(hYY[::-1], axis=0)[::-1]
        Ss = np.cumsum(hYs[::-1], axis=0)[::-1] / n
        for i in range(3):
            H[i * n:(i + 1) * n, i * n:(i + 1) * n] = S[upper, i] / n ** 2
            H[i * n:(i + 1) * n, -1] = H[-1, i * n:(i + 1) * n] = Ss[:, i]
        H[-1, -1] = np.sum(on * c2 ** 2 / sv ** 2)
        coef = 4.0 / q ** 2
        for i in range(3):
            for j in range(3):
                H[i * n + idx, j * n + idx] += coef * X[:, i] * X[:, j] + (2.0 / q if i == j else 0.0)
        return grad, H

    # Equality Σ_k beta_k w_k − σ Δ = 0 (3 rows), and the KKT matrix around it.
    A = np.zeros((3, nv))
    for i in range(3):
        A[i, i * n:(i + 1) * n] = beta
    A[:, -1] = -delta
    kkt = np.zeros((nv + 3, nv + 3))
    kkt[nv:, :nv], kkt[:nv, nv:] = A, A.T
    # Strictly feasible start: a slow straight flight, constant w = a0 d̂ for a long T0.
    T0 = 2.0 * max(math.sqrt(4.0 * r / ((k - 1.0) * g)), 2.0 * r * float(np.max(np.abs(d_hat[box]) / vmax[box])))
    while True:
        sigma0 = 1.0 / T0 ** 2
        x = np.concatenate([np.repeat(2.0 * r * sigma0 * d_hat, n), [sigma0]])
        if barrier(x) < math.inf:
            break
        T0 *= 2.0
    m = n + n * int(box.sum())                           # number of inequality constraints
    t = 1.0 / sigma0
    while True:
        F = -t * x[-1] + barrier(x)
        for _ in range(100):                             # centering: Newton with equality constraints
            grad, H = derivatives(x)
            gF = grad.copy()
            gF[-1] -= t
            kkt[:nv, :nv] = H
            dx = np.linalg.solve(kkt, np.concatenate([-gF, np.zeros(3)]))[:nv]
            decrement = -gF @ dx
            if decrement / 2 < 1e-9:
                break
            alpha = 1.0
            while alpha > 1e-12:                         # backtracking: stay feasible, Armijo
                F_new = -t * (x[-1] + alpha * dx[-1]) + barrier(x + alpha * dx)
                if F_new <= F - 0.25 * alpha * decrement:
                    break
                alpha *= 0.5
            x, F = x + alpha * dx, F_new
        if m / t < 0.5 * rtol * x[-1]:                   # σ within rtol/2 of optimal: T within rtol/4
            break
        t *= 50.0
    return 1.0 / math.sqrt(x[-1])


class Ahead:
    """T_min of known starts computed ahead, in a forked helper process, while the pilot flies.

    ``jobs``: argument tuples of :func:`t_min` (start, goal, k, g, speed limits), in the order
    they will be asked for. The helper is a fork of this process (the same code and inputs, so
    the same bits as a call here) that writes each value, in order, down a pipe; :meth:`get`
    reads up to the one asked for (waiting for it if the helper is behind). Without ``os.fork``,
    if the helper fails or is silent for ``patience_s``, :meth:`get` answers None and the caller
    computes the value itself. One evaluation's T_min (~25 ms a start when a limit binds) then
    no longer holds up every vehicle of a fleet at each reset.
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
                for i, job in enumerate(self.jobs):
                    rec = self.RECORD.pack(i, t_min(*job))
                    while rec:
                        rec = rec[os.write(w, rec):]
            except BaseException:
                status = 1
            finally:
                os._exit(status)
        os.close(w)
        self._pid, self._fd = pid, r

    def get(self, job) -> float | None:
        """T_min of ``job`` from the helper, or None (not one of its jobs, or the helper is gone)."""
        if job in self.values:
            return self.values[job]
        if job not in self._index:
            return None
        while job not in self.values and self._fd is not None:
            ready, _, _ = select.select([self._fd], [], [], self.patience_s)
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
