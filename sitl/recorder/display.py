"""The recording's Foxglove display topics (DESIGN §4): /tf, /vehicle/pose, /vehicle/path, /scene,
/vehicle/gps; their rates, the flight's trail and the drawing of the drone and its target.

Rates: /tf and /vehicle/pose at ≤ ``pose_rate_hz`` (50 Hz) of sim time, the trail (5 Hz points, ≤ 600)
as /vehicle/path at 2 Hz, /vehicle/gps at 5 Hz (needs the geodetic ``origin``), /scene on change and
every 1 s. With ``viz_wall_hz`` (sitl-run in lockstep: ``sim.log_viz_wall_hz``, 50 Hz), these topics go
out at most that often per second of *wall clock* too: a lockstep run steps thousands of times a
second, and at 50 Hz of sim time they were a third of the recording's cost per step while no one
watches them at that pace. The trail keeps its points at 5 Hz of sim time, flight starts and target
moves are drawn at once. ``None`` (the default; real time) keeps the sim-time rates alone.

Foxglove frames are ENU (``map``) and FLU (``base_link``), converted from NED/FRD by
:mod:`sitl.frames`, with the same instant in the ``timestamp`` field as the message's log time (the 3D
panel uses it).

Encoding: JSON
--------------
Foxglove decodes JSON messages of its well-known types by schema *name* (``foxglove.<Type>``,
schema encoding ``jsonschema``; docs.foxglove.dev/docs/sdk/schemas: "JSON | foxglove.FrameTransform
... You must use the schema names specified above"), with times as ``{"sec", "nsec"}``. JSON needs
no extra dependency (protobuf would need foxglove-schemas-protobuf + mcap-protobuf-support),
orjson encodes a message in about 1 µs, zstd shrinks the text ~10×, and the files stay readable
with nothing but ``mcap`` + ``json``. The jsonschemas (:mod:`sitl.schemas`) are written for the
fields we emit. Non-finite floats are written as ``null`` (orjson), never as invalid JSON.
"""
from __future__ import annotations

import collections
import math
import time

from sitl import frames
from sitl.recorder.channels import Channels
from sitl.schemas import dumps as _dumps

MAP_FRAME, BODY_FRAME = "map", "base_link"
_HALF_PI = 0.5 * math.pi
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def stamp(t_ns: int) -> dict:
    """A Foxglove time ``{"sec", "nsec"}`` of ``t_ns`` ns since the epoch."""
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict:
    return {"r": r, "g": g, "b": b, "a": a}


def _at(x: float, y: float, z: float) -> dict:
    """The ``pose`` field of a scene primitive at (x, y, z), axes of its frame."""
    return {"pose": {"position": {"x": x, "y": y, "z": z}, "orientation": _IDENTITY}}


class Display:
    """The display topics of one recording (module docstring); written through the :class:`Channels`
    given to :meth:`attach` (again after every new file part). Times: ``t_us`` sim µs, ``t`` its log
    time in ns. Write errors (OSError) go to the caller."""

    def __init__(self, *, origin: tuple[float, float, float] | None, target_radius_m: float, arm_length_m: float,
                 pose_rate_hz: float, path_rate_hz: float, path_sample_hz: float, path_max_poses: int,
                 gps_rate_hz: float, scene_period_s: float, viz_wall_hz: float | None, clock=time.monotonic):
        if viz_wall_hz is not None and not viz_wall_hz > 0:
            raise ValueError(f"viz_wall_hz: must be > 0 (or None: sim-time rates only), got {viz_wall_hz}")
        self._origin = origin
        self._target_radius_m = target_radius_m
        self._arm_length_m = arm_length_m
        self._clock = clock
        self._pose_period_us = round(1e6 / pose_rate_hz)
        self._path_period_us = round(1e6 / path_rate_hz)
        self._path_sample_us = round(1e6 / path_sample_hz)
        self._gps_period_us = round(1e6 / gps_rate_hz)
        self._scene_period_us = round(1e6 * scene_period_s)
        self.next_pose_us = self._next_path_us = self._next_sample_us = self._next_gps_us = 0
        self._next_scene_us = 0
        self._viz_wall_period_s = None if viz_wall_hz is None else 1.0 / viz_wall_hz
        self._next_viz_wall = 0.0                # clock() from which the display topics may go again
        self._trail: collections.deque = collections.deque(maxlen=path_max_poses)
        self._target: tuple[float, float, float] | None = None
        self._flight = 0

    def attach(self, channels: Channels) -> None:
        """Write through these channels from now on (a new file part, or a live sink)."""
        self._w = channels.w
        self._ch_tf, self._ch_pose, self._ch_path = channels.tf, channels.pose, channels.path
        self._ch_scene, self._ch_gps = channels.scene, channels.gps

    def step(self, t_us: int, t: int, x: float, y: float, z: float, theta: float, phi: float, psi: float) -> None:
        """A control step at or after ``next_pose_us`` (the caller checks that, it is most steps):
        the pose unless shown recently enough on the wall clock, the trail, path, GPS and scene when due."""
        period = self._viz_wall_period_s
        if period is not None:
            now = self._clock()
            if now < self._next_viz_wall:                # shown recently enough on the wall clock
                if t_us >= self._next_sample_us and math.isfinite(x + y + z):
                    self._trail_point(t_us, y, x, -z)    # the trail keeps its sim-time points
                return
        if math.isfinite(x + y + z + theta + phi + psi):
            if period is not None:
                self._next_viz_wall = now + period
            self._viz(t_us, t, x, y, z, theta, phi, psi)

    def start(self, t_us: int, t: int, flight: int, start_ned: tuple[float, float, float], theta: float,
              phi: float, psi: float, target_ned: tuple[float, float, float]) -> None:
        """A new flight: a new trail, the drone drawn at its start, the target at once."""
        self._flight, self._target = flight, target_ned
        self._trail.clear()
        self.next_pose_us = self._next_path_us = self._next_sample_us = self._next_gps_us = t_us
        self._viz(t_us, t, *start_ned, theta, phi, psi)
        self.scene(t_us, t)

    def retarget(self, t_us: int, t: int, target_ned: tuple[float, float, float]) -> None:
        """The target moved: drawn at once."""
        self._target = target_ned
        self.scene(t_us, t)

    def _trail_point(self, t_us: int, e: float, n: float, u: float) -> None:
        """One trail point (ENU, to the mm, identity orientation: a line needs no attitude; that is in /tf)."""
        self._next_sample_us = t_us + self._path_sample_us
        self._trail.append(b'{"position":{"x":%.3f,"y":%.3f,"z":%.3f},"orientation":{"x":0,"y":0,"z":0,"w":1}}'
                           % (e, n, u))

    def _viz(self, t_us: int, t: int, x: float, y: float, z: float, theta: float, phi: float, psi: float) -> None:
        self.next_pose_us = t_us + self._pose_period_us
        w = self._w
        ts = stamp(t)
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
            self.scene(t_us, t)

    def scene(self, t_us: int, t: int) -> None:
        """Target sphere + label in map, drone body in base_link (frame_locked); re-sent so seeking finds it."""
        self._next_scene_us = t_us + self._scene_period_us
        ts = stamp(t)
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
