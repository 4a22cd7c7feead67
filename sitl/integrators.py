"""Time integration of the whole state (thesis §3.3.1.6–3.3.1.7).

Two schemes behind one interface, ``step(f, y, h) -> y_next`` with ``reset()``:

* :class:`RK4`: classical fourth-order Runge–Kutta (4 evaluations of f per step).
* :class:`BDF5`: the thesis's fifth-order backward differentiation formula (eq 3.33),

      y_{n+1} = 60/137 (h f(y_{n+1}) + 5 y_n − 5 y_{n−1} + 10/3 y_{n−2} − 5/4 y_{n−3} + 1/5 y_{n−4}),

  applied to all 12 state variables at once. It is implicit; it is solved as a
  predictor–corrector: the predictor extrapolates the last k states with the polynomial of
  degree k−1 (error O(h^k)), then ``CORRECTOR_ITERATIONS`` fixed-point evaluations of the
  formula each multiply the remaining error by about 60/137·h·‖∂f/∂y‖. With k = 5 the
  predictor error O(h^5) is thus reduced below the formula's own local error O(h^6), so the
  method converges at fifth order (tests/test_integrators.py measures it).

  The formula needs the four previous states. For the first four steps after a reset
  (§3.3.1.7: "more simple - and thus less precise - methods") the start-up is either
  ``"rk4"`` — RK4 steps, which keep the global error O(h^5) — or ``"bdf"`` — BDF1..BDF4 on
  the states available, as the thesis describes; the implicit-Euler first step then limits
  the global error to O(h^2) (measured), though with a small constant.

The history is the sequence of states passed in as ``y``, so a projection applied between
steps (speed limits) is part of it. Call ``reset()`` whenever the state or f jumps (reset,
ground contact, a new held input) or h changes.
"""
from __future__ import annotations

from collections import deque
from typing import Callable, Literal, Sequence

State = Sequence[float]
Derivative = Callable[[State], Sequence[float]]

CORRECTOR_ITERATIONS = 2

# BDFk: y_{n+1} = sum_j ALPHA[k][j] y_{n-j} + BETA[k] h f(y_{n+1}); k = 5 is eq 3.33.
ALPHA = {
    1: (1.0,),
    2: (4 / 3, -1 / 3),
    3: (18 / 11, -9 / 11, 2 / 11),
    4: (48 / 25, -36 / 25, 16 / 25, -3 / 25),
    5: (300 / 137, -300 / 137, 200 / 137, -75 / 137, 12 / 137),   # 60/137 · (5, −5, 10/3, −5/4, 1/5)
}
BETA = {1: 1.0, 2: 2 / 3, 3: 6 / 11, 4: 12 / 25, 5: 60 / 137}
# Value at t_{n+1} of the polynomial of degree k−1 through y_n, …, y_{n−k+1} (equal spacing).
EXTRAPOLATE = {1: (1.0,), 2: (2.0, -1.0), 3: (3.0, -3.0, 1.0), 4: (4.0, -6.0, 4.0, -1.0),
               5: (5.0, -10.0, 10.0, -5.0, 1.0)}


def _axpy(y: State, c: float, k: State) -> list:
    """y + c·k element-wise: an RK4 stage's state. Written out for the vehicle's 12 states (the hot
    path: the generic comprehension costs as much as a derivative evaluation there), bit for bit
    the same sums as the comprehension used for any other length; on a stacked numpy state (12 rows
    of N vehicles, sitl.vehicle.step_control_batch) one array operation, element for element the same."""
    if hasattr(y, "ndim"):
        return y + c * k
    if len(y) != 12:
        return [a + c * b for a, b in zip(y, k)]
    y0, y1, y2, y3, y4, y5, y6, y7, y8, y9, y10, y11 = y
    k0, k1, k2, k3, k4, k5, k6, k7, k8, k9, k10, k11 = k
    return [y0 + c * k0, y1 + c * k1, y2 + c * k2, y3 + c * k3, y4 + c * k4, y5 + c * k5,
            y6 + c * k6, y7 + c * k7, y8 + c * k8, y9 + c * k9, y10 + c * k10, y11 + c * k11]


def _rk4_sum(y: State, h6: float, k1: State, k2: State, k3: State, k4: State) -> list:
    """y + h/6 (k1 + 2 k2 + 2 k3 + k4) element-wise, as ``a + h6 * (b1 + 2.0 * (b2 + b3) + b4)``;
    written out for the 12 states like :func:`_axpy` (bit for bit the comprehension's sums)."""
    if hasattr(y, "ndim"):
        return y + h6 * (k1 + 2.0 * (k2 + k3) + k4)
    if len(y) != 12:
        return [a + h6 * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4)]
    y0, y1, y2, y3, y4, y5, y6, y7, y8, y9, y10, y11 = y
    a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11 = k1
    b0, b1, b2, b3, b4, b5, b6, b7, b8, b9, b10, b11 = k2
    c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11 = k3
    d0, d1, d2, d3, d4, d5, d6, d7, d8, d9, d10, d11 = k4
    return [y0 + h6 * (a0 + 2.0 * (b0 + c0) + d0), y1 + h6 * (a1 + 2.0 * (b1 + c1) + d1),
            y2 + h6 * (a2 + 2.0 * (b2 + c2) + d2), y3 + h6 * (a3 + 2.0 * (b3 + c3) + d3),
            y4 + h6 * (a4 + 2.0 * (b4 + c4) + d4), y5 + h6 * (a5 + 2.0 * (b5 + c5) + d5),
            y6 + h6 * (a6 + 2.0 * (b6 + c6) + d6), y7 + h6 * (a7 + 2.0 * (b7 + c7) + d7),
            y8 + h6 * (a8 + 2.0 * (b8 + c8) + d8), y9 + h6 * (a9 + 2.0 * (b9 + c9) + d9),
            y10 + h6 * (a10 + 2.0 * (b10 + c10) + d10), y11 + h6 * (a11 + 2.0 * (b11 + c11) + d11)]


def rk4_step(f: Derivative, y: State, h: float) -> list:
    """One classical Runge–Kutta step of size h."""
    h2 = 0.5 * h
    k1 = f(y)
    k2 = f(_axpy(y, h2, k1))
    k3 = f(_axpy(y, h2, k2))
    k4 = f(_axpy(y, h, k3))
    return _rk4_sum(y, h / 6.0, k1, k2, k3, k4)


class RK4:
    """Classical fourth-order Runge–Kutta; no history."""

    name = "rk4"

    def reset(self) -> None:
        """Nothing to clear (single-step method)."""

    def step(self, f: Derivative, y: State, h: float) -> list:
        return rk4_step(f, y, h)


def _combine(coefs: Sequence[float], states: Sequence[State]) -> list:
    """sum_j coefs[j] · states[j], element-wise (written out per length: this is the hot path)."""
    n = len(coefs)
    if n == 5:
        c0, c1, c2, c3, c4 = coefs
        return [c0 * a + c1 * b + c2 * c + c3 * d + c4 * e for a, b, c, d, e in zip(*states)]
    if n == 4:
        c0, c1, c2, c3 = coefs
        return [c0 * a + c1 * b + c2 * c + c3 * d for a, b, c, d in zip(*states)]
    if n == 3:
        c0, c1, c2 = coefs
        return [c0 * a + c1 * b + c2 * c for a, b, c in zip(*states)]
    if n == 2:
        c0, c1 = coefs
        return [c0 * a + c1 * b for a, b in zip(*states)]
    return [coefs[0] * a for a in states[0]]


class BDF5:
    """Thesis eq 3.33 (BDF5) as a predictor–corrector, with RK4 or BDF1..4 start-up."""

    name = "bdf5"

    def __init__(self, startup: Literal["rk4", "bdf"] = "rk4"):
        if startup not in ("rk4", "bdf"):
            raise ValueError(f"bdf5_startup: must be 'rk4' or 'bdf', got {startup!r}")
        self.startup = startup
        self._past: deque = deque(maxlen=4)   # y_{n-1}, y_{n-2}, … (newest first)

    def reset(self) -> None:
        """Forget the history: the next four steps are start-up steps again."""
        self._past.clear()

    def step(self, f: Derivative, y: State, h: float) -> list:
        states = [y, *self._past]             # y_n, y_{n-1}, …, newest first
        k = len(states)                       # order available: 1..5
        self._past.appendleft(y)
        if k < 5 and self.startup == "rk4":
            return rk4_step(f, y, h)
        alpha, hb = ALPHA[k], h * BETA[k]
        known = _combine(alpha, states)       # sum_j alpha_j y_{n-j}
        y_next = _combine(EXTRAPOLATE[k], states)   # predictor
        for _ in range(CORRECTOR_ITERATIONS):        # corrector: y = known + h·beta·f(y)
            y_next = [a + hb * d for a, d in zip(known, f(y_next))]
        return y_next


def make_integrator(integrator: str, bdf5_startup: str = "rk4") -> RK4 | BDF5:
    """The integrator named in the sim settings ('rk4' or 'bdf5')."""
    if integrator == "rk4":
        return RK4()
    if integrator == "bdf5":
        return BDF5(bdf5_startup)
    raise ValueError(f"integrator: must be 'rk4' or 'bdf5', got {integrator!r}")
