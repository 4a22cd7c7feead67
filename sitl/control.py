"""Onboard flight controllers: the classical cascade position → velocity → attitude → body rates →
the mixer's three coefficients (c_T, c_My, c_Mx), on the thesis model (§3.3.1–3.3.2).

Each loop is a proportional law on the loop below it, run once per control period ``dt`` with its
output held over the period (as every command is, sitl/vehicle.py). The gains are the
``control:`` section of vehicle.yaml (:class:`ControlGains`); their derivation:

* **body rates** (``rate_k_per_s`` = k_ω): eq 3.19a/b give P_dot = M_x / I_xx − k_P R Q; the law
  M_x = I_xx (k_ω (P_sp − P) + k_P R Q) (the gyroscopic term cancelled) makes one control period
  of the held moment an exact first-order step, P_{k+1} − P_sp = (1 − k_ω dt)(P_k − P_sp): no
  overshoot, the error halves each 20 ms period at k_ω = 25 /s. Moments beyond ±M^max (eqs
  3.35–3.36, 34 rad/s² on the Iris) clamp: the rate then slews.
* **attitude** (``attitude_k_per_s`` = k_a): the Euler rate setpoints θ_dot_sp = k_a (θ_sp − θ),
  φ_dot_sp = k_a (φ_sp − φ) become body rates by eqs 3.28a/b solved for P and Q at the yaw rate R
  the vehicle has (yaw is not controlled, below). With the rate loop as a lag 1/k_ω the angle obeys s² + k_ω s + k_ω k_a = 0;
  ζ = ½ √(k_ω / k_a) ≥ 1 for k_a ≤ k_ω / 4: k_a = 6 /s gives ζ ≈ 1.0 (no overshoot).
* **acceleration → attitude and thrust**: the thrust vector F = m (a_sp − g e_D) (eqs 3.20–3.23,
  NED) sets the body z axis −F/|F|; its roll and pitch at the current yaw come from eq 3.25's
  third column. Vertical first: the horizontal part is cut to the tilt limit and to what T^max
  leaves. The thrust T = −F_D / (cos θ cos φ) at the current attitude gives the vertical
  acceleration asked for whatever the tilt reached so far, as c_T = 2 (T − T^min)/(T^max − T^min)
  − 1 (eq 3.34 inverted).
* **velocity** (``velocity_k_xy_per_s``, ``velocity_k_z_per_s`` = k_v): a_sp = k_v (v_sp − v) +
  a_ff. No integral term: the model has no force the feedforward m g misses (the controller uses
  the vehicle's own parameters), so the steady-state error is zero without one (tested). The
  horizontal loop is 5x slower than the attitude loop's natural frequency (√(k_ω k_a) = 12 rad/s)
  so the two stay decoupled; the vertical one acts through the thrust, which is instant (ideal
  motors), so it may be faster.
* **position** (``position_k_xy_per_s``, ``position_k_z_per_s`` = k_p): v_sp = k_p (p_sp − p) + v_ff,
  the horizontal speed capped at the mode's cruise speed, the vertical at its climb and descent
  speeds. With the velocity lag 1/k_v: ζ = ½ √(k_v / k_p) = 0.71 at k_p = 1, k_v = 2.

Yaw is not controlled: the mixer of the thesis has no yaw-moment coefficient (M_z is zero
unless a rotor saturates, eq 3.40), so every loop works at whatever heading the vehicle has and
yaw setpoints are not followed. Every output is finite and in [−1, 1]; setpoints are checked
(NaN or infinite: ValueError naming it) and clamped to the limits (rates, tilt, speeds).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from sitl import config
from sitl.config import require
from sitl.vehicle import VehicleParams


@dataclass(frozen=True)
class ControlGains:
    """Gains and limits of the onboard controllers (``control:`` section of vehicle.yaml)."""
    rate_k_per_s: float            # k_ω, 1/s: body-rate loop (P, Q)
    rate_max_rad_s: float          # |P_sp|, |Q_sp| at most this
    attitude_k_per_s: float        # k_a, 1/s: roll/pitch angle loop
    tilt_max_deg: float            # roll/pitch setpoints and the thrust vector's tilt at most this
    velocity_k_xy_per_s: float     # k_v horizontal, 1/s
    velocity_k_z_per_s: float      # k_v vertical, 1/s
    position_k_xy_per_s: float     # k_p horizontal, 1/s
    position_k_z_per_s: float      # k_p vertical, 1/s

    def validate(self, where: str) -> None:
        for name in ("rate_k_per_s", "rate_max_rad_s", "attitude_k_per_s", "velocity_k_xy_per_s",
                     "velocity_k_z_per_s", "position_k_xy_per_s", "position_k_z_per_s"):
            value = getattr(self, name)
            require(value > 0, f"{where}.{name}", f"must be > 0, got {value}")
        require(0 < self.tilt_max_deg < 80, f"{where}.tilt_max_deg", f"must be in (0, 80) degrees, got {self.tilt_max_deg}")
        require(self.attitude_k_per_s <= self.rate_k_per_s / 4, f"{where}.attitude_k_per_s",
                f"must be <= rate_k_per_s / 4 = {self.rate_k_per_s / 4:g} (damping >= 1 of the attitude loop), "
                f"got {self.attitude_k_per_s}")


def load_control_gains(user: dict | None = None, overrides: dict | None = None) -> ControlGains:
    """Shipped vehicle.yaml's ``control:`` section, then the user file's, then ``overrides``."""
    return config.load(ControlGains, "control", "sitl", "vehicle.yaml", user, overrides)


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


def _finite(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {value!r}")
    return v


class Limits(NamedTuple):
    """Speed limits of a position setpoint (m/s): horizontal norm, climb, descent."""
    xy_mps: float
    up_mps: float
    down_mps: float


class Cascade:
    """The cascade of the module docstring for one vehicle. Each method maps the vehicle state
    ``s`` (a `sitl.vehicle.VehicleState`) and one loop's setpoint to (c_T, c_My, c_Mx)."""

    def __init__(self, params: VehicleParams, gains: ControlGains, dt_s: float):
        self.p = params
        self.k = gains
        self.dt = dt_s
        self._tilt_max = math.radians(gains.tilt_max_deg)
        self._k_P = (params.Izz_kgm2 - params.Iyy_kgm2) / params.Ixx_kgm2   # 3.19a gyroscopic term
        self._k_Q = (params.Ixx_kgm2 - params.Izz_kgm2) / params.Iyy_kgm2   # 3.19b

    # -- thrust ---------------------------------------------------------------------------------
    def c_T_of(self, T_N: float) -> float:
        """c_T for total thrust ``T_N`` (eq 3.34 inverted), clamped to [-1, 1]."""
        p = self.p
        return _clamp(2.0 * (T_N - p.T_min_N) / (p.T_max_N - p.T_min_N) - 1.0, -1.0, 1.0)

    # -- loops, innermost first -----------------------------------------------------------------
    def rates(self, s, P_sp: float, Q_sp: float, c_T: float) -> tuple[float, float, float]:
        """Body roll and pitch rates (rad/s, FRD) at thrust coefficient ``c_T``."""
        k = self.k
        r = k.rate_max_rad_s
        P_sp = _clamp(_finite("P_sp", P_sp), -r, r)
        Q_sp = _clamp(_finite("Q_sp", Q_sp), -r, r)
        c_T = _clamp(_finite("c_T", c_T), -1.0, 1.0)
        p = self.p
        M_x = p.Ixx_kgm2 * (k.rate_k_per_s * (P_sp - s.P) + self._k_P * s.R * s.Q)    # 3.19a
        M_y = p.Iyy_kgm2 * (k.rate_k_per_s * (Q_sp - s.Q) + self._k_Q * s.P * s.R)    # 3.19b
        return (c_T, _clamp(M_y / p.My_max_Nm, -1.0, 1.0), _clamp(M_x / p.Mx_max_Nm, -1.0, 1.0))

    def attitude(self, s, phi_sp: float, theta_sp: float, c_T: float) -> tuple[float, float, float]:
        """Roll ``phi_sp`` and pitch ``theta_sp`` (rad; clamped to the tilt limit) at ``c_T``."""
        phi_sp, theta_sp = self._tilt_limited(_finite("phi_sp", phi_sp), _finite("theta_sp", theta_sp))
        ka = self.k.attitude_k_per_s
        phi_dot, theta_dot = ka * (phi_sp - s.phi), ka * (theta_sp - s.theta)
        # 3.28a/b solved for the body rates, at the yaw rate R the vehicle has (not controlled)
        sp, cp = math.sin(s.phi), max(math.cos(s.phi), 0.5)
        Q_sp = (theta_dot + s.R * sp) / cp                         # 3.28a
        P_sp = phi_dot - (s.Q * sp + s.R * cp) * math.tan(s.theta)  # 3.28b
        return self.rates(s, P_sp, Q_sp, c_T)

    def _tilt_limited(self, phi: float, theta: float) -> tuple[float, float]:
        """(phi, theta) whose tilt of the body z axis, acos(cos phi cos theta), is at most the limit:
        beyond it, the axis is tipped back toward the vertical in the same direction (eq 3.25's third
        column in the heading frame, n = (cos phi sin theta, -sin phi, cos phi cos theta))."""
        t = self._tilt_max
        phi, theta = _clamp(phi, -0.5 * math.pi, 0.5 * math.pi), _clamp(theta, -0.5 * math.pi, 0.5 * math.pi)
        cp = math.cos(phi)
        if cp * math.cos(theta) >= math.cos(t):
            return phi, theta
        n_x, n_y = cp * math.sin(theta), -math.sin(phi)
        h = math.hypot(n_x, n_y)
        st, ct = math.sin(t), math.cos(t)
        n_x, n_y = n_x / h * st, n_y / h * st
        return math.asin(-n_y), math.atan2(n_x, ct)

    def acceleration(self, s, a_n: float, a_e: float, a_d: float) -> tuple[float, float, float]:
        """NED acceleration (m/s²): the thrust vector, tilt-limited, vertical first."""
        a_n, a_e, a_d = _finite("a_n", a_n), _finite("a_e", a_e), _finite("a_d", a_d)
        p = self.p
        m, g = p.mass_kg, p.g_mps2
        # vertical: the thrust's up component -F_D within what the rotors give
        up = _clamp(m * (g - a_d), p.T_min_N, p.T_max_N)
        # horizontal: within the tilt limit and what T_max leaves beside the vertical part
        h = m * math.hypot(a_n, a_e)
        h_max = min(up * math.tan(self._tilt_max), math.sqrt(max(p.T_max_N ** 2 - up * up, 0.0)))
        f_n, f_e = m * a_n, m * a_e
        if h > h_max:
            f_n, f_e = f_n * h_max / h, f_e * h_max / h
        # body z axis n = -F/|F| in the heading frame (rotated by -psi); eq 3.25's third column
        # there is (cos phi sin theta, -sin phi, cos phi cos theta)
        cs, ss = math.cos(s.psi), math.sin(s.psi)
        f_x = cs * f_n + ss * f_e
        f_y = -ss * f_n + cs * f_e
        norm = math.sqrt(f_x * f_x + f_y * f_y + up * up)
        phi_sp = math.asin(_clamp(f_y / norm, -1.0, 1.0))
        theta_sp = math.atan2(-f_x, up)
        tilt = max(math.cos(s.theta) * math.cos(s.phi), 0.5)   # beyond 60° of tilt: do not chase
        return self.attitude(s, phi_sp, theta_sp, self.c_T_of(up / tilt))

    def velocity(self, s, v_n: float, v_e: float, v_d: float,
                 a_ff: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[float, float, float]:
        """NED velocity (m/s; clamped to the vehicle's speed limits) with an acceleration feedforward."""
        p, k = self.p, self.k
        v_n = _clamp(_finite("v_n", v_n), -p.v_max_x_mps, p.v_max_x_mps)
        v_e = _clamp(_finite("v_e", v_e), -p.v_max_y_mps, p.v_max_y_mps)
        v_d = _clamp(_finite("v_d", v_d), -p.v_max_z_mps, p.v_max_z_mps)
        kxy, kz = k.velocity_k_xy_per_s, k.velocity_k_z_per_s
        return self.acceleration(s, kxy * (v_n - s.x_dot) + a_ff[0], kxy * (v_e - s.y_dot) + a_ff[1],
                                 kz * (v_d - s.z_dot) + a_ff[2])

    def position(self, s, n: float, e: float, d: float | None, limits: Limits,
                 v_ff: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[float, float, float]:
        """NED position (m) at the speeds ``limits`` allows, with a velocity feedforward ``v_ff``.
        ``d`` None: the vertical axis follows the velocity ``v_ff[2]`` alone (a landing's descent)."""
        n, e = _finite("n", n), _finite("e", e)
        k = self.k
        v_n = k.position_k_xy_per_s * (n - s.x) + v_ff[0]
        v_e = k.position_k_xy_per_s * (e - s.y) + v_ff[1]
        v_d = v_ff[2] if d is None else k.position_k_z_per_s * (_finite("d", d) - s.z) + v_ff[2]
        v_d = _clamp(v_d, -limits.up_mps, limits.down_mps)
        h = math.hypot(v_n, v_e)
        if h > limits.xy_mps:
            v_n, v_e = v_n * limits.xy_mps / h, v_e * limits.xy_mps / h
        return self.velocity(s, v_n, v_e, v_d)

    def track(self, s, pos, vel, acc, limits: Limits) -> tuple[float, float, float]:
        """A full setpoint, each of ``pos`` (m), ``vel`` (m/s), ``acc`` (m/s²) an NED triple or None:
        the position with the velocity as feedforward, else the velocity with the acceleration as
        feedforward, else the acceleration (at least one must be given)."""
        if pos is not None:
            return self.position(s, pos[0], pos[1], pos[2], limits, vel or (0.0, 0.0, 0.0))
        if vel is not None:
            return self.velocity(s, vel[0], vel[1], vel[2], acc or (0.0, 0.0, 0.0))
        if acc is None:
            raise ValueError("setpoint: position, velocity and acceleration all missing")
        return self.acceleration(s, acc[0], acc[1], acc[2])

    def idle(self) -> tuple[float, float, float]:
        """On the ground: rotors at the thrust floor, no moments (the vehicle rests, sitl/vehicle.py)."""
        return (-1.0, 0.0, 0.0)
