"""The MAVLink parameter table: the vehicle and sim settings as named REAL32 values.

Names are fixed in docs/architecture.md. Vehicle parameters and the physics numerics are read
only (they are set with ``--config`` before start-up, so a run's physics never changes under a
recording); the live sim settings (sitl.settings.LiveSettings) may be set with PARAM_SET.
Every value is a float32 on the wire (MAV_PARAM_TYPE_REAL32), whole numbers included, so all
clients decode them alike whatever the autopilot type.

With ``--identity px4`` the table goes on with the PX4 parameters the modes read
(sitl.px4.PX4_PARAMS: MIS_TAKEOFF_ALT, MPC_XY_CRUISE, RTL_RETURN_ALT, NAV_ACC_RAD, COM_OF_LOSS_T,
…), under PX4's names with PX4's meanings, each PARAM_SET-able within its range.
"""
from __future__ import annotations

import math
import struct
from typing import Callable, NamedTuple

from sitl.px4 import PX4_PARAMS, AutopilotSettings, param_value, set_param
from sitl.settings import MAX_SPEEDUP, LiveSettings, SimSettings
from sitl.vehicle import VehicleParams

# MAVLink name -> VehicleParams field (all read-only)
VEHICLE_PARAMS = (
    ("VEH_MASS", "mass_kg"), ("VEH_G", "g_mps2"), ("VEH_ARM_L", "arm_length_m"),
    ("VEH_IXX", "Ixx_kgm2"), ("VEH_IYY", "Iyy_kgm2"), ("VEH_IZZ", "Izz_kgm2"),
    ("VEH_KT", "k_T"), ("VEH_KMT", "k_MT"), ("VEH_W_MAX", "omega_max_rad_s"),
    ("VEH_T_MIN", "T_min_N"), ("VEH_T_MAX", "T_max_N"), ("VEH_MX_MAX", "Mx_max_Nm"),
    ("VEH_MY_MAX", "My_max_Nm"), ("VEH_VX_MAX", "v_max_x_mps"), ("VEH_VY_MAX", "v_max_y_mps"),
    ("VEH_VZ_MAX", "v_max_z_mps"),
)
INTEGRATORS = ("rk4", "bdf5")          # SIM_INTEGRATOR 0, 1
FAILSAFE_ACTIONS = ("hover", "t_min")  # SIM_FS_ACTION 0, 1


def float32(v: float) -> float:
    """``v`` rounded to the float32 a PARAM_VALUE carries."""
    return struct.unpack("<f", struct.pack("<f", v))[0]


class Param(NamedTuple):
    name: str
    get: Callable[[], float]
    set: Callable[[float], str | None] | None   # returns an error text, or None when applied; None: read-only


class Parameters:
    """Indexable parameter table (param_index = position, param_count = len)."""

    def __init__(self, vehicle: VehicleParams, sim: SimSettings, live: LiveSettings,
                 autopilot: AutopilotSettings | None = None):
        self.live = live
        ro = [Param(name, (lambda f=field: float(getattr(vehicle, f))), None) for name, field in VEHICLE_PARAMS]
        ph = sim.physics
        ro += [
            Param("SIM_CTRL_MS", lambda: float(ph.control_period_ms), None),
            Param("SIM_SUBSTEPS", lambda: float(ph.physics_substeps), None),
            Param("SIM_INTEGRATOR", lambda: float(INTEGRATORS.index(ph.integrator)), None),
            Param("SIM_LOCKSTEP", lambda: float(sim.lockstep), None),
            Param("SIM_CRASH_SPD", lambda: float(ph.crash_speed_mps), None),
            Param("SIM_RST_RATE", lambda: float(sim.reset_rate_max_rad_s), None),
        ]
        rw = [
            Param("SIM_SPEEDUP", lambda: live.speedup, self._set_speedup),
            Param("SIM_COEF_MODE", lambda: float(live.coefficient_mode), self._set_coef_mode),
            Param("SIM_FS_TIMEOUT", lambda: live.failsafe_timeout_s, self._set_fs_timeout),
            Param("SIM_FS_ACTION", lambda: float(FAILSAFE_ACTIONS.index(live.failsafe_action)), self._set_fs_action),
            Param("SIM_TGT_RADIUS", lambda: live.target_radius_m, self._set_radius),
        ]
        if autopilot is not None:
            rw += [Param(name, (lambda f=field: param_value(autopilot, f)),
                         (lambda v, n=name, f=field: set_param(autopilot, n, f, v))) for name, field in PX4_PARAMS]
        self._params = ro + rw
        self._index = {p.name: i for i, p in enumerate(self._params)}

    def __len__(self) -> int:
        return len(self._params)

    def index(self, name: str) -> int:
        """Index of ``name``, -1 if unknown."""
        return self._index.get(name, -1)

    def at(self, index: int) -> tuple[str, float]:
        """(name, float32 value) of the parameter at ``index``."""
        p = self._params[index]
        return p.name, float32(p.get())

    def set(self, name: str, value: float) -> str | None:
        """Apply PARAM_SET; returns None on success, else why it was refused (value unchanged)."""
        i = self._index.get(name)
        if i is None:
            return f"unknown parameter {name}"
        p = self._params[i]
        if p.set is None:
            return f"{name} is read-only (set it in the config file)"
        if not math.isfinite(value):
            return f"{name} must be finite"
        return p.set(value)

    # -- setters: validate, then change LiveSettings -------------------------------------------
    def _set_speedup(self, v: float) -> str | None:
        if not 0 < v <= MAX_SPEEDUP:
            return f"SIM_SPEEDUP must be in (0, {MAX_SPEEDUP:g}]"
        self.live.speedup = v
        return None

    def _set_coef_mode(self, v: float) -> str | None:
        if v not in (0.0, 1.0):
            return "SIM_COEF_MODE must be 0 or 1"
        self.live.coefficient_mode = v == 1.0
        return None

    def _set_fs_timeout(self, v: float) -> str | None:
        if not 0 < v <= 3600:
            return "SIM_FS_TIMEOUT must be in (0, 3600] s"
        self.live.failsafe_timeout_s = v
        return None

    def _set_fs_action(self, v: float) -> str | None:
        if v not in (0.0, 1.0):
            return "SIM_FS_ACTION must be 0 (hover) or 1 (t_min)"
        self.live.failsafe_action = FAILSAFE_ACTIONS[int(v)]
        return None

    def _set_radius(self, v: float) -> str | None:
        if not v > 0:
            return "SIM_TGT_RADIUS must be > 0"
        self.live.target_radius_m = v
        return None
