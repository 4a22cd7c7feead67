"""``agent-train --foxglove [PORT]``: training progress live in the Foxglove app, on topics of its own.

Served by `sitl.live.LiveServer` (foxglove-sdk's WebSocket server, ws://127.0.0.1:8765 by
default; a busy port is a :class:`sitl.live.LiveViewError` at start). JSON messages with
jsonschemas; log time = wall clock (ns since the Unix epoch), as in the training log:

=====================  ===============================================  =============================
topic                  schema                                           one message per
=====================  ===============================================  =============================
``/train/episode``     ``agent.TrainEpisode`` (the training log's)      training episode
``/train/progress``    ``agent.TrainProgress``: success rate, mean      training episode
                       return and final distance of the last 100
``/train/evaluation``  ``agent.TrainEvaluation``: a held-out            evaluation
                       evaluation's flat results
``/train/trajectory``  ``foxglove.PosesInFrame`` (``map``, ENU): the    training episode
                       latest episode's flown path (≤ 1000 points)
``/train/scene``       ``foxglove.SceneUpdate``: its target sphere,     training episode
                       start point and label
=====================  ===============================================  =============================

Nothing is built while no client is subscribed: the trainer pays one attribute test per call.
"""
from __future__ import annotations

import collections
import math
import time

import orjson

from agent.training.trainlog import SCHEMAS as TRAIN_LOG_SCHEMAS
from sitl import frames
from sitl.foxglove_server import DEFAULT_PORT, LiveServer, LiveViewError  # noqa: F401 (agent-train catches it)
from sitl.schemas import FOXGLOVE_SCHEMAS

MAX_POSES = 1000          # the drawn path is thinned to at most this many points
_NUM = {"type": ["number", "null"]}
_INT = {"type": "integer"}

PROGRESS_SCHEMA = {
    "title": "agent.TrainProgress", "type": "object",
    "description": "moving statistics of the last `window` training episodes",
    "properties": {"episode": _INT, "step": _INT, "window": _INT,
                   "success_rate": {**_NUM, "description": "share of successful episodes [0, 1]"},
                   "mean_return": _NUM, "mean_final_distance_m": _NUM, "steps_per_s": _NUM},
}
EVALUATION_SCHEMA = {
    "title": "agent.TrainEvaluation", "type": "object",
    "description": "a held-out evaluation without exploration noise",
    "properties": {"episode": _INT, "step": _INT, "success_rate": _NUM, "mean_return": _NUM,
                   "mean_final_distance_m": _NUM, "mean_completion_time_s": _NUM, "mean_time_over_tmin": _NUM},
}


def _stamp(t_ns: int) -> dict:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _dumps(obj) -> bytes:
    return orjson.dumps(obj, default=float, option=orjson.OPT_SERIALIZE_NUMPY)


class TrainingLiveView:
    """The live view of one ``agent-train``; every method is cheap while nobody watches."""

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1", window: int = 100,
                 target_radius_m: float = 0.5):
        self.server = LiveServer(port, host, name="quadsitl agent-train")
        name, props = TRAIN_LOG_SCHEMAS["/train/episode"]
        s = self.server
        self._ch_episode = s.json_channel("/train/episode", {"title": name, "type": "object", "properties": props})
        self._ch_progress = s.json_channel("/train/progress", PROGRESS_SCHEMA)
        self._ch_evaluation = s.json_channel("/train/evaluation", EVALUATION_SCHEMA)
        self._ch_trajectory = s.json_channel("/train/trajectory", FOXGLOVE_SCHEMAS["foxglove.PosesInFrame"])
        self._ch_scene = s.json_channel("/train/scene", FOXGLOVE_SCHEMAS["foxglove.SceneUpdate"])
        self._recent: collections.deque = collections.deque(maxlen=window)   # (success, return, distance)
        self._episode = 0
        self._target_radius_m = target_radius_m

    def episode(self, record: dict) -> None:
        """A training episode ended: ``record`` as the training log's /train/episode (episode, step,
        return, final_distance_m, success, steps_per_s, ...); also the moving statistics."""
        self._episode = int(record.get("episode", self._episode + 1))
        self._recent.append((bool(record.get("success")), float(record.get("return", math.nan)),
                             float(record.get("final_distance_m", math.nan))))
        if not self.server.watched:
            return
        t = time.time_ns()
        n = len(self._recent)
        self.server.publish(self._ch_episode, t, _dumps(record))
        self.server.publish(self._ch_progress, t, _dumps({
            "episode": self._episode, "step": int(record.get("step", 0)), "window": n,
            "success_rate": sum(s for s, _, _ in self._recent) / n,
            "mean_return": sum(r for _, r, _ in self._recent) / n,
            "mean_final_distance_m": sum(d for _, _, d in self._recent) / n,
            "steps_per_s": record.get("steps_per_s")}))

    def evaluation(self, summary: dict) -> None:
        """A held-out evaluation: flat numbers (episode, step, success_rate, mean_return, ...)."""
        if self.server.watched:
            self.server.publish(self._ch_evaluation, time.time_ns(), _dumps(summary))

    def trajectory(self, path_ned, target_ned) -> None:
        """The latest episode's flown path (NED positions, m) and its target, drawn in ``map`` (ENU)."""
        if not self.server.watched or not len(path_ned):
            return
        t = time.time_ns()
        ts = _stamp(t)
        stride = max(1, math.ceil(len(path_ned) / MAX_POSES))
        points = list(path_ned[::stride])
        if (len(path_ned) - 1) % stride:
            points.append(path_ned[-1])                 # the end point is always drawn
        identity = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
        poses = []
        for p in points:
            e, n, u = frames.ned_to_enu(*(float(c) for c in p))
            poses.append({"position": {"x": e, "y": n, "z": u}, "orientation": identity})
        self.server.publish(self._ch_trajectory, t, _dumps({"timestamp": ts, "frame_id": "map", "poses": poses}))

        def sphere(position: dict, d: float, color: dict) -> dict:
            return {"pose": {"position": position, "orientation": identity}, "size": {"x": d, "y": d, "z": d},
                    "color": color}
        e, n, u = frames.ned_to_enu(*(float(c) for c in target_ned))
        target = {"x": e, "y": n, "z": u}
        d = 2.0 * self._target_radius_m
        entity = {
            "timestamp": ts, "frame_id": "map", "id": "episode", "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": False, "metadata": [{"key": "episode", "value": str(self._episode)}],
            "arrows": [], "cubes": [], "cylinders": [], "lines": [], "triangles": [], "models": [],
            "spheres": [sphere(target, d, {"r": 0.1, "g": 0.8, "b": 0.2, "a": 0.5}),
                        sphere(poses[0]["position"], 0.3, {"r": 0.3, "g": 0.5, "b": 0.9, "a": 0.9})],
            "texts": [{"pose": {"position": {**target, "z": u + d}, "orientation": identity}, "billboard": True,
                       "font_size": 14.0, "scale_invariant": True, "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0},
                       "text": f"episode {self._episode}"}],
        }
        self.server.publish(self._ch_scene, t, _dumps({"deletions": [], "entities": [entity]}))

    def close(self) -> None:
        self.server.close()
