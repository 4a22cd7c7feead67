"""Sim settings (``sim:`` section of sim.yaml): physics numerics plus the endpoint's keys.

:class:`SimSettings` is the validated, frozen configuration read at start-up;
:class:`LiveSettings` holds the few values that MAVLink PARAM_SET may change while running
(sitl/params.py), read by the endpoint on every use.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

from sitl import config
from sitl.config import require
from sitl.vehicle import PhysicsSettings

MAX_STREAM_RATE_HZ = 50.0       # DESIGN §3: streams never exceed 50 Hz of wall clock per peer
MAX_SPEEDUP = 1000.0


@dataclass(frozen=True)
class SimSettings:
    """Sim and endpoint settings; see sim.yaml for the meaning and unit of each key."""
    physics: PhysicsSettings
    lockstep: bool
    speedup: float
    coefficient_mode: bool
    failsafe_timeout_s: float
    failsafe_action: Literal["hover", "t_min"]
    target_ned_m: tuple[float, float, float]
    target_radius_m: float
    reset_range_m: float
    reset_rate_max_rad_s: float
    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float
    stream_rate_hz: float
    status_rate_hz: float
    peer_timeout_s: float
    max_peers: int
    batch_datagrams: bool
    log_rotate_mb: float | None
    log_rotate_minutes: float | None
    log_writer: Literal["lean", "mcap"]
    log_viz_wall_hz: float | None

    @property
    def origin(self) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m AMSL) of the NED origin."""
        return (self.origin_lat_deg, self.origin_lon_deg, self.origin_alt_m)

    def validate(self, where: str) -> None:
        require(0 < self.speedup <= MAX_SPEEDUP, f"{where}.speedup", f"must be in (0, {MAX_SPEEDUP:g}], got {self.speedup}")
        require(self.failsafe_timeout_s > 0, f"{where}.failsafe_timeout_s", f"must be > 0, got {self.failsafe_timeout_s}")
        require(self.target_radius_m > 0, f"{where}.target_radius_m", f"must be > 0, got {self.target_radius_m}")
        require(self.reset_range_m > 0, f"{where}.reset_range_m", f"must be > 0, got {self.reset_range_m}")
        require(self.reset_rate_max_rad_s >= 0 and math.isfinite(self.reset_rate_max_rad_s),
                f"{where}.reset_rate_max_rad_s", f"must be finite and >= 0, got {self.reset_rate_max_rad_s}")
        problem = ned_out_of_range(self.target_ned_m, self.reset_range_m)
        require(problem is None, f"{where}.target_ned_m", problem or "")
        require(-90 < self.origin_lat_deg < 90 and self.origin_lat_deg != 0, f"{where}.origin_lat_deg",
                f"must be in (-90, 90) and non-zero (QGroundControl ignores 0,0), got {self.origin_lat_deg}")
        require(-180 <= self.origin_lon_deg <= 180 and self.origin_lon_deg != 0, f"{where}.origin_lon_deg",
                f"must be in [-180, 180] and non-zero, got {self.origin_lon_deg}")
        for name in ("stream_rate_hz", "status_rate_hz"):
            rate = getattr(self, name)
            require(0 < rate <= MAX_STREAM_RATE_HZ, f"{where}.{name}",
                    f"must be in (0, {MAX_STREAM_RATE_HZ:g}] Hz, got {rate}")
        require(self.peer_timeout_s > 0, f"{where}.peer_timeout_s", f"must be > 0, got {self.peer_timeout_s}")
        for name in ("log_rotate_mb", "log_rotate_minutes"):
            value = getattr(self, name)
            require(value is None or (math.isfinite(value) and value > 0), f"{where}.{name}",
                    f"must be > 0 (or null: never rotate), got {value}")
        require(self.log_viz_wall_hz is None or (math.isfinite(self.log_viz_wall_hz) and self.log_viz_wall_hz > 0),
                f"{where}.log_viz_wall_hz", f"must be > 0 (or null: sim-time rates only), got {self.log_viz_wall_hz}")
        require(self.log_writer in ("lean", "mcap"), f"{where}.log_writer",
                f"must be 'lean' or 'mcap', got {self.log_writer!r}")
        require(self.max_peers >= 1, f"{where}.max_peers", f"must be >= 1, got {self.max_peers}")
        require(self.physics.control_period_ms >= 1, f"{where}.physics.control_period_ms",
                "must be a whole number of milliseconds >= 1 (lockstep stamps are ms)")


def ned_out_of_range(ned: tuple[float, float, float], range_m: float) -> str | None:
    """Why NED point ``ned`` (m) is not a valid start or target, or None if it is.

    Valid: finite, on or above the ground (D <= 0), |N|, |E| and height -D at most ``range_m``.
    """
    if not all(math.isfinite(v) for v in ned):
        return "must be finite"
    if ned[2] > 0:
        return f"D = {ned[2]:g} m is below the ground"
    if max(abs(ned[0]), abs(ned[1]), -ned[2]) > range_m:
        return f"beyond the reset range ({range_m:g} m)"
    return None


def load_sim_settings(user: dict | None = None, overrides: dict | None = None) -> SimSettings:
    """Shipped sim.yaml, then the user file's ``sim:`` section, then ``overrides`` (None values skipped).

    The nested ``physics:`` mapping is merged key by key, so a user file may set one physics key.
    """
    if user and isinstance(user.get("sim"), dict) and isinstance(user["sim"].get("physics"), dict):
        shipped = config.shipped_yaml("sitl", "sim.yaml")["sim"]
        user = {**user, "sim": {**user["sim"], "physics": {**shipped["physics"], **user["sim"]["physics"]}}}
    return config.load(SimSettings, "sim", "sitl", "sim.yaml", user, overrides)


@dataclass
class LiveSettings:
    """Settings that PARAM_SET may change at run time (SIM_SPEEDUP, SIM_COEF_MODE, SIM_FS_*, SIM_TGT_RADIUS)."""
    speedup: float
    coefficient_mode: bool
    failsafe_timeout_s: float
    failsafe_action: Literal["hover", "t_min"]
    target_radius_m: float

    @classmethod
    def from_settings(cls, sim: SimSettings) -> "LiveSettings":
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{n: getattr(sim, n) for n in names})
