"""The recording's channels (DESIGN §4): one per topic with its schema, and one per (direction, peer)
on the MAVLink topics.

The MAVLink topics have one channel per (direction, peer): the peer (``host:port``) is in the
channel metadata, so ``/mavlink/out`` keeps who got each datagram without a per-message envelope
around the wire bytes. Raw MAVLink has no registry encoding: the schema names the dialect
(``mavlink.v2.<dialect>``) and its data is empty.
"""
from __future__ import annotations

from typing import Any

import orjson

from sitl.schemas import FLIGHT_SCHEMA, FOXGLOVE_SCHEMAS, STATE_SCHEMA


class Channels:
    """The channel ids of one writer (a file part or a live sink), registered in a fixed order: ids,
    and so the files, are the same for the same run. ``gps`` is 0 without a geodetic origin."""

    def __init__(self, w, origin: tuple[float, float, float] | None, dialect: str):
        self.w = w
        self._dialect = dialect

        def json_channel(topic: str, schema: dict, metadata: dict | None = None) -> int:
            sid = w.register_schema(schema["title"], "jsonschema", orjson.dumps(schema))
            return w.register_channel(topic, "json", sid, metadata or {})

        fox = FOXGLOVE_SCHEMAS
        self.state = json_channel("/vehicle/state", STATE_SCHEMA, {"frame": "NED/FRD", "units": "SI"})
        self.flight = json_channel("/flight", FLIGHT_SCHEMA)
        self.tf = json_channel("/tf", fox["foxglove.FrameTransform"])
        self.pose = json_channel("/vehicle/pose", fox["foxglove.PoseInFrame"])
        self.path = json_channel("/vehicle/path", fox["foxglove.PosesInFrame"])
        self.scene = json_channel("/scene", fox["foxglove.SceneUpdate"])
        self.log = json_channel("/log", fox["foxglove.Log"])
        self.gps = json_channel("/vehicle/gps", fox["foxglove.LocationFix"]) if origin else 0
        self._mav_schema = w.register_schema(f"mavlink.v2.{dialect}", "", b"")
        self.mav_in: dict[Any, int] = {}                  # peer -> channel id
        self.mav_out: dict[Any, int] = {}

    def mavlink(self, direction: str, peer: Any) -> int:
        """A new channel on /mavlink/<direction> ("in" or "out") for one peer (named in its metadata)."""
        if isinstance(peer, tuple):
            peer_text = f"{peer[0]}:{peer[1]}"
        else:
            peer_text = "" if peer is None else str(peer)
        channel = self.w.register_channel(
            f"/mavlink/{direction}", "mavlink", self._mav_schema,
            {"dialect": self._dialect, "wire": "v2", "direction": direction, "peer": peer_text})
        (self.mav_in if direction == "in" else self.mav_out)[peer] = channel
        return channel
