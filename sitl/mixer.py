"""Control model: agent coefficients → targets → rotor speeds (thesis §3.3.2, eqs 3.34–3.41).

Rotors in the thesis "+" layout at distance L from the centre: R1 at +x, R2 at +y, R3 at −x,
R4 at −y (body FRD); R1, R3 counter-clockwise (positive yaw moment), R2, R4 clockwise (3.24).

Saturation. Eq 3.41 asks for ω_i² = T/(4 k_T) ± M/(2 k_T L). When a target needs a negative
ω_i² (big moment at low thrust) that rotor is set to 0; when it needs more than ω_max² it is
set to ω_max. Each clamp only touches one rotor, so the realised values then differ from the
targets: the total thrust T (3.37), the moment of that rotor's pair (M_y for R1/R3, M_x for
R2/R4, 3.38–3.39) and the yaw moment M_z, which is then no longer zero (3.40). ``saturated``
reports it; :func:`rotor_wrench` gives what the rotors really produce, which is what the
dynamics use. With zero moment coefficients all four rotors are equal, clamped or not, so
pure thrust never yaws.
"""
from __future__ import annotations

import math
from typing import NamedTuple

COEFFICIENTS = ("c_T", "c_My", "c_Mx")


def check_coefficient(name: str, value: object) -> float:
    """``value`` as a float in [-1, 1]; anything else is a ValueError naming the field."""
    try:
        c = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a number in [-1, 1], got {value!r}") from None
    if not math.isfinite(c) or not -1.0 <= c <= 1.0:
        raise ValueError(f"{name}: must be a finite number in [-1, 1], got {value!r}")
    return c


class Mix(NamedTuple):
    """Mixer output for one command (a named tuple: one is built per lockstep step)."""
    T_target_N: float              # T^target, N (3.34)
    M_x_target_Nm: float           # M_x^target, N·m (3.35), rolling moment
    M_y_target_Nm: float           # M_y^target, N·m (3.36), pitching moment
    omega: tuple[float, float, float, float]  # ω_1..ω_4, rad/s (3.41, clamped to [0, ω_max])
    saturated: bool                # a rotor was clamped: targets above not all met


def targets(p, c_T, c_My, c_Mx) -> tuple:
    """(T^target, M_x^target, M_y^target, the four ω_i² before clamping) of checked coefficients
    (3.34–3.36, 3.41a–d): floats for one vehicle, or numpy arrays of N (the same operations)."""
    T_target = p.T_min_N + 0.5 * (c_T + 1.0) * (p.T_max_N - p.T_min_N)   # 3.34
    M_x_target = c_Mx * p.Mx_max_Nm                                      # 3.35
    M_y_target = c_My * p.My_max_Nm                                      # 3.36
    k_T, L = p.k_T, p.arm_length_m
    a = T_target / (4.0 * k_T)           # (rad/s)^2 per rotor for the thrust
    b_x = M_x_target / (2.0 * k_T * L)   # (rad/s)^2 differential R4 − R2 for M_x
    b_y = M_y_target / (2.0 * k_T * L)   # (rad/s)^2 differential R1 − R3 for M_y
    return T_target, M_x_target, M_y_target, (a + b_y, a - b_x, a - b_y, a + b_x)   # 3.41a–d, squared


def mix(p, c_T: float, c_My: float, c_Mx: float) -> Mix:
    """Rotor speeds for coefficients (c_T, c_My, c_Mx) on vehicle ``p`` (a VehicleParams)."""
    c_T = check_coefficient("c_T", c_T)
    c_My = check_coefficient("c_My", c_My)
    c_Mx = check_coefficient("c_Mx", c_Mx)
    T_target, M_x_target, M_y_target, omega_sq = targets(p, c_T, c_My, c_Mx)
    omega_max_sq = p.omega_max_rad_s * p.omega_max_rad_s
    saturated = False
    omega = []
    for s in omega_sq:
        if s < 0.0:
            s, saturated = 0.0, True
        elif s > omega_max_sq:
            s, saturated = omega_max_sq, True
        omega.append(math.sqrt(s))
    return Mix(T_target, M_x_target, M_y_target, tuple(omega), saturated)


def rotor_wrench(p, omega: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """(T, M_x, M_y, M_z) in N and N·m that rotor speeds ``omega`` (rad/s) produce (3.37–3.40):
    floats, or four numpy arrays of N vehicles.

    T is the thrust magnitude; it acts along body −z (3.23).
    """
    o1, o2, o3, o4 = omega
    w1, w2, w3, w4 = o1 * o1, o2 * o2, o3 * o3, o4 * o4   # ω_i², (rad/s)²
    k_T, L = p.k_T, p.arm_length_m
    T = k_T * (w1 + w2 + w3 + w4)                    # 3.37 (3.4, 3.18c)
    M_x = k_T * (w4 - w2) * L                        # 3.38: R4 (−y) up-thrust rolls right side down
    M_y = k_T * (w1 - w3) * L                        # 3.39: R1 (+x) up-thrust pitches nose up
    M_z = p.k_MT * (w1 - w2 + w3 - w4)               # 3.40 with the signs of 3.24
    return T, M_x, M_y, M_z
