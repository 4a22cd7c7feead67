"""A classical baseline pilot on the same three coefficients as the agent: cascaded PD.

Inputs are only what the link gives (NED position and velocity, Euler angles φ θ ψ, body rates
P Q R) and vehicle constants the env reads as MAVLink parameters (:class:`VehicleInfo`,
``VEH_*``). Output: (c_T, c_My, c_Mx) in [−1, 1] (thesis §3.3.2, eqs 3.34–3.36).

Cascade, each loop a few times faster than the one around it:

1. position → velocity command: toward the target at speed min(k_p·d, √(2·a_brake·d), v_cap),
   each NED component capped at ``speed_frac`` of the vehicle's speed limit. The √ law brakes
   at a constant deceleration so the vehicle arrives fast without overshooting much;
2. velocity → acceleration command a = k_v (v_cmd − v), then the thrust acceleration the rotors
   must give, f = a − g ẑ (NED, gravity is +z); its tilt from vertical is limited to
   ``tilt_max_deg`` and its magnitude to T_max/m, keeping the vertical part first;
3. f → desired roll and pitch with yaw ψ taken into account: in the yaw-aligned frame
   (f' = R_z(−ψ) f) the thrust acceleration of a vehicle at (φ, θ) is
   (T/m)(−cos φ sin θ, sin φ, −cos φ cos θ) (Z-Y-X Euler, thrust along body −z), so
   θ_d = atan2(−f'_x, −f_z) (nose up accelerates toward −X) and φ_d = atan2(f'_y, √(f'_x² + f_z²))
   (right side down accelerates toward +Y); thrust T = m·f·(−b_z) with b_z the current body z
   axis, so a tilted vehicle does not push harder than the vertical part needs;
4. attitude PD → moments: M_x = I_xx (k_att (φ_d − φ) − d_att φ̇), M_y = I_yy (k_att (θ_d − θ) − d_att θ̇),
   with φ̇, θ̇ from the body rates (eq 3.27/3.28); c_Mx = M_x / M_x^max, c_My = M_y / M_y^max,
   c_T = 2 (T − T_min)/(T_max − T_min) − 1 (inverting eq 3.34), all clipped to [−1, 1].

Yaw is not controlled (M_z = 0 by the mixer); the pilot flies at whatever yaw it has.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.frames import Euler
from agent.vehicles.link import VehicleInfo  # noqa: F401  (the vehicle's constants; agent.cli.train imports it from here)


@dataclass(frozen=True)
class PDGains:
    """Gains of the cascade (module docstring); tuned on the Iris (tests/test_pd_pilot.py)."""
    pos_kp: float = 1.5          # 1/s, velocity command per metre of distance (near the target)
    brake_mps2: float = 4.0      # m/s², deceleration of the √ approach law
    speed_frac: float = 0.9      # fraction of each axis speed limit used
    vel_kp: float = 3.0          # 1/s, acceleration per m/s of velocity error
    tilt_max_deg: float = 40.0   # largest commanded tilt of the thrust from vertical
    att_kp: float = 100.0        # 1/s², angular acceleration per rad of attitude error (ω_n = 10 rad/s)
    att_kd: float = 16.0         # 1/s, per rad/s of angle rate (ζ = 0.8)


class PDPilot:
    """Cascaded PD pilot: ``act(pos_ned, vel_ned, euler, rates, target_ned) -> [c_T, c_My, c_Mx]``."""

    def __init__(self, info: VehicleInfo, gains: PDGains | None = None):
        self.info, self.gains = info, gains or PDGains()

    def act(self, pos_ned, vel_ned, euler: Euler, rates_PQR, target_ned) -> np.ndarray:
        """``euler``: attitude as a sitl.frames.Euler (roll φ, pitch θ, yaw ψ), e.g. ``State.euler``."""
        info, k = self.info, self.gains
        m, g = info.mass_kg, info.g_mps2
        pos, vel = np.asarray(pos_ned, dtype=float), np.asarray(vel_ned, dtype=float)
        phi, theta, psi = (float(a) for a in euler)              # Euler's field order
        P, Q, R = (float(w) for w in rates_PQR)

        # 1. position -> velocity command (√ braking law, capped per axis)
        e = np.asarray(target_ned, dtype=float) - pos
        d = float(np.linalg.norm(e))
        v_cap = k.speed_frac * np.asarray(info.v_max_mps, dtype=float)
        speed = min(k.pos_kp * d, math.sqrt(2.0 * k.brake_mps2 * d))
        v_cmd = e / d * speed if d > 1e-9 else np.zeros(3)
        v_cmd = np.clip(v_cmd, -v_cap, v_cap)

        # 2. velocity -> thrust acceleration f = a − g ẑ, tilt- and magnitude-limited
        f = k.vel_kp * (v_cmd - vel) - np.array([0.0, 0.0, g])
        f_up = max(-f[2], 0.1 * g)                       # the vertical part must hold the vehicle up
        f_max = info.T_max_N / m
        f_up = min(f_up, f_max)
        h_max = min(f_up * math.tan(math.radians(k.tilt_max_deg)), math.sqrt(max(f_max ** 2 - f_up ** 2, 0.0)))
        f_h = f[:2]
        if np.linalg.norm(f_h) > h_max:
            f_h = f_h * (h_max / np.linalg.norm(f_h))

        # 3. desired roll and pitch in the yaw-aligned frame; thrust along the current body axis
        c, s = math.cos(psi), math.sin(psi)
        fx, fy = c * f_h[0] + s * f_h[1], -s * f_h[0] + c * f_h[1]
        theta_d = math.atan2(-fx, f_up)
        phi_d = math.atan2(fy, math.hypot(fx, f_up))
        b_z = np.array([math.cos(phi) * math.sin(theta) * c + math.sin(phi) * s,      # R e3 (body z in NED)
                        math.cos(phi) * math.sin(theta) * s - math.sin(phi) * c,
                        math.cos(phi) * math.cos(theta)])
        T = m * float(np.dot(np.array([f_h[0], f_h[1], -f_up]), -b_z))

        # 4. attitude PD -> moment coefficients; Euler rates from body rates (eq 3.27/3.28)
        phi_dot = P + (Q * math.sin(phi) + R * math.cos(phi)) * math.tan(theta)
        theta_dot = Q * math.cos(phi) - R * math.sin(phi)
        M_x = info.Ixx_kgm2 * (k.att_kp * (phi_d - phi) - k.att_kd * phi_dot)
        M_y = info.Iyy_kgm2 * (k.att_kp * (theta_d - theta) - k.att_kd * theta_dot)
        c_T = 2.0 * (T - info.T_min_N) / (info.T_max_N - info.T_min_N) - 1.0      # inverse of eq 3.34
        return np.clip(np.array([c_T, M_y / info.My_max_Nm, M_x / info.Mx_max_Nm]), -1.0, 1.0)


def env_policy(info: VehicleInfo):
    """The PD pilot as an evaluation policy ``policy(obs, env)`` (agent/mdp/evaluate.py): it reads the
    env's state and target, not the observation."""
    pd = PDPilot(info)

    def policy(obs, env):
        s = env.state
        return pd.act(s.position, s.velocity, s.euler, (s.P, s.Q, s.R), env.target)
    return policy
