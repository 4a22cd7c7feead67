"""MCAP flight recorder (DESIGN §4): every step of every flight, crash-safe, Foxglove-ready.

One file per ``sitl-run``, flights delimited by ``/flight`` events. Time stamps: the caller
gives integer sim microseconds ``t_us``; every message gets ``log_time = publish_time =
wall_start_ns + 1000 * t_us`` (and the same instant in the ``timestamp`` field of the Foxglove
messages, which is what the 3D panel uses), so files of one run line up in Foxglove and sort
in time.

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

(*) With ``viz_wall_hz`` (sitl-run in lockstep: ``sim.log_viz_wall_hz``, 50 Hz), these display
topics go out at most that often per second of *wall clock* too: a lockstep run steps thousands
of times a second, and at 50 Hz of sim time they were a third of the recording's cost per step
while no one watches them at that pace. The trail keeps its points at 5 Hz of sim time, flight
starts and target moves are drawn at once, and /vehicle/state and /mavlink/* stay complete: every
step, every datagram. ``None`` (the default; real time) keeps the sim-time rates alone.

Foxglove frames are ENU (``map``) and FLU (``base_link``), converted from NED/FRD by
:mod:`sitl.frames`. The MAVLink topics have one channel per (direction, peer): the peer
(``host:port``) is in the channel metadata, so ``/mavlink/out`` keeps who got each datagram
without a per-message envelope around the wire bytes.

Encoding of the Foxglove topics: JSON
-------------------------------------
Foxglove decodes JSON messages of its well-known types by schema *name* (``foxglove.<Type>``,
schema encoding ``jsonschema``; docs.foxglove.dev/docs/sdk/schemas: "JSON | foxglove.FrameTransform
... You must use the schema names specified above"), with times as ``{"sec", "nsec"}``. JSON needs
no extra dependency (protobuf would need foxglove-schemas-protobuf + mcap-protobuf-support),
orjson encodes a message in about 1 µs, zstd shrinks the text ~10×, and the files stay readable
with nothing but ``mcap`` + ``json``. The jsonschemas here are written for the fields we emit.
Non-finite floats are written as ``null`` (orjson), never as invalid JSON.

Crash safety
------------
Written as ``NAME.mcap.part``, renamed to ``NAME.mcap`` by :meth:`Recorder.close`. Schemas,
channels and the ``config``/``run`` metadata are written before the first message and flushed
at once; zstd chunks of ``chunk_size`` (512 KiB) are closed by size and by :meth:`Recorder.poll`
every ``flush_period_s`` of wall clock, so a killed process loses at most that much. A
truncated file is read by :mod:`sitl.logfile` and repaired by :func:`sitl.logfile.recover`.
A write error (disk full, file-size limit, I/O error) stops the recording: the recorder logs
the reason, sets :attr:`Recorder.failed`, drops further data and never raises into the vehicle's
loop; what was written before stays recoverable.
"""
from __future__ import annotations

import collections
import dataclasses
import datetime
import logging
import math
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any, Iterable

import mcap
import orjson
import pymavlink
import zstandard

from sitl import __version__, frames
from sitl.recorder.mcap_writer import WRITERS
from sitl.schemas import FLIGHT_SCHEMA, FOXGLOVE_SCHEMAS, LOG_LEVELS, STATE_SCHEMA, dumps as _dumps

log = logging.getLogger(__name__)

LIBRARY = f"quadsitl-recorder/{__version__}"
MAP_FRAME, BODY_FRAME = "map", "base_link"


def library_versions() -> dict[str, str]:
    """The versions of the libraries a recording is written and read with (its metadata), from the
    modules themselves: they are loaded already, and importlib.metadata would add ~40 ms to every
    vehicle's start."""
    return {"mcap": mcap.__version__, "orjson": orjson.__version__, "pymavlink": pymavlink.__version__,
            "zstandard": zstandard.__version__}


class RecorderError(RuntimeError):
    """The recording cannot start (log directory missing, unwritable, full); names the path."""


def make_run_name(instance: int, wall_start_ns: int, log_dir: str | Path | None = None) -> str:
    """``sitl-YYYYMMDD-HHMMSS-i<instance>`` (UTC, so names sort by time across DST changes).

    With ``log_dir``, a name already taken there (``.mcap`` or ``.mcap.part``, e.g. a second
    start within the same second) gets ``_2``, ``_3``, … which sorts after the first.
    """
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(wall_start_ns // 1_000_000_000))
    base = name = f"sitl-{stamp}-i{instance}"
    if log_dir is not None:
        n = 1
        while any((Path(log_dir) / f"{name}{ext}").exists() for ext in (".mcap", ".mcap.part")):
            n += 1
            name = f"{base}_{n}"
    return name


# ---------------------------------------------------------------------------------------------
# The recorder

def _stamp(t_ns: int) -> dict:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict:
    return {"r": r, "g": g, "b": b, "a": a}


_HALF_PI = 0.5 * math.pi
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def _at(x: float, y: float, z: float) -> dict:
    """The ``pose`` field of a scene primitive at (x, y, z), axes of its frame."""
    return {"pose": {"position": {"x": x, "y": y, "z": z}, "orientation": _IDENTITY}}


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
        self._flush_period_s = float(flush_period_s)
        self._dialect = mavlink_dialect
        self._origin = origin
        self._target_radius_m = target_radius_m
        self._pose_period_us = round(1e6 / pose_rate_hz)
        self._path_period_us = round(1e6 / path_rate_hz)
        self._path_sample_us = round(1e6 / path_sample_hz)
        self._gps_period_us = round(1e6 / gps_rate_hz)
        self._scene_period_us = round(1e6 * scene_period_s)
        self._next_pose_us = self._next_path_us = self._next_sample_us = self._next_gps_us = 0
        self._next_scene_us = 0
        if viz_wall_hz is not None and not viz_wall_hz > 0:
            raise ValueError(f"viz_wall_hz: must be > 0 (or None: sim-time rates only), got {viz_wall_hz}")
        self._viz_wall_period_s = None if viz_wall_hz is None else 1.0 / viz_wall_hz
        self._next_viz_wall = 0.0                # clock() from which the display topics may go again
        self._trail: collections.deque = collections.deque(maxlen=path_max_poses)
        self._flight = 0
        self._flight_open = False
        self._flight_t_us = 0
        self._flight_start: dict | None = None    # the open flight's start event (repeated in the next file)
        self._t_us = 0                           # latest sim time seen [µs]
        self._record: dict = {}                  # /vehicle/state's fields, refilled every step (VehicleState)
        self._target: tuple[float, float, float] | None = None
        self._distance = math.nan
        self._min_distance = math.inf
        self._arm_length_m = float(_section(config, "vehicle").get("arm_length_m", 0.25))
        self._config = _flatten_config(config)
        self._run_meta = self._run_metadata(instance, run_info)
        self._chunk_size = chunk_size
        self._writer = WRITERS[writer]
        # rotation: a new file every rotate_mb MB or rotate_minutes of wall clock (None: never)
        self._rotate_bytes = None if rotate_mb is None else int(rotate_mb * 1e6)
        self._rotate_s = None if rotate_minutes is None else rotate_minutes * 60.0
        for name, value in (("rotate_mb", rotate_mb), ("rotate_minutes", rotate_minutes)):
            if value is not None and not value > 0:
                raise ValueError(f"{name}: must be > 0 (or None: never rotate), got {value}")

        self.failed = False
        self.failure: str | None = None          # why recording stopped (None while fine)
        self._live = False                       # False once closed or failed: every method returns at once
        self._closed = False
        if sink is not None:        # sitl.live: the same messages to a live server instead of a file
            self._w = sink
            self._register_channels()
            self._live = True
            return

        self.run_name = run_name
        self.log_dir = Path(log_dir)
        self.part = 1
        self.files: list[Path] = []              # finished files of this run, in order
        try:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise RecorderError(f"cannot record to {self.log_dir}: {e.strerror or e}") from None
        self._open_file(previous=None)
        self._live = True

    @staticmethod
    def part_name(run_name: str, part: int) -> str:
        """File name (without ``.mcap``) of part ``part`` of a run: NAME, NAME.p0002, NAME.p0003, …

        Sorts in order after NAME and before the next run's NAME_2 (``.`` < ``_``).
        """
        return run_name if part == 1 else f"{run_name}.p{part:04d}"

    def _open_file(self, previous: str | None) -> None:
        """Open part ``self.part`` as NAME.mcap.part: schemas, channels, config and run metadata, flushed."""
        name = self.part_name(self.run_name, self.part)
        self.path = self.log_dir / f"{name}.mcap.part"    # where the file is: NAME.mcap after close()
        self.final_path = self.log_dir / f"{name}.mcap"
        try:
            if self.final_path.exists():
                raise FileExistsError(f"{self.final_path} already exists")
            self._file = open(self.path, "xb")
        except OSError as e:
            raise RecorderError(f"cannot record to {self.path}: {e.strerror or e}") from None
        try:
            self._w = self._writer(self._file, self._chunk_size, LIBRARY)
            self._register_channels()
            self._w.add_metadata("config", self._config)
            run = {**self._run_meta, "run_name": self.run_name, "part": str(self.part)}
            if previous is not None:
                run["previous_file"] = previous
            self._w.add_metadata("run", run)
            self._w.flush()
        except OSError as e:
            try:
                self._file.close()
            except OSError:
                pass
            self.path.unlink(missing_ok=True)             # nothing in it worth recovering
            raise RecorderError(f"cannot record to {self.path}: {e.strerror or e}") from None
        self._last_flush = self._opened = self._clock()

    def _finish_file(self, next_file: str | None) -> None:
        """Finish the open file (summary, footer), fsync it and rename NAME.mcap.part to NAME.mcap."""
        if next_file is not None:
            self._w.add_metadata("continuation", {"next_file": next_file})
        self._w.finish()
        os.fsync(self._file.fileno())
        self._file.close()
        os.replace(self.path, self.final_path)
        self.path = self.final_path
        self.files.append(self.final_path)

    def rotate(self) -> None:
        """Finish this file and go on in the next part (also called by :meth:`poll` when due).

        An open flight is split: this file gets a /flight ``split`` event naming the next file, the
        next one a ``start`` event of the same flight with ``continued`` true, naming this one.
        """
        if not self._live:
            return
        t = self._t0 + self._t_us * 1000
        this_file = self.final_path.name
        next_file = f"{self.part_name(self.run_name, self.part + 1)}.mcap"
        try:
            if self._flight_open:
                self._w.add(self._ch_flight, t, _dumps({"event": "split", "flight": self._flight,
                                                        "t_s": self._t_us / 1e6, "next_file": next_file}))
            self._finish_file(next_file)
        except OSError as e:
            self._fail(e)
            return
        self.part += 1
        try:
            self._open_file(previous=this_file)
        except RecorderError as e:
            self._fail(e)
            return
        if self._flight_open:
            try:
                self._w.add(self._ch_flight, t, _dumps({**self._flight_start, "target_ned": self._target,
                                                        "continued": True, "continued_at_s": self._t_us / 1e6,
                                                        "previous_file": this_file}))
                self._scene(self._t_us, t)
            except OSError as e:
                self._fail(e)

    # -- set-up ----------------------------------------------------------------------------

    def _register_channels(self) -> None:
        w = self._w

        def json_channel(topic: str, schema: dict, metadata: dict | None = None) -> int:
            sid = w.register_schema(schema["title"], "jsonschema", orjson.dumps(schema))
            return w.register_channel(topic, "json", sid, metadata or {})

        fox = FOXGLOVE_SCHEMAS
        self._ch_state = json_channel("/vehicle/state", STATE_SCHEMA, {"frame": "NED/FRD", "units": "SI"})
        self._ch_flight = json_channel("/flight", FLIGHT_SCHEMA)
        self._ch_tf = json_channel("/tf", fox["foxglove.FrameTransform"])
        self._ch_pose = json_channel("/vehicle/pose", fox["foxglove.PoseInFrame"])
        self._ch_path = json_channel("/vehicle/path", fox["foxglove.PosesInFrame"])
        self._ch_scene = json_channel("/scene", fox["foxglove.SceneUpdate"])
        self._ch_log = json_channel("/log", fox["foxglove.Log"])
        self._ch_gps = json_channel("/vehicle/gps", fox["foxglove.LocationFix"]) if self._origin else 0
        # Raw MAVLink: no registry encoding exists; the schema names the dialect, its data is empty.
        self._mav_schema = w.register_schema(f"mavlink.v2.{self._dialect}", "", b"")
        self._mav_in: dict[Any, int] = {}                 # peer -> channel id
        self._mav_out: dict[Any, int] = {}

    def _run_metadata(self, instance: int, run_info: dict | None) -> dict[str, str]:
        start = datetime.datetime.fromtimestamp(self._t0 / 1e9, tz=datetime.timezone.utc)
        meta = {
            "program": "quadsitl", "version": __version__, "instance": str(instance),
            "command_line": shlex.join(sys.argv), "start_utc": start.isoformat(timespec="milliseconds"),
            "wall_start_ns": str(self._t0), "python": sys.version.split()[0], "pid": str(os.getpid()),
            "recorder": LIBRARY, "time": "log_time = wall_start_ns + sim time",
        }
        meta.update(library_versions())
        if self._origin is not None:
            meta["origin_lat_deg"], meta["origin_lon_deg"], meta["origin_alt_m"] = (repr(float(v)) for v in self._origin)
        for k, v in (run_info or {}).items():
            meta[str(k)] = v if isinstance(v, str) else _dumps(v).decode()
        return meta

    # -- failure handling ------------------------------------------------------------------

    def _fail(self, exc: BaseException) -> None:
        """Stop recording after a write error; the file written so far stays recoverable."""
        self._live = False
        self.failed = True
        self.failure = f"recording to {self.path} stopped: {getattr(exc, 'strerror', None) or exc}"
        log.error("%s", self.failure)
        self._w = None
        try:
            self._file.close()
        except OSError:
            pass                     # the unwritable buffer is lost; complete chunks are on disk

    # -- per step --------------------------------------------------------------------------

    def state(self, t_us: int, state) -> None:
        """One control step: /vehicle/state, then the decimated viz topics.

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
            self._w.add(self._ch_state, t, _dumps(record))
            if t_us < self._next_pose_us:
                return
            period = self._viz_wall_period_s
            if period is not None:
                now = self._clock()
                if now < self._next_viz_wall:                # shown recently enough on the wall clock
                    if t_us >= self._next_sample_us and math.isfinite(x + y + z):
                        self._trail_point(t_us, y, x, -z)    # the trail keeps its sim-time points
                    return
            theta, phi, psi = record["theta"], record["phi"], record["psi"]
            if math.isfinite(x + y + z + theta + phi + psi):
                if period is not None:
                    self._next_viz_wall = now + period
                self._viz(t_us, t, x, y, z, theta, phi, psi)
        except OSError as e:
            self._fail(e)

    def _trail_point(self, t_us: int, e: float, n: float, u: float) -> None:
        """One trail point (ENU, to the mm, identity orientation: a line needs no attitude; that is in /tf)."""
        self._next_sample_us = t_us + self._path_sample_us
        self._trail.append(b'{"position":{"x":%.3f,"y":%.3f,"z":%.3f},"orientation":{"x":0,"y":0,"z":0,"w":1}}'
                           % (e, n, u))

    def _viz(self, t_us: int, t: int, x: float, y: float, z: float, theta: float, phi: float, psi: float) -> None:
        self._next_pose_us = t_us + self._pose_period_us
        w = self._w
        ts = _stamp(t)
        e, n, u = y, x, -z                                       # frames.ned_to_enu
        # FLU -> ENU attitude = Z-Y-X Euler angles (roll phi, pitch -theta, yaw pi/2 - psi)
        # (docs/recording.md "Foxglove frames"); the same rotation as frames.quaternion_ned_frd_to_enu_flu,
        # in one call (tested)
        qw, qx, qy, qz = frames.quaternion_from_euler(frames.Euler(phi=phi, theta=-theta, psi=_HALF_PI - psi))
        position = {"x": e, "y": n, "z": u}
        orientation = {"x": qx, "y": qy, "z": qz, "w": qw}
        w.add(self._ch_tf, t, _dumps({"timestamp": ts, "parent_frame_id": MAP_FRAME, "child_frame_id": BODY_FRAME,
                                      "translation": position, "rotation": orientation}))
        pose = {"position": position, "orientation": orientation}
        w.add(self._ch_pose, t, _dumps({"timestamp": ts, "frame_id": MAP_FRAME, "pose": pose}))
        if t_us >= self._next_sample_us:
            self._trail_point(t_us, e, n, u)
        if t_us >= self._next_path_us:
            self._next_path_us = t_us + self._path_period_us
            w.add(self._ch_path, t, b'{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"map","poses":[%s]}'
                  % (ts["sec"], ts["nsec"], b",".join(self._trail)))
        if self._ch_gps and t_us >= self._next_gps_us:
            self._next_gps_us = t_us + self._gps_period_us
            lat, lon, alt = frames.ned_to_geodetic(self._origin, x, y, z)   # as GLOBAL_POSITION_INT
            w.add(self._ch_gps, t, _dumps({
                "timestamp": ts, "frame_id": BODY_FRAME, "latitude": lat, "longitude": lon, "altitude": alt,
                "position_covariance": [0.0] * 9, "position_covariance_type": 0}))
        if t_us >= self._next_scene_us:
            self._scene(t_us, t)

    def mavlink_in(self, t_us: int, datagram: bytes, peer: Any = None) -> None:
        """One received datagram, as wire bytes; ``peer`` (optional) is the sender."""
        self._mavlink(self._mav_in, "in", t_us, datagram, peer)

    def mavlink_out(self, t_us: int, datagram: bytes, peer: Any) -> None:
        """One sent datagram, as wire bytes; ``peer`` is "host:port" or a (host, port) tuple."""
        self._mavlink(self._mav_out, "out", t_us, datagram, peer)

    def _mavlink(self, channels: dict, direction: str, t_us: int, datagram: bytes, peer: Any) -> None:
        if not self._live:
            return
        try:
            channel = channels.get(peer) or self._mav_channel(direction, peer)
            self._w.add(channel, self._t0 + t_us * 1000, datagram)
        except OSError as e:
            self._fail(e)

    def _mav_channel(self, direction: str, peer: Any) -> int:
        """A channel on /mavlink/<direction> for one peer (named in its metadata)."""
        if isinstance(peer, tuple):
            peer_text = f"{peer[0]}:{peer[1]}"
        else:
            peer_text = "" if peer is None else str(peer)
        channel = self._w.register_channel(
            f"/mavlink/{direction}", "mavlink", self._mav_schema,
            {"dialect": self._dialect, "wire": "v2", "direction": direction, "peer": peer_text})
        (self._mav_in if direction == "in" else self._mav_out)[peer] = channel
        return channel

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
        self._trail.clear()
        self._next_pose_us = self._next_path_us = self._next_sample_us = self._next_gps_us = t_us
        t = self._t0 + t_us * 1000
        try:
            self._flight_start = {
                "event": "start", "flight": self._flight, "t_s": t_us / 1e6, "start_ned": start_ned,
                "yaw_rad": yaw, "target_ned": target_ned, "velocity_ned": _vec3(velocity_ned),
                "roll_rad": float(phi), "pitch_rad": float(theta), "rates_frd": _vec3(rates_frd)}
            self._w.add(self._ch_flight, t, _dumps(self._flight_start))
            self._viz(t_us, t, *start_ned, theta, phi, yaw)
            self._scene(t_us, t)
        except OSError as e:
            self._fail(e)

    def target(self, t_us: int, target_ned: Iterable[float]) -> None:
        """The target moved: /flight target event and the target marker."""
        if not self._live:
            return
        self._target = _vec3(target_ned)
        t = self._t0 + t_us * 1000
        try:
            self._w.add(self._ch_flight, t, _dumps({"event": "target", "flight": self._flight, "t_s": t_us / 1e6,
                                                    "target_ned": self._target}))
            self._scene(t_us, t)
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
            self._w.add(self._ch_flight, self._t0 + t_us * 1000, _dumps({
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
            self._w.add(self._ch_flight, self._t0 + t_us * 1000, _dumps({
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
            self._w.add(self._ch_log, t, _dumps({"timestamp": _stamp(t), "level": int(level), "message": str(text),
                                                 "name": "sitl", "file": "", "line": 0}))
        except OSError as e:
            self._fail(e)

    def _scene(self, t_us: int, t: int) -> None:
        """Target sphere + label in map, drone body in base_link (frame_locked); re-sent so seeking finds it."""
        self._next_scene_us = t_us + self._scene_period_us
        ts = _stamp(t)
        L = self._arm_length_m
        grey, red = _color(0.25, 0.25, 0.28), _color(0.9, 0.15, 0.1)
        rotor = 0.6 * L                                                  # drawn rotor disc diameter [m]
        # FLU positions of R1 (front, +x), R2 (right, FRD +y = FLU -y), R3 (rear), R4 (left)
        rotors = [(L, 0.0), (0.0, -L), (-L, 0.0), (0.0, L)]
        drone = {
            "timestamp": ts, "frame_id": BODY_FRAME, "id": "drone", "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": True, "metadata": [], "lines": [], "triangles": [], "models": [], "spheres": [],
            "texts": [],
            "cubes": [{**_at(0.0, 0.0, 0.0), "size": {"x": 2 * L, "y": 0.04, "z": 0.03}, "color": grey},
                      {**_at(0.0, 0.0, 0.0), "size": {"x": 0.04, "y": 2 * L, "z": 0.03}, "color": grey},
                      {**_at(0.0, 0.0, 0.0), "size": {"x": 0.5 * L, "y": 0.5 * L, "z": 0.08}, "color": grey}],
            "cylinders": [{**_at(px, py, 0.03), "size": {"x": rotor, "y": rotor, "z": 0.01},
                           "bottom_scale": 1.0, "top_scale": 1.0,
                           "color": _color(0.9, 0.15, 0.1, 0.8) if i == 0 else _color(0.3, 0.5, 0.9, 0.6)}
                          for i, (px, py) in enumerate(rotors)],
            "arrows": [{**_at(0.0, 0.0, 0.05), "shaft_length": 1.2 * L, "shaft_diameter": 0.02,
                        "head_length": 0.1, "head_diameter": 0.05, "color": red}],
        }
        entities = [drone]
        if self._target is not None:
            e, n, u = frames.ned_to_enu(*self._target)
            d = 2.0 * self._target_radius_m
            label = "target N %.1f E %.1f D %.1f m" % self._target
            entities.append({
                "timestamp": ts, "frame_id": MAP_FRAME, "id": "target", "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": False, "metadata": [{"key": "flight", "value": str(self._flight)}],
                "lines": [], "triangles": [], "models": [], "arrows": [], "cubes": [], "cylinders": [],
                "spheres": [{**_at(e, n, u), "size": {"x": d, "y": d, "z": d}, "color": _color(0.1, 0.8, 0.2, 0.5)}],
                "texts": [{**_at(e, n, u + d), "billboard": True, "font_size": 14.0, "scale_invariant": True,
                           "color": _color(1.0, 1.0, 1.0), "text": label}]})
        self._w.add(self._ch_scene, t, _dumps({"deletions": [], "entities": entities}))

    # -- housekeeping ----------------------------------------------------------------------

    def poll(self) -> None:
        """Call from the loop: closes the open chunk and flushes it every ``flush_period_s`` of wall clock."""
        if not self._live:
            return
        now = self._clock()
        if ((self._rotate_bytes is not None and self._w.offset >= self._rotate_bytes)
                or (self._rotate_s is not None and now - self._opened >= self._rotate_s)):
            self.rotate()
            return
        if now - self._last_flush >= self._flush_period_s:
            self._last_flush = now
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
            self._finish_file(None)
        except OSError as e:
            self._fail(e)
            return self.path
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


def _flatten_config(config: Any) -> dict[str, str]:
    """Sections → one JSON string each (MCAP metadata is str → str)."""
    if dataclasses.is_dataclass(config):
        config = dataclasses.asdict(config)
    return {str(k): v if isinstance(v, str) else _dumps(v).decode() for k, v in dict(config).items()}
