"""PX4's face of the px4 identity (DESIGN §3 "Standard autopilot face"): its custom-mode encoding and
the PX4 parameters the modes read (sitl/modes.py flies them).

Encoding (PX4 ``px4_custom_mode.h``): custom_mode = main << 16 | sub << 24; main POSCTL 3, AUTO 4
(sub TAKEOFF 2, LOITER 3 = Hold, MISSION 4, RTL 5, LAND 6), OFFBOARD 6. Hold is 0x03040000.
The parameters keep their PX4 names and meanings (MIS_TAKEOFF_ALT, MPC_XY_CRUISE, RTL_RETURN_ALT,
NAV_ACC_RAD, COM_OF_LOSS_T, ...), their defaults in vehicle.yaml's ``autopilot:`` section.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Literal

from sitl import config
from sitl.config import require

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD = 1, 2, 3, 4, 5, 6
SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 2, 3, 4, 5, 6


def custom_mode_of(main: int, sub: int = 0) -> int:
    """PX4's custom_mode of (main, sub)."""
    return (main & 0xFF) << 16 | (sub & 0xFF) << 24


class Mode(enum.Enum):
    """The modes this vehicle flies: value = (PX4 main mode, sub mode)."""
    HOLD = (MAIN_AUTO, SUB_LOITER)
    TAKEOFF = (MAIN_AUTO, SUB_TAKEOFF)
    LAND = (MAIN_AUTO, SUB_LAND)
    RTL = (MAIN_AUTO, SUB_RTL)
    MISSION = (MAIN_AUTO, SUB_MISSION)
    OFFBOARD = (MAIN_OFFBOARD, 0)

    @property
    def custom_mode(self) -> int:
        return custom_mode_of(*self.value)

    @property
    def px4_name(self) -> str:
        """PX4's name of the mode (what MAVSDK and QGroundControl show: Hold is AUTO.LOITER)."""
        return "OFFBOARD" if self is Mode.OFFBOARD else ("AUTO.LOITER" if self is Mode.HOLD else f"AUTO.{self.name}")


def mode_of(main: int | None, sub: int | None) -> Mode | None:
    """The Mode of PX4 (main, sub), or None if this vehicle lacks it (POSCTL, ALTCTL, MANUAL, ...)."""
    if main == MAIN_OFFBOARD:
        return Mode.OFFBOARD
    for m in Mode:
        if m.value == (main, sub):
            return m
    return None


def mode_of_custom(custom_mode: int) -> Mode | None:
    """The Mode of a PX4 custom_mode (SET_MODE #11), or None."""
    return mode_of((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


# -- the PX4 parameters the modes read ------------------------------------------------------------

@dataclass
class AutopilotSettings:
    """The modes' settings (``autopilot:`` section of vehicle.yaml), PARAM_SET-able as the PX4
    parameters of :data:`PX4_PARAMS` (their PX4 meanings; REAL32 on the wire like every parameter)."""
    takeoff_alt_m: float           # MIS_TAKEOFF_ALT: takeoff height above home
    cruise_speed_mps: float        # MPC_XY_CRUISE: horizontal speed of HOLD's goto, RTL and MISSION
    climb_speed_mps: float         # MPC_Z_V_AUTO_UP: climb speed of the auto modes
    descent_speed_mps: float       # MPC_Z_V_AUTO_DN: descent speed of the auto modes
    takeoff_speed_mps: float       # MPC_TKO_SPEED: climb speed of TAKEOFF
    land_speed_mps: float          # MPC_LAND_SPEED: descent speed of the last MPC_LAND_ALT2 of a landing
    land_slow_alt_m: float         # MPC_LAND_ALT2: below this height a landing descends at MPC_LAND_SPEED
    rtl_return_alt_m: float        # RTL_RETURN_ALT: RTL climbs to this height above home (if lower)
    acceptance_radius_m: float     # NAV_ACC_RAD: a waypoint is reached this close horizontally ...
    alt_acceptance_m: float        # NAV_MC_ALT_RAD: ... and this close in height
    offboard_loss_s: float         # COM_OF_LOSS_T: no standard setpoint this long in OFFBOARD: failsafe
    offboard_loss_action: Literal["hold", "land"]   # COM_OBL_RC_ACT: 5 Hold, 4 Land
    disarm_land_s: float           # COM_DISARM_LAND: disarm this long after a landing (< 0: never)

    def validate(self, where: str) -> None:
        for name, lo, hi in _RANGES:
            v = getattr(self, name)
            require(lo <= v <= hi, f"{where}.{name}", f"must be in [{lo:g}, {hi:g}], got {v}")
        require(self.offboard_loss_action in ("hold", "land"), f"{where}.offboard_loss_action",
                f"must be 'hold' or 'land', got {self.offboard_loss_action!r}")


# (field, min, max): the speeds stay within the vehicle's own limits and, downward, below any
# sane crash speed; the PX4 ranges where PX4 gives one
_RANGES = (("takeoff_alt_m", 0.5, 100.0), ("cruise_speed_mps", 0.5, 12.0), ("climb_speed_mps", 0.5, 3.0),
           ("descent_speed_mps", 0.3, 1.9), ("takeoff_speed_mps", 0.3, 3.0), ("land_speed_mps", 0.2, 1.5),
           ("land_slow_alt_m", 0.0, 122.0), ("rtl_return_alt_m", 0.0, 150.0),
           ("acceptance_radius_m", 0.05, 200.0), ("alt_acceptance_m", 0.05, 10.0),
           ("offboard_loss_s", 0.0, 60.0), ("disarm_land_s", -1.0, 20.0))
SPEED_RANGES = _RANGE = {name: (lo, hi) for name, lo, hi in _RANGES}   # the settable ranges (modes clamp speeds to them)

# PX4 name -> field; COM_OBL_RC_ACT is coded as PX4 codes it (5 Hold, 4 Land; PX4's others are
# modes this vehicle lacks)
PX4_PARAMS = (("MIS_TAKEOFF_ALT", "takeoff_alt_m"), ("MPC_XY_CRUISE", "cruise_speed_mps"),
              ("MPC_Z_V_AUTO_UP", "climb_speed_mps"), ("MPC_Z_V_AUTO_DN", "descent_speed_mps"),
              ("MPC_TKO_SPEED", "takeoff_speed_mps"), ("MPC_LAND_SPEED", "land_speed_mps"),
              ("MPC_LAND_ALT2", "land_slow_alt_m"), ("RTL_RETURN_ALT", "rtl_return_alt_m"),
              ("NAV_ACC_RAD", "acceptance_radius_m"), ("NAV_MC_ALT_RAD", "alt_acceptance_m"),
              ("COM_OF_LOSS_T", "offboard_loss_s"), ("COM_OBL_RC_ACT", "offboard_loss_action"),
              ("COM_DISARM_LAND", "disarm_land_s"))
_OBL_CODES = {"hold": 5.0, "land": 4.0}


def param_value(settings: AutopilotSettings, field: str) -> float:
    """The PARAM_VALUE of ``field``."""
    v = getattr(settings, field)
    return _OBL_CODES[v] if field == "offboard_loss_action" else float(v)


def set_param(settings: AutopilotSettings, name: str, field: str, value: float) -> str | None:
    """PARAM_SET ``name`` = ``value``: None when applied, else why not (unchanged)."""
    if field == "offboard_loss_action":
        for action, code in _OBL_CODES.items():
            if value == code:
                settings.offboard_loss_action = action
                return None
        return f"{name} must be 5 (Hold) or 4 (Land)"
    lo, hi = _RANGE[field]
    if not lo <= value <= hi:
        return f"{name} must be in [{lo:g}, {hi:g}]"
    setattr(settings, field, float(value))
    return None


def load_autopilot_settings(user: dict | None = None, overrides: dict | None = None) -> AutopilotSettings:
    """Shipped vehicle.yaml's ``autopilot:`` section, then the user file's, then ``overrides``."""
    return config.load(AutopilotSettings, "autopilot", "sitl", "vehicle.yaml", user, overrides)
