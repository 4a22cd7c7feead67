"""The simulated quadcopter: parameters, physics settings, state, ground contact (thesis §3.3.1–3.3.2).

Frames: NED world (z = 0 is the ground at home, z < 0 is up), FRD body; see sitl/frames.py.

One physics step (``step_physics``, ``physics_dt`` = control period / sub-steps):

1. integrate the 12-state ODE of sitl/dynamics.py (RK4 or the thesis BDF5) under the rotor
   wrench of the held command (rotor speeds change only when a command is set: ideal motors,
   as in the thesis);
2. speed limits (§3.3.1.2, stand-in for drag): clamp x_dot, y_dot, z_dot to ±v_max, back to
   u, v, w with eq 3.26;
3. ground (z = 0): a step that ends at z >= 0 is a touchdown. Downward speed z_dot above
   ``crash_speed_mps`` is a crash: ``crashed``, disarmed (rotors stop), held where it hit with
   the attitude it had, every velocity and rate zero; ``arm()`` is refused until ``reset()``.
   A gentler touchdown lands: on the ground, levelled by its legs (roll = pitch = 0, yaw kept),
   velocities and rates zero. On the ground nothing moves (friction holds x, y) until the
   thrust's vertical component T cos(theta) cos(phi) exceeds the weight m g; then it lifts off.
   A resting vehicle is not integrated at all, so it stays exactly at z = 0.

The BDF5 history is restarted at every touchdown and whenever the rotor wrench changes (new
command, arm, disarm): f jumps there, and a multistep formula whose history spans the jump is
only first-order accurate (with the history kept, RK4 and BDF5 disagreed by 2 mrad of pitch
after one 0.1 s moment pulse; restarted, to rounding, 1e-16 rad). With ``bdf5_startup: rk4`` this keeps
BDF5 fifth-order inside each control period; fifth-order steps need ``physics_substeps`` >= 5
when the command changes every period.

Command after construction, ``reset()`` and ``disarm()``: the cleared command
(c_T, c_My, c_Mx) = (0, 0, 0), zero moments at mid thrust (T_min + T_max)/2. With the shipped
parameters (T_min = 2 m g − T_max, see vehicle.yaml) that is exactly the hover thrust, so a
vehicle reset in the air holds still until its pilot speaks.

Determinism: physics never reads the sim clock, and ``reset()`` clears state, history, command
and flags, so the same reset and commands give bit-identical states whatever came before.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from operator import is_
from typing import Literal, NamedTuple

from sitl import config
from sitl.config import require
from sitl.dynamics import (PHI, PSI, R_, THETA, X, Y, Z, limit_speed, limit_speed_arrays, make_state_derivative,
                           ned_velocity)
from sitl.frames import Euler, canonical_euler, ned_to_body, rotate
from sitl.integrators import make_integrator, rk4_step
from sitl.mixer import Mix, mix, rotor_wrench, targets


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of the quadcopter (``vehicle:`` section of vehicle.yaml)."""
    mass_kg: float           # m, kg
    g_mps2: float            # g, m/s^2, gravitational acceleration
    arm_length_m: float      # L, m, centre to each rotor ("+" layout)
    Ixx_kgm2: float          # I_xx, kg·m^2, roll axis
    Iyy_kgm2: float          # I_yy, kg·m^2, pitch axis
    Izz_kgm2: float          # I_zz, kg·m^2, yaw axis
    k_T: float               # thrust coefficient, N/(rad/s)^2 (eq 3.4)
    k_MT: float              # thrust-moment coefficient, N·m/(rad/s)^2 (eq 3.5)
    omega_max_rad_s: float   # ω_max, rad/s, highest rotor speed
    T_min_N: float           # T^min, N, total thrust at c_T = −1 (eq 3.34)
    T_max_N: float           # T^max, N, total thrust at c_T = +1 (eq 3.34)
    Mx_max_Nm: float         # M_x^max, N·m, rolling moment at c_Mx = ±1 (eq 3.35)
    My_max_Nm: float         # M_y^max, N·m, pitching moment at c_My = ±1 (eq 3.36)
    v_max_x_mps: float       # m/s, speed limit along X (north), stands in for drag
    v_max_y_mps: float       # m/s, speed limit along Y (east)
    v_max_z_mps: float       # m/s, speed limit along Z (vertical, both ways)

    @property
    def weight_N(self) -> float:
        """m g, N."""
        return self.mass_kg * self.g_mps2

    @property
    def thrust_to_weight(self) -> float:
        """T^max / (m g)."""
        return self.T_max_N / self.weight_N

    @property
    def hover_c_T(self) -> float:
        """c_T whose target thrust (3.34) equals the weight."""
        return 2.0 * (self.weight_N - self.T_min_N) / (self.T_max_N - self.T_min_N) - 1.0

    def validate(self, where: str) -> None:
        for name in ("mass_kg", "g_mps2", "arm_length_m", "Ixx_kgm2", "Iyy_kgm2", "Izz_kgm2", "k_T",
                     "k_MT", "omega_max_rad_s", "Mx_max_Nm", "My_max_Nm", "v_max_x_mps",
                     "v_max_y_mps", "v_max_z_mps"):
            value = getattr(self, name)
            require(value > 0, f"{where}.{name}", f"must be > 0, got {value}")
        I = (self.Ixx_kgm2, self.Iyy_kgm2, self.Izz_kgm2)
        for i, name in enumerate(("Ixx_kgm2", "Iyy_kgm2", "Izz_kgm2")):
            require(I[i] <= I[(i + 1) % 3] + I[(i + 2) % 3], f"{where}.{name}",
                    f"a rigid body needs each principal inertia <= the sum of the other two, got {I}")
        W = self.weight_N
        require(0 <= self.T_min_N < W, f"{where}.T_min_N",
                f"must be >= 0 and below the weight m*g = {W:.4g} N (so c_T = -1 descends), got {self.T_min_N}")
        require(self.T_max_N > W, f"{where}.T_max_N",
                f"must exceed the weight m*g = {W:.4g} N (so the vehicle can climb), got {self.T_max_N}")
        rotors_max = 4.0 * self.k_T * self.omega_max_rad_s ** 2
        require(self.T_max_N <= rotors_max * (1 + 1e-9), f"{where}.T_max_N",
                f"must be <= 4*k_T*omega_max^2 = {rotors_max:.6g} N (what the rotors give), got {self.T_max_N}")
        pair_max = 2.0 * self.k_T * self.arm_length_m * self.omega_max_rad_s ** 2
        for name in ("Mx_max_Nm", "My_max_Nm"):
            value = getattr(self, name)
            require(value <= pair_max * (1 + 1e-9), f"{where}.{name}",
                    f"must be <= 2*k_T*L*omega_max^2 = {pair_max:.6g} N*m (one rotor full, its opposite off), got {value}")


@dataclass(frozen=True)
class PhysicsSettings:
    """Numerical settings of the physics (``sim.physics:`` in sim.yaml)."""
    integrator: Literal["rk4", "bdf5"] = "rk4"   # RK4, or the thesis BDF5 (eq 3.33)
    bdf5_startup: Literal["rk4", "bdf"] = "rk4"  # first four BDF5 steps: RK4, or BDF1..BDF4 (§3.3.1.7)
    control_period_ms: int = 20                 # ms, one agent action (DESIGN §5 default)
    physics_substeps: int = 1                   # physics steps per control period (1: one 20 ms RK4 step, as the thesis integrates once per time step)
    crash_speed_mps: float = 2.0                # m/s, ground contact faster than this is a crash

    @property
    def control_period_us(self) -> int:
        return self.control_period_ms * 1000

    @property
    def physics_dt_us(self) -> int:
        """Physics step, whole µs."""
        return self.control_period_us // self.physics_substeps

    @property
    def physics_dt_s(self) -> float:
        return self.physics_dt_us / 1e6

    def validate(self, where: str) -> None:
        require(self.integrator in ("rk4", "bdf5"), f"{where}.integrator",
                f"must be 'rk4' or 'bdf5', got {self.integrator!r}")
        require(self.bdf5_startup in ("rk4", "bdf"), f"{where}.bdf5_startup",
                f"must be 'rk4' or 'bdf', got {self.bdf5_startup!r}")
        require(self.control_period_ms > 0, f"{where}.control_period_ms",
                f"must be > 0, got {self.control_period_ms}")
        require(self.physics_substeps >= 1, f"{where}.physics_substeps",
                f"must be >= 1, got {self.physics_substeps}")
        require(self.control_period_us % self.physics_substeps == 0, f"{where}.physics_substeps",
                f"control period {self.control_period_us} us / {self.physics_substeps} sub-steps "
                f"is not a whole number of microseconds")
        require(self.crash_speed_mps > 0, f"{where}.crash_speed_mps",
                f"must be > 0, got {self.crash_speed_mps}")


def load_vehicle_params(user: dict | None = None, overrides: dict | None = None) -> VehicleParams:
    """Shipped vehicle.yaml, then the user file's ``vehicle:`` section, then ``overrides``."""
    return config.load(VehicleParams, "vehicle", "sitl", "vehicle.yaml", user, overrides)


class VehicleState(NamedTuple):
    """Snapshot of the vehicle, SI units; angles canonical (theta in [−π/2, π/2], phi, psi in [−π, π)).

    Immutable; a named tuple rather than a frozen dataclass because one is built every lockstep
    step (1.6 µs instead of 4.4 µs: a frozen dataclass sets each of its 28 fields through
    object.__setattr__). Read it by field name."""
    t_s: float                   # s, sim time
    x: float                     # m, NED north
    y: float                     # m, NED east
    z: float                     # m, NED down (<= 0: on or above the ground)
    u: float                     # m/s, body FRD
    v: float
    w: float
    theta: float                 # rad, pitch
    phi: float                   # rad, roll
    psi: float                   # rad, yaw
    P: float                     # rad/s, body roll rate
    Q: float                     # rad/s, body pitch rate
    R: float                     # rad/s, body yaw rate
    x_dot: float                 # m/s, NED velocity (eq 3.25)
    y_dot: float
    z_dot: float
    omega: tuple[float, float, float, float]   # rad/s, rotors R1..R4
    c_T: float                   # held command coefficients, [-1, 1]
    c_My: float
    c_Mx: float
    T_N: float                   # N, total thrust the rotors produce (3.37)
    M_x_Nm: float                # N·m, realised body moments (3.38–3.40)
    M_y_Nm: float
    M_z_Nm: float
    armed: bool
    on_ground: bool
    crashed: bool
    saturated: bool              # the mixer clamped a rotor: targets not all met

    def to_dict(self, into: dict | None = None) -> dict:
        """Flat numeric fields for JSON recording: omega1..omega4, booleans as 0/1.

        Called every recorded control step, so the field lists are computed once (below the class).
        ``into``: a dict filled in place and returned (the recorder reuses one: no new dict per step).
        """
        d = {} if into is None else into
        # by position, in one C-level update: the tuple's slices are the fields' values (2.0-2.9 µs
        # here against 3.1-3.2 µs by attribute names)
        armed, on_ground, crashed, saturated = self[24:]
        d.update(zip(_RECORD_KEYS, self[:16] + self[17:24] + self[16] + (
            1 if armed else 0, 1 if on_ground else 0, 1 if crashed else 0, 1 if saturated else 0)))
        return d


_STATE_FLAGS = ("armed", "on_ground", "crashed", "saturated")
_STATE_FLOATS = tuple(f for f in VehicleState._fields if f != "omega" and f not in _STATE_FLAGS)
_RECORD_KEYS = _STATE_FLOATS + ("omega1", "omega2", "omega3", "omega4") + _STATE_FLAGS
# to_dict's slices: 16 floats, omega, 7 floats, 4 flags
assert VehicleState._fields[16] == "omega" and VehicleState._fields[24:] == _STATE_FLAGS

_STOPPED = (0.0, 0.0, 0.0, 0.0)
_HALF_PI = 0.5 * math.pi


class Vehicle:
    """Quadcopter with held command, integrator and ground contact. See the module docstring."""

    def __init__(self, params: VehicleParams, physics):
        # ``physics``: a PhysicsSettings, or sim settings holding one as ``.physics``.
        physics = getattr(physics, "physics", physics)
        self.params = params
        self.physics: PhysicsSettings = physics
        self._integrator = make_integrator(physics.integrator, physics.bdf5_startup)
        self._dt_us = physics.physics_dt_us
        self._h = physics.physics_dt_s
        self._sim_time_us = 0
        self._wrench = None
        self._motion_settable = False           # True from reset() to the first step (set_motion)
        self._place((0.0, 0.0, 0.0), 0.0)
        self._armed = False
        self._update_rotors()

    # -- lifecycle ---------------------------------------------------------------------------

    def reset(self, start_ned: tuple[float, float, float], yaw: float = 0.0) -> None:
        """Place the vehicle at ``start_ned`` (m, NED, z <= 0) with yaw ``yaw`` (rad), at rest and level.

        Zero velocity, roll, pitch and rates (thesis §3.2); armed; integrator history, crash
        and command cleared. Sim time keeps running. Non-finite values or z > 0 (below the
        ground): ValueError, state unchanged.
        """
        try:
            x, y, z = (float(c) for c in start_ned)
            psi = float(yaw)
        except (TypeError, ValueError):
            raise ValueError(f"start_ned/yaw: must be three numbers and a number, got {start_ned!r}, {yaw!r}") from None
        for name, value in (("start_ned[0]", x), ("start_ned[1]", y), ("start_ned[2]", z), ("yaw", psi)):
            if not math.isfinite(value):
                raise ValueError(f"{name}: must be finite, got {value!r}")
        if z > 0.0:
            raise ValueError(f"start_ned[2]: z = {z} m is below the ground (NED, z <= 0 is on or above it)")
        self._place((x, y, z), psi)
        self._armed = True
        self._update_rotors()
        self._motion_settable = True

    def set_motion(self, vel_ned: tuple[float, float, float], phi: float, theta: float, P: float,
                   Q: float) -> None:
        """Set the motion of the flight just reset, at the same sim time (DESIGN "Reset in motion").

        ``vel_ned`` = (x_dot, y_dot, z_dot) m/s NED; roll ``phi`` and pitch ``theta`` rad; body FRD
        rates ``P``, ``Q`` rad/s. Position, yaw psi and yaw rate R stay as ``reset()`` set them. The
        body velocity is (u, v, w) = R^T (x_dot, y_dot, z_dot) with the rotation of the new attitude
        (eq 3.26, the inverse of 3.25); the integrator history is cleared. Allowed only after
        ``reset()`` and before the first physics step; ValueError (state unchanged) otherwise, and for
        non-finite values, a velocity beyond the per-axis speed limits or |phi|, |theta| >= pi/2.
        """
        if not self._motion_settable:
            raise ValueError("motion: only between a reset and the first step of its flight")
        try:
            x_dot, y_dot, z_dot = (float(c) for c in vel_ned)
            phi, theta, P, Q = float(phi), float(theta), float(P), float(Q)
        except (TypeError, ValueError):
            raise ValueError(f"motion: must be a velocity of three numbers and four numbers, got "
                             f"{vel_ned!r}, {phi!r}, {theta!r}, {P!r}, {Q!r}") from None
        p = self.params
        for name, value in (("vel_ned[0]", x_dot), ("vel_ned[1]", y_dot), ("vel_ned[2]", z_dot),
                            ("phi", phi), ("theta", theta), ("P", P), ("Q", Q)):
            if not math.isfinite(value):
                raise ValueError(f"{name}: must be finite, got {value!r}")
        for name, value, limit in (("vel_ned[0]", x_dot, p.v_max_x_mps), ("vel_ned[1]", y_dot, p.v_max_y_mps),
                                   ("vel_ned[2]", z_dot, p.v_max_z_mps)):
            if abs(value) > limit:
                raise ValueError(f"{name}: {value:g} m/s is beyond the speed limit of its axis ({limit:g} m/s)")
        for name, value in (("phi", phi), ("theta", theta)):
            if abs(value) >= 0.5 * math.pi:
                raise ValueError(f"{name}: |{value:g}| rad must be below pi/2")
        x, y, z, psi, R = self._s[X], self._s[Y], self._s[Z], self._s[PSI], self._s[R_]
        u, v, w = rotate(ned_to_body(Euler(phi=phi, theta=theta, psi=psi)), x_dot, y_dot, z_dot)   # 3.26
        self._s = (x, y, z, u, v, w, theta, phi, psi, P, Q, R)
        # Resting on the ground only if nothing moves; else the first step integrates (and may touch down).
        self._on_ground = z == 0.0 and not any((x_dot, y_dot, z_dot, phi, theta, P, Q))
        self._integrator.reset()

    def _place(self, ned: tuple[float, float, float], psi: float) -> None:
        x, y, z = ned
        self._s = (x, y, z, 0.0, 0.0, 0.0, 0.0, 0.0, psi, 0.0, 0.0, 0.0)
        self._on_ground = z == 0.0
        self._crashed = False
        self._c = (0.0, 0.0, 0.0)
        self._integrator.reset()

    def arm(self) -> bool:
        """Arm (rotors follow the held command). Refused (returns False) after a crash until reset()."""
        if self._crashed:
            return False
        if not self._armed:
            self._armed = True
            self._update_rotors()
        return True

    def disarm(self) -> None:
        """Disarm: rotors stop, command cleared."""
        self._armed = False
        self._motion_settable = False
        self._c = (0.0, 0.0, 0.0)
        self._update_rotors()

    def set_command(self, c_T: float, c_My: float, c_Mx: float) -> None:
        """Hold coefficients (c_T, c_My, c_Mx), each finite in [−1, 1] (else ValueError naming it).

        Applied to the rotors while armed; a disarmed vehicle keeps its rotors stopped.
        """
        m = mix(self.params, c_T, c_My, c_Mx)   # validates before anything changes
        self._c = (float(c_T), float(c_My), float(c_Mx))
        self._update_rotors(m)

    def _update_rotors(self, m: Mix | None = None) -> None:
        if self._armed:
            m = m or mix(self.params, *self._c)
            omega, saturated = m.omega, m.saturated
        else:
            omega, saturated = _STOPPED, False
        self._set_rotors(omega, saturated, rotor_wrench(self.params, omega))

    def _set_rotors(self, omega, saturated: bool, wrench) -> None:
        """The rotor speeds, the mixer's saturation and the wrench they make (set_command_batch: on arrays)."""
        self._omega, self._saturated = omega, saturated
        if wrench != self._wrench:
            # f jumps here; a multistep formula across the jump would be only first-order accurate
            self._integrator.reset()
            self._wrench = wrench
            self._f = None              # made when a step of this vehicle alone needs it (a batch makes its own)

    # -- time --------------------------------------------------------------------------------

    def step_physics(self) -> None:
        """Advance one physics step of ``physics.physics_dt_s`` under the held command."""
        if not self._begin_step():
            return
        p = self.params
        s = self._integrator.step(self._derivative(), self._s, self._h)
        self._end_step(limit_speed(s, p.v_max_x_mps, p.v_max_y_mps, p.v_max_z_mps, self._h))

    def _derivative(self):
        f = self._f
        if f is None:
            f = self._f = make_state_derivative(self.params, *self._wrench)
        return f

    def _begin_step(self) -> bool:
        """The clock's part of a physics step; False if the vehicle rests on the ground (nothing to integrate)."""
        self._sim_time_us += self._dt_us
        self._motion_settable = False
        if self._on_ground:
            s = self._s
            T = self._wrench[0]
            if T * math.cos(s[THETA]) * math.cos(s[PHI]) <= self.params.weight_N:
                return False                            # resting: the ground holds it exactly
            self._on_ground = False                     # lift-off
        return True

    def _end_step(self, s) -> None:
        """The integrated, speed-limited state ``s`` becomes the state (ground contact first)."""
        if s[Z] >= 0.0:
            s = self._touchdown(s)
        self._s = s

    def step_control(self) -> None:
        """``physics.physics_substeps`` physics steps: one control period."""
        for _ in range(self.physics.physics_substeps):
            self.step_physics()

    def _touchdown(self, s) -> tuple:
        """Ground contact at the end of a step: land or crash (module docstring)."""
        z_dot = ned_velocity(s)[2]                      # m/s, downward speed at contact
        e = canonical_euler(Euler(phi=s[PHI], theta=s[THETA], psi=s[PSI]))
        theta, phi, psi = e.theta, e.phi, e.psi
        if z_dot > self.physics.crash_speed_mps:
            self._crashed = True
            self.disarm()
        else:
            theta = phi = 0.0
        self._on_ground = True
        self._integrator.reset()
        return (s[0], s[1], 0.0, 0.0, 0.0, 0.0, theta, phi, psi, 0.0, 0.0, 0.0)

    @property
    def sim_time_us(self) -> int:
        """Sim time in whole µs since construction; never goes back (resets keep it running)."""
        return self._sim_time_us

    # -- state -------------------------------------------------------------------------------

    @property
    def armed(self) -> bool:
        return self._armed

    @property
    def on_ground(self) -> bool:
        return self._on_ground

    @property
    def crashed(self) -> bool:
        return self._crashed

    @property
    def position(self) -> tuple[float, float, float]:
        """(x, y, z) m NED: the snapshot's position without a snapshot."""
        s = self._s
        return s[0], s[1], s[2]

    def snapshot(self) -> VehicleState:
        x, y, z, u, v, w, theta, phi, psi, P, Q, R = self._s
        x_dot, y_dot, z_dot = ned_velocity(self._s)
        if not (-_HALF_PI <= theta <= _HALF_PI and -math.pi <= phi < math.pi and -math.pi <= psi < math.pi):
            e = canonical_euler(Euler(phi=phi, theta=theta, psi=psi))   # (already canonical: unchanged)
            theta, phi, psi = e.theta, e.phi, e.psi
        T, M_x, M_y, M_z = self._wrench
        c_T, c_My, c_Mx = self._c
        # positional, in the field order of VehicleState (4x cheaper than 28 keywords; every lockstep step)
        return VehicleState(
            self._sim_time_us / 1e6, x, y, z, u, v, w, theta, phi, psi, P, Q, R, x_dot, y_dot, z_dot,
            self._omega, c_T, c_My, c_Mx, T, M_x, M_y, M_z,
            self._armed, self._on_ground, self._crashed, self._saturated)


# Below this many vehicles stepping them one by one on floats is cheaper than one step on arrays
# (numpy's per-call overhead: ~360 us a batched RK4 step for any N up to ~30, ~15 us a vehicle on
# floats; crossover measured at N ~ 30 on the AMD EPYC VM, docs/benchmarks.md).
BATCH_MIN = 32


def step_control_batch(vehicles: list[Vehicle], min_batch: int = BATCH_MIN, wrench=None):
    """One control period of every vehicle in ``vehicles`` (same parameters and physics settings),
    their integration done together on arrays (DESIGN §3 "Many vehicles in one process").

    Each vehicle ends bit for bit where its own :meth:`Vehicle.step_control` would take it: the same
    equations (sitl/dynamics.py on arrays, the same operations in the same order), the speed limit's
    array form, and the per-vehicle rules (resting on the ground, touchdown) as in
    :meth:`Vehicle.step_physics`. BDF5 keeps a history per vehicle, so it steps them one by one;
    so are fewer than ``min_batch`` (where that is cheaper; the results are the same bits).

    ``wrench``: the vehicles' wrenches as 4 arrays (T, M_x, M_y, M_z), as :func:`set_command_batch`
    returns them, else read from the vehicles. Returns the states after the step (:class:`Stepped`,
    for :func:`state_columns`) when every vehicle was integrated on arrays and none touched the
    ground, else None.
    """
    if len(vehicles) < max(2, min_batch) or vehicles[0].physics.integrator != "rk4":
        for v in vehicles:
            v.step_control()
        return None
    import numpy as np                  # only a fleet loads numpy (a one-vehicle start stays lean)
    global _LAST_ROWS
    first = vehicles[0]
    p, h = first.params, first._h
    out = None
    for _ in range(first.physics.physics_substeps):
        flying = [v for v in vehicles if v._begin_step()]
        out = None
        if len(flying) < max(2, min_batch):
            for v in flying:
                v._end_step(limit_speed(rk4_step(v._derivative(), v._s, h), p.v_max_x_mps, p.v_max_y_mps,
                                        p.v_max_z_mps, h))
            continue
        rows, S = _LAST_ROWS
        if len(rows) != len(flying) or not all(map(is_, [v._s for v in flying], rows)):
            S = np.array([v._s for v in flying]).T.copy()          # (12, n): one row per state variable
        if wrench is not None and len(flying) == len(vehicles):
            T, M_x, M_y, M_z = wrench
        else:
            T, M_x, M_y, M_z = np.array([v._wrench for v in flying]).T.copy()
        f = make_state_derivative(p, T, M_x, M_y, M_z)
        s = rk4_step(lambda y: np.array(f(y)), S, h)          # the stages on the stacked (12, n) state
        s, ned = limit_speed_arrays(s, p.v_max_x_mps, p.v_max_y_mps, p.v_max_z_mps, h)
        S = np.array(s)
        rows = S.T.tolist()
        for v, row in zip(flying, rows):
            v._end_step(row)
        if len(flying) == len(vehicles) and (S[Z] < 0.0).all():   # no touchdown: the rows are the states
            _LAST_ROWS = rows, S
            out = Stepped(S, ned)
        else:
            _LAST_ROWS = (), None
    return out


class Stepped(NamedTuple):
    """What :func:`step_control_batch` leaves: the states as a (12, N) array and their NED velocities
    (x_dot, y_dot, z_dot: arrays of N, as the speed limit computed them)."""
    S: object
    ned: tuple


# step_control_batch's last rows (each vehicle's state list) and their (12, n) array: a vehicle whose
# state is still that very list starts the next batch from the array instead of a rebuilt one
_LAST_ROWS: tuple = ((), None)


def set_command_batch(vehicles: list[Vehicle], commands) -> tuple | None:
    """:meth:`Vehicle.set_command` of each armed vehicle in ``vehicles`` with its ``commands`` row, the
    mixer (eqs 3.34–3.41) and the rotor wrench (3.37–3.40) on arrays: the same operations in the same
    order as :func:`sitl.mixer.mix` (its :func:`~sitl.mixer.targets` and :func:`~sitl.mixer.rotor_wrench`
    on arrays; only the clamp has an array form; IEEE arithmetic and sqrt give the same bits), so
    each vehicle ends with what its own call would give. A disarmed vehicle, or a coefficient
    outside [−1, 1], goes through :meth:`Vehicle.set_command` itself (its rules, its ValueError).
    ``commands``: n rows (c_T, c_My, c_Mx), a sequence or an n x 3 array. Returns the wrenches as 4
    arrays (T, M_x, M_y, M_z: for :func:`step_control_batch`), or None when they went one by one."""
    import numpy as np
    C = np.array(commands, dtype=float).reshape(-1, 3)
    if not ((C >= -1.0) & (C <= 1.0)).all() or not all([v._armed for v in vehicles]):   # NaN fails both
        for v, c in zip(vehicles, C.tolist()):
            v.set_command(*c)
        return None
    p = vehicles[0].params
    omega_sq = np.stack(targets(p, *C.T)[3])                             # 3.34–3.36, 3.41a–d, squared
    omega_max_sq = p.omega_max_rad_s * p.omega_max_rad_s
    saturated = ((omega_sq < 0.0) | (omega_sq > omega_max_sq)).any(axis=0)     # mix()'s clamp, on arrays
    omega = np.sqrt(np.minimum(np.maximum(omega_sq, 0.0), omega_max_sq))
    T, M_x, M_y, M_z = rotor_wrench(p, tuple(omega))                     # 3.37–3.40
    for v, c, om, sat, wrench in zip(vehicles, zip(*C.T.tolist()), zip(*omega.tolist()), saturated.tolist(),
                                     zip(T.tolist(), M_x.tolist(), M_y.tolist(), M_z.tolist())):
        v._c = c
        v._set_rotors(om, sat, wrench)
    return T, M_x, M_y, M_z


_ANGLE_LO = _ANGLE_HI = None       # state_columns: the canonical angles' bounds, (3, 1) arrays once made


def state_columns(vehicles: list[Vehicle], stepped: Stepped | None = None) -> dict:
    """What :meth:`Vehicle.snapshot` gives the wire of each vehicle, as columns (numpy arrays of N, and
    ``t_us`` int64): x, y, z, x_dot, y_dot, z_dot (eq 3.25 on arrays, the same operations),
    the canonical theta, phi, psi, and P, Q, R; the same bits as the snapshots' fields. ``stepped``:
    their states and NED velocities, if known (step_control_batch's result)."""
    import numpy as np
    from sitl.dynamics import _array_trig, _ned_of, _rotation
    if stepped is None:
        S = np.array([v._s for v in vehicles]).T      # (12, n)
        ned = None
    else:
        S, ned = stepped
    x, y, z, u, vv, w, theta, phi, psi, P, Q, R = S
    if ned is None:
        st, sp, ss, ct, cp, cs = _array_trig(S)
        ned = _ned_of(_rotation(st, ct, sp, cp, ss, cs), u, vv, w)
    angles = S[THETA:PSI + 1]
    global _ANGLE_LO, _ANGLE_HI
    if _ANGLE_LO is None:                              # -pi/2 <= theta <= pi/2, -pi <= phi, psi < pi
        _ANGLE_LO = np.array([[-_HALF_PI], [-math.pi], [-math.pi]])
        _ANGLE_HI = np.array([[math.nextafter(_HALF_PI, math.inf)], [math.pi], [math.pi]])
    inside = ((angles >= _ANGLE_LO) & (angles < _ANGLE_HI)).all(axis=0)
    if not inside.all():                               # snapshot()'s canonical angles, vehicle by vehicle
        theta, phi, psi = theta.copy(), phi.copy(), psi.copy()
        for k in np.flatnonzero(~inside):
            e = canonical_euler(Euler(phi=phi[k], theta=theta[k], psi=psi[k]))
            theta[k], phi[k], psi[k] = e.theta, e.phi, e.psi
    x_dot, y_dot, z_dot = ned
    return {"t_us": np.array([v._sim_time_us for v in vehicles], np.int64), "x": x, "y": y, "z": z,
            "x_dot": x_dot, "y_dot": y_dot, "z_dot": z_dot, "theta": theta, "phi": phi, "psi": psi,
            "P": P, "Q": Q, "R": R}
