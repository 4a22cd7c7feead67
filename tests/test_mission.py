"""The mission protocol's state machine (sitl/mission.py), socket-free: upload, download, clear, set
current, for the mission, fence and rally lists; bad items answered with the right
MAV_MISSION_RESULT and the stored list unchanged; lost requests sent again, then cancelled."""
from __future__ import annotations

import math

import pytest

from sitl import frames, wire
from sitl.mission import (MAX_ITEMS, RETRIES, RETRY_S, ItemLimits, MissionStore, SendAck, SendCount, SendCurrent,
                          SendItem, SendRequest, check_item)

M = wire.mavlink2
ORIGIN = (47.397742, 8.545594, 488.0)
R = wire.MissionResult
MISSION, FENCE, RALLY = 0, 1, 2


def store() -> MissionStore:
    return MissionStore(ItemLimits(ORIGIN, 1000.0, 12.0))


def wp(seq: int, n: float = 10.0, e: float = 0.0, alt: float = 5.0, **kw) -> wire.MissionItem:
    lat, lon, _ = frames.ned_to_geodetic(ORIGIN, n, e, 0.0)
    fields = dict(seq=seq, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=M.MAV_CMD_NAV_WAYPOINT, current=0,
                  autocontinue=1, param1=0.0, param2=math.nan, param3=0.0, param4=math.nan, x=lat, y=lon, z=alt,
                  mission_type=MISSION)
    fields.update(kw)
    return wire.MissionItem(**fields)


def upload(st: MissionStore, items, mission_type: int = MISSION, peer="gcs", now: float = 0.0):
    """Every reply of an upload of ``items`` (each sent when requested)."""
    replies = st.on_count(wire.MissionCount(len(items), mission_type), peer, now)
    out = list(replies)
    while replies and isinstance(replies[-1], SendRequest):
        replies = st.on_item(items[replies[-1].seq], peer, now)
        out += replies
    return out


def test_upload_then_download_gives_the_items_back():
    st = store()
    items = [wp(0, current=1), wp(1, 0.0, 10.0), wp(2, 0.0, 0.0)]
    replies = upload(st, items)
    assert replies == [SendRequest(0, 0), SendRequest(1, 0), SendRequest(2, 0), SendAck(R.ACCEPTED, 0),
                       SendCurrent(0)]
    assert st.mission == items and st.version == 1 and st.current == 0
    assert st.on_request_list(MISSION) == [SendCount(3, MISSION)]
    got = [st.on_request(wire.MissionRequest(i, MISSION))[0].item for i in range(3)]
    assert [g.current for g in got] == [1, 0, 0] and [g._replace(current=0) for g in got] == \
        [i._replace(current=0) for i in items]
    assert st.on_request(wire.MissionRequest(3, MISSION)) == [SendAck(R.INVALID_SEQUENCE, MISSION)]
    assert st.on_ack(wire.MissionAck(0, MISSION)) == []


def test_fence_and_rally_lists_are_kept_apart_and_answered_on_connect():
    st = store()
    for t in (MISSION, FENCE, RALLY):
        assert st.on_request_list(t) == [SendCount(0, t)]               # what QGC asks on connect
    lat, lon, _ = frames.ned_to_geodetic(ORIGIN, 50.0, 50.0, 0.0)
    fence = [wire.MissionItem(i, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 0, 1, 4, 0, 0, 0,
                              lat + 1e-4 * i, lon, 0.0, FENCE) for i in range(4)]
    rally = [wire.MissionItem(0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_RALLY_POINT, 0, 1, 0, 0, 0, 0,
                              lat, lon, 10.0, RALLY)]
    assert upload(st, fence, FENCE)[-1] == SendAck(R.ACCEPTED, FENCE)
    assert upload(st, rally, RALLY)[-1] == SendAck(R.ACCEPTED, RALLY)
    assert st.on_request_list(FENCE) == [SendCount(4, FENCE)] and st.on_request_list(MISSION) == [SendCount(0, 0)]
    assert st.version == 0                                    # the mission did not change
    assert st.on_request(wire.MissionRequest(0, RALLY)) == [SendItem(rally[0])]
    # a waypoint is not a fence item
    assert upload(st, [wp(0, mission_type=FENCE)], FENCE)[-1] == SendAck(R.UNSUPPORTED, FENCE)


@pytest.mark.parametrize("bad, result", [
    (dict(z=math.nan), R.INVALID_PARAM7),
    (dict(z=-3.0), R.INVALID_PARAM7),                          # below home
    (dict(z=5000.0), R.INVALID_PARAM7),
    (dict(x=95.0), R.INVALID_PARAM5_X),
    (dict(y=math.nan), R.INVALID_PARAM6_Y),
    (dict(x=ORIGIN[0] + 0.5), R.INVALID_PARAM5_X),             # 55 km away: beyond the frame's range
    (dict(y=ORIGIN[1] - 0.5), R.INVALID_PARAM6_Y),
    (dict(param1=-1.0), R.INVALID_PARAM1),                     # negative hold time
    (dict(param2=-2.0), R.INVALID_PARAM2),
    (dict(param4=math.inf), R.INVALID_PARAM4),
    (dict(frame=M.MAV_FRAME_LOCAL_NED), R.UNSUPPORTED_FRAME),
    (dict(command=M.MAV_CMD_DO_JUMP), R.UNSUPPORTED),
    (dict(mission_type=7), R.UNSUPPORTED),
])
def test_bad_item_is_answered_and_nothing_changes(bad, result):
    st = store()
    good = [wp(0), wp(1, 0.0, 10.0)]
    upload(st, good)
    version = st.version
    items = [wp(0, 0.0, 20.0), wp(1, **bad), wp(2)]
    if bad.get("mission_type") == 7:
        assert check_item(items[1], st.limits) == result
        return
    replies = upload(st, items)
    assert replies[-1] == SendAck(result, MISSION)
    assert st.mission == good and st.version == version                     # unchanged
    assert not st.uploading("gcs")


def test_item_checks_accept_what_mavsdk_and_qgc_send():
    lim = store().limits
    assert check_item(wp(0), lim) == R.ACCEPTED
    assert check_item(wp(0, frame=M.MAV_FRAME_GLOBAL_INT, z=ORIGIN[2] + 5.0), lim) == R.ACCEPTED    # AMSL
    assert check_item(wp(0, frame=M.MAV_FRAME_GLOBAL_INT, z=ORIGIN[2] - 5.0), lim) == R.INVALID_PARAM7
    takeoff = wp(0, command=M.MAV_CMD_NAV_TAKEOFF, x=0.0, y=0.0, param1=math.nan)    # "here"
    assert check_item(takeoff, lim) == R.ACCEPTED
    rtl = wp(3, command=M.MAV_CMD_NAV_RETURN_TO_LAUNCH, x=0.0, y=0.0, z=math.nan)
    assert check_item(rtl, lim) == R.ACCEPTED
    speed = wp(1, command=M.MAV_CMD_DO_CHANGE_SPEED, frame=M.MAV_FRAME_MISSION, param1=1, param2=3.0, x=0, y=0, z=0)
    assert check_item(speed, lim) == R.ACCEPTED
    assert check_item(speed._replace(param2=50.0), lim) == R.INVALID_PARAM2
    assert check_item(wp(0, x=0.0, y=0.0), lim) == R.INVALID_PARAM5_X      # a waypoint needs its position


def test_sequence_errors_and_repeats():
    st = store()
    items = [wp(0), wp(1), wp(2)]
    assert st.on_count(wire.MissionCount(3, MISSION), "gcs", 0.0) == [SendRequest(0, 0)]
    assert st.on_item(items[0], "gcs", 0.0) == [SendRequest(1, 0)]
    assert st.on_item(items[0], "gcs", 0.0) == [SendRequest(1, 0)]        # a repeat: asked again for 1
    assert st.on_item(items[2], "gcs", 0.0) == [SendAck(R.INVALID_SEQUENCE, 0)]
    assert st.mission == [] and not st.uploading("gcs")
    assert st.on_item(items[1], "gcs", 0.0) == []                          # no upload: ignored


def test_unanswered_requests_are_sent_again_then_cancelled():
    st = store()
    st.on_count(wire.MissionCount(2, MISSION), "gcs", 0.0)
    assert st.tick(RETRY_S / 2) == []
    t = 0.0
    for _ in range(RETRIES - 1):
        t += RETRY_S
        assert st.tick(t) == [("gcs", SendRequest(0, MISSION))]
    t += RETRY_S
    assert st.tick(t) == [("gcs", SendAck(R.OPERATION_CANCELLED, MISSION))]
    assert not st.uploading("gcs") and st.mission == []


def test_one_upload_per_list_at_a_time_and_limits():
    st = store()
    st.on_count(wire.MissionCount(2, MISSION), "a", 0.0)
    assert st.on_count(wire.MissionCount(1, MISSION), "b", 0.0) == [SendAck(R.DENIED, MISSION)]
    assert st.on_count(wire.MissionCount(1, FENCE), "b", 0.0) == [SendRequest(0, FENCE)]   # another list: fine
    st.forget("a")
    assert st.on_count(wire.MissionCount(MAX_ITEMS + 1, MISSION), "b", 0.0) == [SendAck(R.NO_SPACE, MISSION)]
    assert st.on_count(wire.MissionCount(1, 9), "b", 0.0) == [SendAck(R.UNSUPPORTED, 9)]


def test_clear_and_count_zero_and_set_current():
    st = store()
    upload(st, [wp(0), wp(1), wp(2)])
    assert st.set_current(2) and st.current == 2
    assert not st.set_current(3) and st.current == 2
    assert upload(st, [wp(0, current=0), wp(1, current=1)])[-1] == SendCurrent(1)   # the item flagged current
    assert st.on_clear(wire.MissionClear(MISSION)) == [SendAck(R.ACCEPTED, 0), SendCurrent(0)]
    assert st.mission == [] and st.current == 0
    upload(st, [wp(0)])
    assert st.on_count(wire.MissionCount(0, MISSION), "gcs", 0.0) == [SendAck(R.ACCEPTED, 0), SendCurrent(0)]
    assert st.mission == []
    assert st.on_clear(wire.MissionClear(255))[0] == SendAck(R.ACCEPTED, 255)
    assert st.on_clear(wire.MissionClear(9)) == [SendAck(R.UNSUPPORTED, 9)]
