"""The MAVLink mission protocol, vehicle side, as a socket-free state machine (mavlink devguide
"Mission Protocol"): one vehicle's three lists (mission, fence, rally) and each peer's transfer.

* **upload**: MISSION_COUNT n → MISSION_REQUEST_INT 0 … n−1 (each answered by a MISSION_ITEM_INT)
  → MISSION_ACK. Every item is checked as it arrives (:func:`check_item`); the first bad one ends
  the upload with its MAV_MISSION_RESULT and the stored list is unchanged: a list is replaced only
  by a complete, valid upload. A request that goes unanswered is sent again after
  ``RETRY_S`` (a lost datagram), at most ``RETRIES`` times, then the upload is cancelled. A count of
  0 clears the list.
* **download**: MISSION_REQUEST_LIST → MISSION_COUNT; MISSION_REQUEST_INT seq → MISSION_ITEM_INT.
* **clear**: MISSION_CLEAR_ALL (one type, or all) → MISSION_ACK.
* **set current**: the mission's current item (MISSION_SET_CURRENT, DO_SET_MISSION_CURRENT).

Methods take the decoded requests of sitl/wire/navigation.py and return the replies to send, as
the small tuples below (the node encodes them); ``peer`` is any hashable key of the sender.
Fence and rally lists are stored and served; the vehicle does not enforce a fence or use rally
points (the README says so).
"""
from __future__ import annotations

import math
from typing import NamedTuple

from sitl.wire import (GLOBAL_FRAMES, MissionAck, MissionClear, MissionCount, MissionItem, MissionRequest,
                       MissionResult, MissionType, mavlink2)

_M = mavlink2
MAX_ITEMS = 500              # per list; a longer upload gets MAV_MISSION_NO_SPACE
RETRY_S = 0.5                # an unanswered MISSION_REQUEST_INT is sent again after this (wall clock) ...
RETRIES = 5                  # ... this many times, then the upload is cancelled

# What each list may hold (anything else: MAV_MISSION_UNSUPPORTED)
NAV_WAYPOINT, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH = _M.MAV_CMD_NAV_WAYPOINT, _M.MAV_CMD_NAV_LOITER_TIME, \
    _M.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAV_LAND, NAV_TAKEOFF, NAV_DELAY = _M.MAV_CMD_NAV_LAND, _M.MAV_CMD_NAV_TAKEOFF, _M.MAV_CMD_NAV_DELAY
DO_CHANGE_SPEED = _M.MAV_CMD_DO_CHANGE_SPEED
MISSION_COMMANDS = frozenset((NAV_WAYPOINT, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF,
                              NAV_DELAY, DO_CHANGE_SPEED))
FENCE_COMMANDS = frozenset((_M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, _M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
                            _M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, _M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION))
RALLY_COMMANDS = frozenset((_M.MAV_CMD_NAV_RALLY_POINT,))
_ALLOWED = {MissionType.MISSION: MISSION_COMMANDS, MissionType.FENCE: FENCE_COMMANDS,
            MissionType.RALLY: RALLY_COMMANDS}
# Commands whose x, y may be 0, 0 ("where the vehicle is") or carry no position at all
_POSITION_OPTIONAL = frozenset((NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF, NAV_RETURN_TO_LAUNCH, NAV_DELAY))
_NO_POSITION = frozenset((NAV_RETURN_TO_LAUNCH, NAV_DELAY, DO_CHANGE_SPEED))
_NO_ALTITUDE = frozenset((NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_DELAY, DO_CHANGE_SPEED))


# -- replies ------------------------------------------------------------------------------------
class SendRequest(NamedTuple):
    seq: int
    mission_type: int


class SendAck(NamedTuple):
    result: MissionResult
    mission_type: int


class SendCount(NamedTuple):
    count: int
    mission_type: int


class SendItem(NamedTuple):
    item: MissionItem


class SendCurrent(NamedTuple):
    """MISSION_CURRENT now (the current item changed, or was asked for)."""
    seq: int


class ItemLimits(NamedTuple):
    """Where items may lie: within ``range_m`` (m, horizontally and in height) of ``origin``
    (lat deg, lon deg, alt m AMSL), the frame's flat-earth range; speeds up to ``speed_max_mps``."""
    origin: tuple[float, float, float]
    range_m: float
    speed_max_mps: float


def check_item(item: MissionItem, limits: ItemLimits) -> MissionResult:
    """ACCEPTED, or the MAV_MISSION_RESULT naming what is wrong with ``item`` (NaN and
    out-of-range coordinates, unsupported command or frame, bad parameters)."""
    try:
        mtype = MissionType(item.mission_type)
    except ValueError:
        return MissionResult.UNSUPPORTED
    cmd = item.command
    if cmd not in _ALLOWED.get(mtype, ()):
        return MissionResult.UNSUPPORTED
    if cmd != DO_CHANGE_SPEED and item.frame not in GLOBAL_FRAMES:
        return MissionResult.UNSUPPORTED_FRAME
    for i, p in enumerate((item.param1, item.param2, item.param3, item.param4)):
        if math.isinf(p):
            return MissionResult(MissionResult.INVALID_PARAM1 + i)
    if cmd not in _NO_POSITION:
        lat, lon = item.x, item.y
        if not (cmd in _POSITION_OPTIONAL and lat == 0.0 and lon == 0.0):
            if not (math.isfinite(lat) and abs(lat) < 90.0):
                return MissionResult.INVALID_PARAM5_X
            if not (math.isfinite(lon) and abs(lon) <= 180.0):
                return MissionResult.INVALID_PARAM6_Y
            lat0, lon0, _ = limits.origin
            n = math.radians(lat - lat0) * 6378137.0
            e = math.radians((lon - lon0 + 180.0) % 360.0 - 180.0) * 6378137.0 * math.cos(math.radians(lat0))
            if abs(n) > limits.range_m:
                return MissionResult.INVALID_PARAM5_X
            if abs(e) > limits.range_m:
                return MissionResult.INVALID_PARAM6_Y
    if cmd not in _NO_ALTITUDE and mtype == MissionType.MISSION:
        z = item.z
        if not math.isfinite(z):
            return MissionResult.INVALID_PARAM7
        height = z - limits.origin[2] if item.frame in (_M.MAV_FRAME_GLOBAL, _M.MAV_FRAME_GLOBAL_INT) else z
        if not 0.0 <= height <= limits.range_m:
            return MissionResult.INVALID_PARAM7
    if cmd in (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_DELAY):
        if not (math.isnan(item.param1) or item.param1 >= 0.0):
            return MissionResult.INVALID_PARAM1                  # hold / loiter / delay time (s)
    if cmd == NAV_WAYPOINT and not (math.isnan(item.param2) or item.param2 >= 0.0):
        return MissionResult.INVALID_PARAM2                      # acceptance radius (m)
    if cmd == DO_CHANGE_SPEED:
        v = item.param2
        if not (v == -1.0 or (math.isfinite(v) and 0.0 < v <= limits.speed_max_mps)):
            return MissionResult.INVALID_PARAM2
    return MissionResult.ACCEPTED


class _Upload:
    __slots__ = ("mission_type", "count", "items", "sent_at", "tries")

    def __init__(self, mission_type: int, count: int, now: float):
        self.mission_type = mission_type
        self.count = count
        self.items: list[MissionItem] = []
        self.sent_at = now
        self.tries = 1


class MissionStore:
    """One vehicle's mission, fence and rally lists, their current mission item, and the peers'
    uploads in progress. ``version`` counts changes of the mission list (the modes re-read it)."""

    def __init__(self, limits: ItemLimits):
        self.limits = limits
        self.lists: dict[int, list[MissionItem]] = {t: [] for t in (MissionType.MISSION, MissionType.FENCE,
                                                                   MissionType.RALLY)}
        self.current = 0
        self.version = 0
        self._uploads: dict[object, _Upload] = {}

    @property
    def mission(self) -> list[MissionItem]:
        return self.lists[MissionType.MISSION]

    # -- upload --------------------------------------------------------------------------------
    def on_count(self, req: MissionCount, peer, now: float) -> list:
        t = req.mission_type
        if t not in self.lists:
            return [SendAck(MissionResult.UNSUPPORTED, t)]
        if any(u.mission_type == t for p, u in self._uploads.items() if p != peer):
            return [SendAck(MissionResult.DENIED, t)]           # another peer is uploading this list
        self._uploads.pop(peer, None)
        if req.count > MAX_ITEMS:
            return [SendAck(MissionResult.NO_SPACE, t)]
        if req.count == 0:
            self._replace(t, [])
            return [SendAck(MissionResult.ACCEPTED, t)] + self._current_reply(t)
        self._uploads[peer] = _Upload(t, req.count, now)
        return [SendRequest(0, t)]

    def on_item(self, item: MissionItem, peer, now: float) -> list:
        up = self._uploads.get(peer)
        if up is None or up.mission_type != item.mission_type:
            return []                                            # not uploading: a stray item
        expected = len(up.items)
        if item.seq == expected - 1:
            return [SendRequest(expected, up.mission_type)]     # a repeat (our request crossed it)
        if item.seq != expected:
            del self._uploads[peer]
            return [SendAck(MissionResult.INVALID_SEQUENCE, up.mission_type)]
        result = check_item(item, self.limits)
        if result != MissionResult.ACCEPTED:
            del self._uploads[peer]
            return [SendAck(result, up.mission_type)]
        up.items.append(item)
        if len(up.items) < up.count:
            up.sent_at, up.tries = now, 1
            return [SendRequest(len(up.items), up.mission_type)]
        del self._uploads[peer]
        self._replace(up.mission_type, up.items)
        return [SendAck(MissionResult.ACCEPTED, up.mission_type)] + self._current_reply(up.mission_type)

    def tick(self, now: float) -> list[tuple[object, object]]:
        """(peer, reply) pairs due now: requests sent again, uploads cancelled after RETRIES."""
        out = []
        for peer, up in list(self._uploads.items()):
            if now - up.sent_at < RETRY_S:
                continue
            if up.tries >= RETRIES:
                del self._uploads[peer]
                out.append((peer, SendAck(MissionResult.OPERATION_CANCELLED, up.mission_type)))
                continue
            up.sent_at, up.tries = now, up.tries + 1
            out.append((peer, SendRequest(len(up.items), up.mission_type)))
        return out

    def uploading(self, peer) -> bool:
        return peer in self._uploads

    def forget(self, peer) -> None:
        """A peer is gone: its upload is dropped (nothing stored)."""
        self._uploads.pop(peer, None)

    # -- download, clear, current --------------------------------------------------------------
    def on_request_list(self, mission_type: int) -> list:
        items = self.lists.get(mission_type)
        if items is None:
            return [SendAck(MissionResult.UNSUPPORTED, mission_type)]
        return [SendCount(len(items), mission_type)]

    def on_request(self, req: MissionRequest) -> list:
        items = self.lists.get(req.mission_type)
        if items is None:
            return [SendAck(MissionResult.UNSUPPORTED, req.mission_type)]
        if not 0 <= req.seq < len(items):
            return [SendAck(MissionResult.INVALID_SEQUENCE, req.mission_type)]
        item = items[req.seq]
        if req.mission_type == MissionType.MISSION:
            item = item._replace(current=1 if req.seq == self.current else 0)
        return [SendItem(item)]

    def on_ack(self, req: MissionAck) -> list:
        return []                                 # the end of a download: nothing to keep

    def on_clear(self, req: MissionClear) -> list:
        t = req.mission_type
        types = list(self.lists) if t == MissionType.ALL else [t]
        if any(x not in self.lists for x in types):
            return [SendAck(MissionResult.UNSUPPORTED, t)]
        for x in types:
            self._replace(x, [])
        for peer in [p for p, u in self._uploads.items() if u.mission_type in types]:
            del self._uploads[peer]
        return [SendAck(MissionResult.ACCEPTED, t)] + (self._current_reply(MissionType.MISSION)
                                                      if MissionType.MISSION in types else [])

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current mission item; False (unchanged) if there is no such item."""
        if not 0 <= seq < len(self.mission):
            return False
        self.current = seq
        return True

    def _replace(self, mission_type: int, items: list[MissionItem]) -> None:
        self.lists[mission_type] = list(items)
        if mission_type == MissionType.MISSION:
            self.version += 1
            self.current = next((i for i, it in enumerate(items) if it.current), 0)

    def _current_reply(self, mission_type: int) -> list:
        return [SendCurrent(self.current)] if mission_type == MissionType.MISSION else []
