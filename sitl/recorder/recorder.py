"""MCAP flight recorder (DESIGN §4): every step of every flight, crash-safe, Foxglove-ready.

One file per ``sitl-run`` (or one per part with rotation), flights delimited by ``/flight`` events.
Time stamps: the caller gives integer sim microseconds ``t_us``; every message gets ``log_time =
publish_time = wall_start_ns + 1000 * t_us`` (and the same instant in the ``timestamp`` field of the
Foxglove messages), so files of one run line up in Foxglove and sort in time.

Topics
------
=================  =====================================  ============================================
topic              encoding / schema                      rate
=================  =====================================  ============================================
/vehicle/state     json, jsonschema ``quadsitl.VehicleState``  every control step
/mavlink/in        ``mavlink`` raw wire bytes, schema      one message per received datagram
/mavlink/out         ``mavlink.v2.<dialect>`` (no data)     one message per sent datagram
/flight            json ``quadsitl.FlightEvent``           start / target / end events
/tf                json ``foxglove.FrameTransform``        ≤ 50 Hz of sim time, map → base_link (*)
/vehicle/pose      json ``foxglove.PoseInFrame``           ≤ 50 Hz of sim time, frame map (*)
/vehicle/path      json ``foxglove.PosesInFrame``          2 Hz: the flight's trail, 5 Hz points, ≤ 600 (*)
/scene             json ``foxglove.SceneUpdate``           on change and every 1 s of sim time (*)
/vehicle/gps       json ``foxglove.LocationFix``           5 Hz of sim time (needs ``origin``) (*)
/log               json ``foxglove.Log``                   events
=================  =====================================  ============================================

(*) The display topics, :mod:`sitl.recorder.display` (also bounded by the wall clock with
``viz_wall_hz``); /vehicle/state and /mavlink/* stay complete: every step, every datagram.
Channels: :mod:`sitl.recorder.channels`; files, crash safety and rotation: :mod:`sitl.recorder.parts`.

A write error (disk full, file-size limit, I/O error) stops the recording: the recorder logs the
reason, sets :attr:`Recorder.failed`, drops further data and never raises into the vehicle's loop;
what was written before stays recoverable.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import time
from pathlib import Path
from typing import Any, Iterable

from sitl.recorder.channels import Channels
from sitl.recorder.display import Display, stamp
from sitl.recorder.mcap_writer import WRITERS
from sitl.recorder.parts import Parts, RecorderError, flatten_config, make_run_name, run_metadata
from sitl.schemas import LOG_LEVELS, dumps as _dumps

__all__ = ["Recorder", "RecorderError", "make_run_name"]

log = logging.getLogger(__name__)


class Recorder:
    """Flight recorder of one ``sitl-run`` (see the module docstring for topics and guarantees).

    ``config`` is the full configuration (sections → values; dataclasses are fine); it is stored
    as the ``config`` metadata record, one JSON string per section. ``origin`` is the geodetic
    origin (lat [deg], lon [deg], alt [m]) of the NED frame: without it there is no /vehicle/gps.
    ``run_info`` adds entries to the ``run`` metadata record (e.g. lockstep, speed-up, port).
    The drawing of the drone uses ``config["vehicle"]["arm_length_m"]`` when present.
    ``viz_wall_hz`` bounds the display topics by the wall clock too (module docstring, (*)); ``clock``
    is that wall clock (s, monotonic; also of the periodic flush and the rotation), for tests.
    ``sink`` (:mod:`sitl.live`) takes the file's place: ``log_dir`` and ``run_name`` are unused,
    every message goes to ``sink.add(channel_id, log_time, data)``; :meth:`close` is the file's.

    Every method is cheap, never raises on I/O errors (see :attr:`failed`) and does nothing after
    :meth:`close`. Not thread-safe: call it from the vehicle loop's thread.
    """

    def __init__(self, log_dir: str | Path, run_name: str, config: dict, wall_start_ns: int,
                 flush_period_s: float = 1.0, *, origin: tuple[float, float, float] | None = None,
                 instance: int = 0, run_info: dict | None = None, target_radius_m: float = 0.5,
                 mavlink_dialect: str = "common", chunk_size: int = 512 * 1024,
                 pose_rate_hz: float = 50.0, path_rate_hz: float = 2.0, path_sample_hz: float = 5.0,
                 path_max_poses: int = 600, gps_rate_hz: float = 5.0, scene_period_s: float = 1.0,
                 rotate_mb: float | None = None, rotate_minutes: float | None = None, writer: str = "lean",
                 viz_wall_hz: float | None = None, clock=time.monotonic, sink=None):
        if writer not in WRITERS:
            raise ValueError(f"writer: must be one of {sorted(WRITERS)}, got {writer!r}")
        self._t0 = int(wall_start_ns)
        self._clock = clock                      # wall clock (s, monotonic): flushes, rotation, viz_wall_hz
        self._dialect = mavlink_dialect
        self._origin = origin
        self._display = Display(
            origin=origin, target_radius_m=target_radius_m,
            arm_length_m=float(_section(config, "vehicle").get("arm_length_m", 0.25)), pose_rate_hz=pose_rate_hz,
            path_rate_hz=path_rate_hz, path_sample_hz=path_sample_hz, path_max_poses=path_max_poses,
            gps_rate_hz=gps_rate_hz, scene_period_s=scene_period_s, viz_wall_hz=viz_wall_hz, clock=clock)
        self._flight = 0
        self._flight_open = False
        self._flight_t_us = 0
        self._flight_start: dict | None = None    # the open flight's start event (repeated in the next file)
        self._t_us = 0                           # latest sim time seen [µs]
        self._record: dict = {}                  # /vehicle/state's fields, refilled every step (VehicleState)
        self._target: tuple[float, float, float] | None = None
        self._distance = math.nan
        self._min_distance = math.inf

        self.failed = False
        self.failure: str | None = None          # why recording stopped (None while fine)
        self._live = False                       # False once closed or failed: every method returns at once
        self._closed = False
        self._parts: Parts | None = None
        if sink is not None:        # sitl.live: the same messages to a live server instead of a file
            self._attach(sink)
            self._live = True
            return
        self._parts = Parts(log_dir, run_name, WRITERS[writer], chunk_size, flatten_config(config),
                            run_metadata(self._t0, instance, origin, run_info), float(flush_period_s), clock,
                            rotate_mb, rotate_minutes)
        self._parts.open(self._attach)
        self._live = True

    def _attach(self, w) -> None:
        """Write through ``w`` (a new file part's writer, or the live sink): its channels, registered."""
        self._w = w
        self._ch = Channels(w, self._origin, self._dialect)
        self._display.attach(self._ch)

    # the run's files (sitl.recorder.parts)
    run_name = property(lambda self: self._parts.run_name, doc="The run's name: its first file's, without .mcap.")
    log_dir = property(lambda self: self._parts.log_dir, doc="The directory of the run's files.")
    part = property(lambda self: self._parts.part, doc="The open part's number (1, 2, … with rotation).")
    files = property(lambda self: self._parts.files, doc="The finished files of this run, in order.")
    path = property(lambda self: self._parts.path,
                    doc="Where the open part is (NAME.mcap.part); NAME.mcap once finished.")
    final_path = property(lambda self: self._parts.final_path, doc="The open part's name once finished.")

    def rotate(self) -> None:
        """Finish this file and go on in the next part (also called by :meth:`poll` when due).

        An open flight is split: this file gets a /flight ``split`` event naming the next file, the
        next one a ``start`` event of the same flight with ``continued`` true, naming this one.
        """
        if not self._live:
            return
        parts = self._parts
        t = self._t0 + self._t_us * 1000
        this_file = parts.final_path.name
        next_file = parts.next_file()
        try:
            if self._flight_open:
                self._w.add(self._ch.flight, t, _dumps({"event": "split", "flight": self._flight,
                                                        "t_s": self._t_us / 1e6, "next_file": next_file}))
            parts.finish(next_file)
        except OSError as e:
            self._fail(e)
            return
        parts.part += 1
        try:
            parts.open(self._attach, previous=this_file)
        except RecorderError as e:
            self._fail(e)
            return
        if self._flight_open:
            try:
                self._w.add(self._ch.flight, t, _dumps({**self._flight_start, "target_ned": self._target,
                                                        "continued": True, "continued_at_s": self._t_us / 1e6,
                                                        "previous_file": this_file}))
                self._display.scene(self._t_us, t)
            except OSError as e:
                self._fail(e)

    def _fail(self, exc: BaseException) -> None:
        """Stop recording after a write error; the file written so far stays recoverable."""
        self._live = False
        self.failed = True
        self.failure = f"recording to {self.path} stopped: {getattr(exc, 'strerror', None) or exc}"
        log.error("%s", self.failure)
        self._w = None
        self._parts.abandon()

    # -- per step --------------------------------------------------------------------------

    def state(self, t_us: int, state) -> None:
        """One control step: /vehicle/state, then the decimated display topics.

        ``state``: the flat dict of ``VehicleState.to_dict()``, or the VehicleState itself (the
        endpoint's hot path: its fields are filled into one dict the recorder keeps, not a new one).
        """
        if not self._live:
            return
        self._t_us = t_us
        t = self._t0 + t_us * 1000
        if type(state) is dict:
            x, y, z = state["x"], state["y"], state["z"]
            record = {**state}
        else:
            x, y, z = state.x, state.y, state.z
            record = state.to_dict(self._record)
        if self._target is not None:
            tx, ty, tz = self._target
            d = math.sqrt((x - tx) ** 2 + (y - ty) ** 2 + (z - tz) ** 2)
            self._distance = d
            if d < self._min_distance:
                self._min_distance = d
        record["distance_to_target_m"] = self._distance
        record["flight"] = self._flight
        try:
            self._w.add(self._ch.state, t, _dumps(record))
            display = self._display
            if t_us >= display.next_pose_us:
                display.step(t_us, t, x, y, z, record["theta"], record["phi"], record["psi"])
        except OSError as e:
            self._fail(e)

    def mavlink_in(self, t_us: int, datagram: bytes, peer: Any = None) -> None:
        """One received datagram, as wire bytes; ``peer`` (optional) is the sender."""
        if not self._live:
            return
        try:
            ch = self._ch
            self._w.add(ch.mav_in.get(peer) or ch.mavlink("in", peer), self._t0 + t_us * 1000, datagram)
        except OSError as e:
            self._fail(e)

    def mavlink_out(self, t_us: int, datagram: bytes, peer: Any) -> None:
        """One sent datagram, as wire bytes; ``peer`` is "host:port" or a (host, port) tuple."""
        if not self._live:
            return
        try:
            ch = self._ch
            self._w.add(ch.mav_out.get(peer) or ch.mavlink("out", peer), self._t0 + t_us * 1000, datagram)
        except OSError as e:
            self._fail(e)

    # -- events ----------------------------------------------------------------------------

    def flight_start(self, t_us: int, flight: int, start_ned: Iterable[float], yaw: float,
                     target_ned: Iterable[float], velocity_ned: Iterable[float] = (0.0, 0.0, 0.0),
                     phi: float = 0.0, theta: float = 0.0, rates_frd: Iterable[float] = (0.0, 0.0, 0.0)) -> None:
        """A new flight (reset/teleport): /flight start event, the drone jumps there, a new trail.

        The start's motion (DESIGN "Reset in motion"): ``velocity_ned`` m/s NED, roll ``phi`` and
        pitch ``theta`` rad, body rates ``rates_frd`` (P, Q, R) rad/s; at rest and level by default.
        """
        if not self._live:
            return
        if self._flight_open:
            self.flight_end(t_us, self._flight, "reset", self._distance, self._min_distance, False)
            if not self._live:
                return
        start_ned, target_ned = _vec3(start_ned), _vec3(target_ned)
        self._flight, self._flight_open, self._flight_t_us = int(flight), True, t_us
        self._t_us = max(self._t_us, t_us)
        self._target = target_ned
        self._distance = math.dist(start_ned, target_ned)
        self._min_distance = self._distance
        t = self._t0 + t_us * 1000
        try:
            self._flight_start = {
                "event": "start", "flight": self._flight, "t_s": t_us / 1e6, "start_ned": start_ned,
                "yaw_rad": yaw, "target_ned": target_ned, "velocity_ned": _vec3(velocity_ned),
                "roll_rad": float(phi), "pitch_rad": float(theta), "rates_frd": _vec3(rates_frd)}
            self._w.add(self._ch.flight, t, _dumps(self._flight_start))
            self._display.start(t_us, t, self._flight, start_ned, theta, phi, yaw, target_ned)
        except OSError as e:
            self._fail(e)

    def target(self, t_us: int, target_ned: Iterable[float]) -> None:
        """The target moved: /flight target event and the target marker."""
        if not self._live:
            return
        self._target = _vec3(target_ned)
        t = self._t0 + t_us * 1000
        try:
            self._w.add(self._ch.flight, t, _dumps({"event": "target", "flight": self._flight, "t_s": t_us / 1e6,
                                                    "target_ned": self._target}))
            self._display.retarget(t_us, t, self._target)
        except OSError as e:
            self._fail(e)

    def flight_end(self, t_us: int, flight: int, reason: str, final_distance_m: float, min_distance_m: float,
                   reached: bool) -> None:
        """The flight ended (success, crash, time limit, …): /flight end event with its outcome."""
        if not self._live:
            return
        duration = (t_us - self._flight_t_us) / 1e6 if int(flight) == self._flight else None
        if int(flight) == self._flight:
            self._flight_open = False
        try:
            self._w.add(self._ch.flight, self._t0 + t_us * 1000, _dumps({
                "event": "end", "flight": int(flight), "t_s": t_us / 1e6, "reason": str(reason),
                "duration_s": duration, "final_distance_m": final_distance_m, "min_distance_m": min_distance_m,
                "reached": bool(reached)}))
        except OSError as e:
            self._fail(e)

    def mode(self, t_us: int, flight: int, mode: str, reason: str) -> None:
        """The flight mode changed (--identity px4): /flight mode event (PX4's name, e.g. AUTO.LOITER)."""
        if not self._live:
            return
        try:
            self._w.add(self._ch.flight, self._t0 + t_us * 1000, _dumps({
                "event": "mode", "flight": int(flight), "t_s": t_us / 1e6, "mode": str(mode), "reason": str(reason)}))
        except OSError as e:
            self._fail(e)

    def log(self, t_us: int, level: str | int, text: str) -> None:
        """A foxglove.Log line; ``level`` is debug/info/warning/error/fatal or its Foxglove number 1–5."""
        if not self._live:
            return
        if isinstance(level, str):
            level = LOG_LEVELS[level.lower()]
        t = self._t0 + t_us * 1000
        try:
            self._w.add(self._ch.log, t, _dumps({"timestamp": stamp(t), "level": int(level), "message": str(text),
                                                 "name": "sitl", "file": "", "line": 0}))
        except OSError as e:
            self._fail(e)

    # -- housekeeping ----------------------------------------------------------------------

    def poll(self) -> None:
        """Call from the loop: rotates when due, else closes the open chunk and flushes it every
        ``flush_period_s`` of wall clock."""
        if not self._live:
            return
        now = self._clock()
        if self._parts.rotation_due(now):
            self.rotate()
            return
        if self._parts.flush_due(now):
            try:
                self._w.flush()
            except OSError as e:
                self._fail(e)

    def close(self) -> Path:
        """Finish the file and rename it to NAME.mcap; idempotent, never raises (safe in ``finally``).

        An open flight gets an end event with reason "shutdown". Returns the file's path: the
        finished ``.mcap``, or the ``.part`` left behind when recording failed (recoverable).
        """
        if self._closed:
            return self.path
        self._closed = True
        if not self._live:
            return self.path
        if self._flight_open:
            self.flight_end(self._t_us, self._flight, "shutdown", self._distance, self._min_distance, False)
        if not self._live:
            return self.path
        self._live = False
        try:
            self._parts.finish(None)
        except OSError as e:
            self._fail(e)
        return self.path

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _vec3(v: Iterable[float]) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in v)
    return x, y, z


def _section(config: Any, name: str) -> dict:
    section = config.get(name, {}) if isinstance(config, dict) else getattr(config, name, {})
    if dataclasses.is_dataclass(section):
        section = dataclasses.asdict(section)
    return section if isinstance(section, dict) else {}
