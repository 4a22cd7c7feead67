"""Per-peer telemetry stream schedule on the wall clock (DESIGN §3 "Streams").

Each peer has its own interval per streamed message: the defaults of sim.yaml, changed by
SET_MESSAGE_INTERVAL (-1 disables, 0 restores the default). No stream runs faster than 50 Hz of
wall clock, whatever the speed-up; HEARTBEAT always runs at 1 Hz. Messages with the same
interval fall due together, so the endpoint can send one tick of a peer as one datagram.
"""
from __future__ import annotations

from sitl.settings import MAX_STREAM_RATE_HZ

MIN_INTERVAL_US = int(round(1e6 / MAX_STREAM_RATE_HZ))     # 20 ms
HEARTBEAT_INTERVAL_US = 1_000_000
FAST = ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
        "POSITION_TARGET_LOCAL_NED", "ACTUATOR_CONTROL_TARGET")
SLOW = ("SYS_STATUS", "HOME_POSITION", "EXTENDED_SYS_STATE", "SYSTEM_TIME")
AUTOPILOT_SLOW = ("MISSION_CURRENT",)     # --identity px4 also streams these at the status rate (as PX4)
DISABLED = -1


class StreamDefaults:
    """Default interval (µs) of each streamed message (``autopilot``: the px4 identity's streams too)."""

    def __init__(self, stream_rate_hz: float, status_rate_hz: float, autopilot: bool = False):
        fast = max(MIN_INTERVAL_US, int(round(1e6 / stream_rate_hz)))
        slow = max(MIN_INTERVAL_US, int(round(1e6 / status_rate_hz)))
        slow_names = SLOW + (AUTOPILOT_SLOW if autopilot else ())
        self.interval_us = {"HEARTBEAT": HEARTBEAT_INTERVAL_US, **{n: fast for n in FAST},
                            **{n: slow for n in slow_names}}


class Streams:
    """One peer's schedule: interval and next due time (monotonic seconds) per message."""

    __slots__ = ("_defaults", "interval_us", "_due", "next_due")

    def __init__(self, defaults: StreamDefaults, now: float):
        self._defaults = defaults
        self.interval_us = dict(defaults.interval_us)
        self._due = {name: now for name in self.interval_us}       # everything goes out at once
        self.next_due = now

    def set_interval(self, name: str, interval_us: int, now: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics; False if ``name`` is not streamed or may not change."""
        if name not in self.interval_us or name == "HEARTBEAT" or interval_us < -1:
            return False
        if interval_us == -1:
            self.interval_us[name] = DISABLED
        elif interval_us == 0:
            self.interval_us[name] = self._defaults.interval_us[name]
        else:
            self.interval_us[name] = max(MIN_INTERVAL_US, interval_us)
        self._due[name] = now
        self.next_due = min(self.next_due, now)
        return True

    def interval(self, name: str) -> int | None:
        """Current interval (µs; -1 disabled), or None if ``name`` is not streamed."""
        return self.interval_us.get(name)

    def due(self, now: float) -> list[str]:
        """Names due at ``now``; each is rescheduled one interval on (never bunching after a stall)."""
        if now < self.next_due:
            return []
        out = []
        nxt = now + 1.0
        for name, t in self._due.items():
            iv = self.interval_us[name]
            if iv == DISABLED:
                continue
            if t <= now:
                out.append(name)
                t += iv / 1e6
                if t <= now:                 # fell behind (stall, flood): restart from now
                    t = now + iv / 1e6
                self._due[name] = t
            nxt = min(nxt, t)
        self.next_due = nxt
        return out
