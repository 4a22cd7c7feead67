"""Failsafe controller: what the vehicle flies when its pilot falls silent (real-time mode).

Action ``hover``: a level hover by two small PD loops on the thesis model (§3.3.1), run once per
control period:

* attitude: M_y = I_yy (−ω_a² θ − 2 ζ ω_a Q), M_x = I_xx (−ω_a² φ − 2 ζ ω_a P), i.e. a critically
  damped second-order response of θ, φ to zero (small angles: θ̇ ≈ Q, φ̇ ≈ P, eq 3.28), as
  coefficients c_My = M_y / M_y^max, c_Mx = M_x / M_x^max (eqs 3.35–3.36);
* altitude: the downward acceleration a_z = −ω_z² (z − z_ref) − 2 ζ ω_z ż (NED, z_ref = the height
  where the failsafe began) needs thrust T = m (g − a_z) / (cos θ cos φ) (eq 3.20), as
  c_T = 2 (T − T^min) / (T^max − T^min) − 1 (eq 3.34 inverted).

Horizontal motion is not controlled (level attitude only): the vehicle keeps its horizontal
velocity until the speed limits or a new command act. On the ground it stays down (c_T = −1).

Action ``t_min``: every rotor to the thrust floor, (c_T, c_My, c_Mx) = (−1, 0, 0).
"""
from __future__ import annotations

import math

from sitl.vehicle import VehicleParams, VehicleState

OMEGA_ATTITUDE_RAD_S = 6.0    # attitude loop bandwidth: settles in ~1 s, well inside the moment limits
OMEGA_ALTITUDE_RAD_S = 1.5    # altitude loop, 4x slower than attitude so the two stay decoupled
ZETA = 1.0                    # critical damping: no overshoot


def _clamp(v: float) -> float:
    return -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)


class Failsafe:
    """Computes the failsafe coefficients for a held action."""

    def __init__(self, params: VehicleParams):
        self.p = params
        self.z_ref = 0.0

    def engage(self, s: VehicleState) -> None:
        """Start a failsafe: hold the current height."""
        self.z_ref = s.z

    def command(self, action: str, s: VehicleState) -> tuple[float, float, float]:
        """(c_T, c_My, c_Mx) for ``action`` ('hover' or 't_min') in state ``s``; always finite, in [-1, 1]."""
        if action == "t_min" or s.on_ground:
            return (-1.0, 0.0, 0.0)
        p = self.p
        wa, wz = OMEGA_ATTITUDE_RAD_S, OMEGA_ALTITUDE_RAD_S
        M_y = p.Iyy_kgm2 * (-wa * wa * s.theta - 2 * ZETA * wa * s.Q)
        M_x = p.Ixx_kgm2 * (-wa * wa * s.phi - 2 * ZETA * wa * s.P)
        a_z = -wz * wz * (s.z - self.z_ref) - 2 * ZETA * wz * s.z_dot
        tilt = max(math.cos(s.theta) * math.cos(s.phi), 0.5)         # beyond 60° tilt: do not chase
        T = p.mass_kg * (p.g_mps2 - a_z) / tilt
        c_T = 2.0 * (T - p.T_min_N) / (p.T_max_N - p.T_min_N) - 1.0
        return (_clamp(c_T), _clamp(M_y / p.My_max_Nm), _clamp(M_x / p.Mx_max_Nm))
