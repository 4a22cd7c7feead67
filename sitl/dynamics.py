"""Rigid-body quadcopter dynamics (thesis §3.3.1.5, eqs 3.18–3.28).

State s (12 floats, this order): x, y, z (m, NED) · u, v, w (m/s, body FRD) · theta, phi,
psi (rad, Z-Y-X Euler: pitch, roll, yaw) · P, Q, R (rad/s, body rates).

Inputs are the rotor wrench (T, M_x, M_y, M_z) of :func:`sitl.mixer.rotor_wrench`, held over a
step. Thrust acts along body −z (3.23). The moment signs are those of 3.38–3.40 (M_x =
L k_T (ω4² − ω2²), M_y = L k_T (ω1² − ω3²)), which are r × F for the rotor positions; 3.19a/b
as printed carry the opposite sign once 3.23 is substituted, and would make c_My > 0 pitch
nose down.

Aerodynamic forces are not modelled (§3.3.1.2): the thesis stands in for drag by capping the
speed per direction, done here by :func:`limit_speed` after each step. The ground (z = 0) is a
projection done by the vehicle (sitl/vehicle.py).

One implementation for one vehicle or many: on plain floats (one vehicle: a derivative costs a few
microseconds) or on numpy arrays of N vehicles (``sitl-run --vehicles N``, the state a sequence
of 12 arrays). :func:`make_state_derivative` is plain arithmetic plus sin and cos, chosen by the
number type of the wrench; elementwise IEEE arithmetic gives the same bits either way, and numpy's
sin/cos are used only where they give math's bits (:func:`array_trig`). The speed limit's branches
have an array form, :func:`limit_speed_arrays`. numpy is imported only for arrays.
"""
from __future__ import annotations

import math
from typing import Callable, Sequence

State = Sequence[float]
Derivative = Callable[[State], list]

X, Y, Z, U, V, W, THETA, PHI, PSI, P_, Q_, R_ = range(12)   # indices into the state
_INSIDE = 1.0 - 1e-9       # limit_speed's early exit keeps clear of rounding at the limit itself


def make_state_derivative(p, T: float, M_x: float, M_y: float, M_z: float) -> Derivative:
    """f(s) = ds/dt for vehicle ``p`` (a VehicleParams) under a constant wrench.

    ``T`` N (thrust magnitude), ``M_x``, ``M_y``, ``M_z`` N·m (body moments): floats for one
    vehicle, or numpy arrays of N vehicles (then ``f`` takes and returns 12 arrays of N).
    """
    trig = _float_trig if isinstance(T, (float, int)) else _array_trig
    g = p.g_mps2                                   # m/s^2
    a_T = T / p.mass_kg                            # m/s^2, thrust per unit mass (3.18c, 3.23)
    Ixx, Iyy, Izz = p.Ixx_kgm2, p.Iyy_kgm2, p.Izz_kgm2   # kg·m^2
    P_dot_M, Q_dot_M, R_dot_M = M_x / Ixx, M_y / Iyy, M_z / Izz   # rad/s^2 from the moments
    k_P, k_Q, k_R = (Izz - Iyy) / Ixx, (Ixx - Izz) / Iyy, (Iyy - Ixx) / Izz   # gyroscopic terms

    def f(s: State) -> list:
        x, y, z, u, v, w, theta, phi, psi, P, Q, R = s
        st, sp, ss, ct, cp, cs = trig(s)
        # 3.25: (x_dot, y_dot, z_dot) = Rz(psi) Ry(theta) Rx(phi) (u, v, w); sp·st, cp·st and g·ct
        # are each formed once, as the written-out products form them (left to right: the same bits)
        spst, cpst, gct = sp * st, cp * st, g * ct
        x_dot = ct * cs * u + (spst * cs - cp * ss) * v + (cpst * cs + sp * ss) * w
        y_dot = ct * ss * u + (spst * ss + cp * cs) * v + (cpst * ss - sp * cs) * w
        z_dot = -st * u + sp * ct * v + cp * ct * w
        # 3.18 with the weight of 3.20–3.22 and the thrust of 3.23
        u_dot = v * R - w * Q - g * st                  # 3.18a, 3.20
        v_dot = w * P - u * R + gct * sp                # 3.18b, 3.21
        w_dot = u * Q - v * P + gct * cp - a_T          # 3.18c, 3.22, 3.23
        # 3.19 (principal axes: no products of inertia)
        P_dot = P_dot_M - k_P * R * Q                   # 3.19a
        Q_dot = Q_dot_M - k_Q * P * R                   # 3.19b
        R_dot = R_dot_M - k_R * P * Q                   # 3.19c
        # 3.28 (singular at theta = ±90°, as the thesis notes)
        q_r = Q * sp + R * cp
        theta_dot = Q * cp - R * sp                     # 3.28a
        psi_dot = q_r / ct                              # 3.28c
        phi_dot = P + psi_dot * st                      # 3.28b
        return [x_dot, y_dot, z_dot, u_dot, v_dot, w_dot, theta_dot, phi_dot, psi_dot,
                P_dot, Q_dot, R_dot]

    return f


def _float_trig(s) -> tuple:
    """sin and cos of one vehicle's theta, phi, psi: (st, sp, ss, ct, cp, cs)."""
    theta, phi, psi = s[THETA], s[PHI], s[PSI]
    return math.sin(theta), math.sin(phi), math.sin(psi), math.cos(theta), math.cos(phi), math.cos(psi)


def _array_trig(s) -> tuple:
    """:func:`_float_trig` of N vehicles, ``s`` a (12, N) array: one call of each function on the
    three angle rows (element for element the bits of math's, :func:`array_trig`)."""
    sin, cos = array_trig()
    angles = s[THETA:PSI + 1]
    (st, sp, ss), (ct, cp, cs) = sin(angles), cos(angles)
    return st, sp, ss, ct, cp, cs


_ARRAY_TRIG = None


def array_trig():
    """(sin, cos) for numpy arrays giving, element for element, the bits of math.sin/math.cos.

    numpy's own ufuncs where they agree with the C library on a probe of angles (as on x86-64
    without AVX-512, measured); elementwise math otherwise (numpy may use SIMD approximations on
    other CPUs), so a vehicle's states never depend on how many vehicles stepped with it.
    """
    global _ARRAY_TRIG
    if _ARRAY_TRIG is None:
        import numpy as np
        probe = np.concatenate([np.linspace(-7.0, 7.0, 4001), np.geomspace(1e-12, 3.0, 500),
                                -np.geomspace(1e-12, 3.0, 500)])
        same = (np.array_equal(np.sin(probe), [math.sin(a) for a in probe])
                and np.array_equal(np.cos(probe), [math.cos(a) for a in probe]))
        if same:
            _ARRAY_TRIG = (np.sin, np.cos)
        else:
            m_sin, m_cos = np.frompyfunc(math.sin, 1, 1), np.frompyfunc(math.cos, 1, 1)
            _ARRAY_TRIG = (lambda a: m_sin(a).astype(float), lambda a: m_cos(a).astype(float))
    return _ARRAY_TRIG


def ned_velocity(s: State) -> tuple[float, float, float]:
    """(x_dot, y_dot, z_dot) in m/s, NED, of state ``s`` (eq 3.25)."""
    st, sp, ss, ct, cp, cs = _float_trig(s)
    return _ned_of(_rotation(st, ct, sp, cp, ss, cs), s[U], s[V], s[W])


def _rotation(st, ct, sp, cp, ss, cs) -> tuple:
    """The nine entries, row by row, of eq 3.25's body-to-NED rotation Rz(psi) Ry(theta) Rx(phi), from
    the sines and cosines of theta, phi, psi (floats, or arrays of N vehicles: the same operations)."""
    return (ct * cs, sp * st * cs - cp * ss, cp * st * cs + sp * ss,
            ct * ss, sp * st * ss + cp * cs, cp * st * ss - sp * cs,
            -st, sp * ct, cp * ct)


def limit_speed(s: State, v_max_x: float, v_max_y: float, v_max_z: float, h: float) -> State:
    """Speed limits standing in for drag (§3.3.1.2), as a projection after each physics step of ``h`` s.

    Each NED velocity component (x_dot, y_dot, z_dot, eq 3.25) is clamped to ±v_max of its
    axis (m/s) and the body velocity (u, v, w) recomputed from it with eq 3.26. The position
    gives back what the excess speed added during the step: that excess grew from zero over the
    step (the velocity started at or inside the limit), so it moved the vehicle ½·excess·h too
    far. Without this a vehicle pushing against a limit creeps ½·a·h per second beyond it, and
    the flight depends on the step size at first order (at full climb thrust, 45 mm/s with
    10 ms steps); with it, the default 20 ms step agrees with a 1 ms one to 8e-4 m in 2 s of
    speed-limited flight, a 10 ms step with a 0.5 ms one to 1.3e-4 m (bench/bench_physics.py). ``s`` is returned unchanged (the same object)
    when no component exceeds its limit.
    """
    u, v, w = s[U], s[V], s[W]
    v_min = min(v_max_x, v_max_y, v_max_z)
    if u * u + v * v + w * w <= v_min * v_min * _INSIDE:
        return s                    # slower than every limit: no NED component (|R_i·(u, v, w)| <= |(u, v, w)|) exceeds its own
    st, sp, ss, ct, cp, cs = _float_trig(s)
    r11, r12, r13, r21, r22, r23, r31, r32, r33 = r = _rotation(st, ct, sp, cp, ss, cs)   # 3.25
    x_dot, y_dot, z_dot = _ned_of(r, u, v, w)
    if -v_max_x <= x_dot <= v_max_x and -v_max_y <= y_dot <= v_max_y and -v_max_z <= z_dot <= v_max_z:
        return s
    xl = min(max(x_dot, -v_max_x), v_max_x)
    yl = min(max(y_dot, -v_max_y), v_max_y)
    zl = min(max(z_dot, -v_max_z), v_max_z)
    s = list(s)
    half_h = 0.5 * h
    s[X] -= (x_dot - xl) * half_h                           # the excess speed's share of the step
    s[Y] -= (y_dot - yl) * half_h
    s[Z] -= (z_dot - zl) * half_h
    s[U] = r11 * xl + r21 * yl + r31 * zl                    # 3.26: (u, v, w) = R^T (x_dot, y_dot, z_dot)
    s[V] = r12 * xl + r22 * yl + r32 * zl
    s[W] = r13 * xl + r23 * yl + r33 * zl
    return s


def limit_speed_arrays(s, v_max_x: float, v_max_y: float, v_max_z: float, h: float):
    """:func:`limit_speed` on N vehicles at once: ``s`` is a (12, N) array; returns the 12 arrays
    of the limited state and their NED velocities (x_dot, y_dot, z_dot: :func:`ned_velocity` of
    each vehicle's limited state, the same bits, for the wire without a second rotation).

    The same arithmetic, in the same order, as the float form; its two early exits become a mask,
    so a vehicle inside its limits keeps its state bit for bit and one beyond them gets exactly
    the float form's clamped state.
    """
    import numpy as np
    u, v, w = s[U], s[V], s[W]
    st, sp, ss, ct, cp, cs = _array_trig(s)
    r11, r12, r13, r21, r22, r23, r31, r32, r33 = r = _rotation(st, ct, sp, cp, ss, cs)   # 3.25
    x_dot, y_dot, z_dot = _ned_of(r, u, v, w)
    xl = np.minimum(np.maximum(x_dot, -v_max_x), v_max_x)
    yl = np.minimum(np.maximum(y_dot, -v_max_y), v_max_y)
    zl = np.minimum(np.maximum(z_dot, -v_max_z), v_max_z)
    over = (xl != x_dot) | (yl != y_dot) | (zl != z_dot)
    if not over.any():
        return s, (x_dot, y_dot, z_dot)
    s = list(s)
    half_h = 0.5 * h
    where = np.where
    s[X] = where(over, s[X] - (x_dot - xl) * half_h, s[X])       # the excess speed's share of the step
    s[Y] = where(over, s[Y] - (y_dot - yl) * half_h, s[Y])
    s[Z] = where(over, s[Z] - (z_dot - zl) * half_h, s[Z])
    s[U] = where(over, r11 * xl + r21 * yl + r31 * zl, u)           # 3.26: (u, v, w) = R^T (x_dot, y_dot, z_dot)
    s[V] = where(over, r12 * xl + r22 * yl + r32 * zl, v)
    s[W] = where(over, r13 * xl + r23 * yl + r33 * zl, w)
    return s, _ned_of(r, s[U], s[V], s[W])


def _ned_of(r, u, v, w) -> tuple:
    """(x_dot, y_dot, z_dot) of eq 3.25 from the rotation's nine entries ``r`` (floats or arrays)."""
    r11, r12, r13, r21, r22, r23, r31, r32, r33 = r
    return r11 * u + r12 * v + r13 * w, r21 * u + r22 * v + r23 * w, r31 * u + r32 * v + r33 * w
