"""The px4 identity over the real link: real sitl-run processes on free ports, pymavlink clients.

Identity and streams; QGroundControl's wire behaviour scripted (SET_MODE #11 confirmed by
HEARTBEAT, takeoff sent disarmed followed by an arm, the mission, fence and rally lists and the
whole parameter list answered on connect); every mode, command, failsafe and mission path; bad
input (a mode the vehicle lacks, a NaN or out-of-range mission item, takeoff while crashed)
answered with the right MAV_RESULT or MAV_MISSION_RESULT and nothing changed; lockstep
bit-identical to the generic identity; the generic identity's old answers. Flights run at
``--speedup 4`` (sim time: the modes' timeouts and speeds are the same, the waits four times shorter).
"""
from __future__ import annotations

import math
import subprocess
import sys
import time

import pytest

from sitl import frames, wire
from sitl.px4 import Mode

pytestmark = pytest.mark.integration

M = wire.mavlink2
R = wire.Result
MR = wire.MissionResult
ORIGIN = (47.397742, 8.545594, 488.0)
HOLD, TAKEOFF, LAND, RTL, MISSION, OFFBOARD = (m.custom_mode for m in (Mode.HOLD, Mode.TAKEOFF, Mode.LAND, Mode.RTL,
                                                                       Mode.MISSION, Mode.OFFBOARD))
FAST = ("--speedup", "4", "--no-record")


# -- a small scripted ground station ----------------------------------------------------------------

def cmd(link, command: int, *params: float, timeout: float = 2.0) -> int:
    """COMMAND_LONG; its COMMAND_ACK's result."""
    return link.command(command, *params, timeout=timeout).result


def cmd_int(link, command: int, frame: int, x: int, y: int, z: float, *params: float) -> int:
    p = list(params) + [0.0] * (4 - len(params))
    link.send(link.mav.command_int_encode(1, 1, frame, command, 0, 0, *p, x, y, z).pack(link.mav))
    return link.wait("COMMAND_ACK", 2.0, lambda m: m.command == command).result


def set_mode(link, main: int, sub: int = 0) -> int:
    return cmd(link, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)


def heartbeat(link, timeout: float = 2.5, cond=None):
    return link.wait("HEARTBEAT", timeout, cond)


def wait_mode(link, custom_mode: int, timeout: float = 10.0):
    return heartbeat(link, timeout, lambda m: m.custom_mode == custom_mode)


def wait_state(link, cond, timeout: float):
    """The first LOCAL_POSITION_NED satisfying ``cond`` within ``timeout`` s."""
    return link.wait("LOCAL_POSITION_NED", timeout, cond)


def texts(msgs) -> list[str]:
    return [wire.decode_statustext(m) for m in msgs if m.get_type() == "STATUSTEXT"]


def item(seq: int, n: float, e: float, alt: float = 5.0, command: int = M.MAV_CMD_NAV_WAYPOINT,
         frame: int = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mission_type: int = 0, params=(0.0, math.nan, 0.0,
                                                                                         math.nan)):
    lat, lon, _ = frames.ned_to_geodetic(ORIGIN, n, e, 0.0)
    return dict(seq=seq, frame=frame, command=command, current=int(seq == 0), autocontinue=1, param1=params[0],
                param2=params[1], param3=params[2], param4=params[3], x=round(lat * 1e7), y=round(lon * 1e7),
                z=alt, mission_type=mission_type)


def upload(link, items: list[dict], mission_type: int = 0):
    """QGC's upload: MISSION_COUNT, an item per MISSION_REQUEST_INT; the MISSION_ACK's result."""
    link.drain()
    link.send(link.mav.mission_count_encode(1, 1, len(items), mission_type).pack(link.mav))
    while True:
        m = link.wait("MISSION_REQUEST_INT" if items else "MISSION_ACK", 2.0,
                      lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"))
        if m.get_type() == "MISSION_ACK":
            return m.type
        it = items[m.seq]
        link.send(link.mav.mission_item_int_encode(1, 1, **{k: v for k, v in it.items() if k != "seq"},
                                                   seq=it["seq"]).pack(link.mav))
        ack = link.recv(0.5)
        link._backlog = ack + link._backlog
        for x in ack:
            if x.get_type() == "MISSION_ACK":
                link._backlog.remove(x)
                return x.type


def download(link, mission_type: int = 0) -> list:
    link.drain()
    link.send(link.mav.mission_request_list_encode(1, 1, mission_type).pack(link.mav))
    n = link.wait("MISSION_COUNT", 2.0, lambda m: m.mission_type == mission_type).count
    out = []
    for seq in range(n):
        link.send(link.mav.mission_request_int_encode(1, 1, seq, mission_type).pack(link.mav))
        out.append(link.wait("MISSION_ITEM_INT", 2.0, lambda m: m.seq == seq))
    link.send(link.mav.mission_ack_encode(1, 1, 0, mission_type).pack(link.mav))
    return out


def takeoff(link, height: float = 5.0):
    assert cmd(link, M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, math.nan, math.nan, math.nan, ORIGIN[2] + height) == R.ACCEPTED
    if not wire.decode_heartbeat(heartbeat(link)).armed:
        assert cmd(link, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == R.ACCEPTED
    wait_mode(link, HOLD, 10.0)
    return wait_state(link, lambda m: abs(m.z + height) < 0.1 and abs(m.vz) < 0.05, 10.0)


# -- identity, lists, refusals (one vehicle, nothing flown) --------------------------------------

@pytest.fixture(scope="module")
def vehicle(sitl_module):
    return sitl_module("--no-record")


@pytest.fixture
def link(vehicle):
    lk = vehicle.link()
    yield lk
    lk.close()


def test_px4_identity_heartbeat_version_and_streams(link):
    hb = heartbeat(link)
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.custom_mode == HOLD == 0x03040000 and hb.base_mode == M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert cmd(link, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == R.ACCEPTED
    caps = link.wait("AUTOPILOT_VERSION").capabilities
    for bit in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_MISSION_INT, M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED, M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
                M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE, M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY):
        assert caps & bit, bit
    assert not caps & (M.MAV_PROTOCOL_CAPABILITY_FTP | M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                       | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT)       # not done: not claimed
    msgs = link.collect(2.2)
    kinds = {m.get_type() for m in msgs}
    assert {"MISSION_CURRENT", "EXTENDED_SYS_STATE", "HOME_POSITION", "SYS_STATUS"} <= kinds
    mc = next(m for m in msgs if m.get_type() == "MISSION_CURRENT")
    assert (mc.total, mc.mission_state, mc.mission_mode) == (0, M.MISSION_STATE_NO_MISSION, 2)
    ess = next(m for m in msgs if m.get_type() == "EXTENDED_SYS_STATE")
    assert ess.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    st = next(m for m in msgs if m.get_type() == "SYS_STATUS")
    xy = M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    assert st.onboard_control_sensors_present & xy and not st.onboard_control_sensors_enabled & xy   # not flying


def test_qgc_connect_lists_and_the_whole_parameter_list(link):
    for t in (0, 1, 2):                                 # QGC's initial connect: mission, fence, rally
        link.send(link.mav.mission_request_list_encode(1, 1, t).pack(link.mav))
        mc = link.wait("MISSION_COUNT", 2.0, lambda m, t=t: m.mission_type == t)
        assert mc.count == 0 and (mc.target_system, mc.target_component) == (255, 190)
    link.send(link.mav.param_request_list_encode(1, 1).pack(link.mav))
    seen = {}
    end = time.monotonic() + 5.0
    while time.monotonic() < end and (not seen or len(seen) < next(iter(seen.values())).param_count):
        for m in link.recv(0.1):
            if m.get_type() == "PARAM_VALUE":
                seen[m.param_index] = m
    count = next(iter(seen.values())).param_count
    assert sorted(seen) == list(range(count))                       # every index, once
    names = {wire.text_field(m.param_id) for m in seen.values()}
    assert {"MIS_TAKEOFF_ALT", "MPC_XY_CRUISE", "RTL_RETURN_ALT", "NAV_ACC_RAD", "COM_OF_LOSS_T", "COM_OBL_RC_ACT",
            "VEH_MASS", "SIM_SPEEDUP"} <= names
    assert all(m.param_type == M.MAV_PARAM_TYPE_REAL32 for m in seen.values())
    # MAVSDK's set_takeoff_altitude: PARAM_SET MIS_TAKEOFF_ALT, echoed; a bad value refused, unchanged
    link.send(link.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 7.0, M.MAV_PARAM_TYPE_REAL32).pack(link.mav))
    assert link.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == "MIS_TAKEOFF_ALT").param_value == 7.0
    link.send(link.mav.param_set_encode(1, 1, b"MPC_XY_CRUISE", 99.0, M.MAV_PARAM_TYPE_REAL32).pack(link.mav))
    assert link.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == "MPC_XY_CRUISE").param_value == 5.0
    link.send(link.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 2.5, M.MAV_PARAM_TYPE_REAL32).pack(link.mav))
    link.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == "MIS_TAKEOFF_ALT")


def test_a_mode_the_vehicle_lacks_and_impossible_commands_are_refused_unchanged(link):
    link.drain()
    link.send(link.mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 3, 0, 0, 0, 0, 0).pack(link.mav))
    msgs = link.collect(0.5)                                                     # POSCTL: denied, and said why
    assert [m.result for m in msgs if m.get_type() == "COMMAND_ACK"] == [R.DENIED]
    assert any("not a mode of this vehicle" in t for t in texts(msgs)), texts(msgs)
    assert set_mode(link, 2) == R.DENIED                                         # ALTCTL
    assert cmd(link, M.MAV_CMD_DO_SET_MODE, 0, 4, 3) == R.DENIED                 # no custom-mode flag
    link.send(link.mav.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3 << 16).pack(link.mav))
    assert cmd(link, M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == R.DENIED                 # landed
    assert cmd_int(link, M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 473978320, 85455940, 5.0,
                   -1, 1) == R.DENIED                                            # not flying
    assert cmd(link, M.MAV_CMD_MISSION_START, 0, 0) == R.DENIED                  # no mission
    assert set_mode(link, 6) == R.DENIED                                         # offboard without setpoints
    assert cmd(link, M.MAV_CMD_DO_CHANGE_SPEED, 1, 40.0) == R.DENIED             # beyond the speed limit
    msgs = link.collect(1.5)
    hbs = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    assert hbs and all(m.custom_mode == HOLD and not m.base_mode & 128 for m in hbs)     # nothing changed


def test_mission_protocol_over_the_link(link):
    good = [item(0, 10, 0), item(1, 10, 10), item(2, 0, 10)]
    assert upload(link, good) == MR.ACCEPTED
    got = download(link)
    assert [(m.seq, m.command, m.frame, m.x, m.y, m.z) for m in got] == \
        [(i["seq"], i["command"], i["frame"], i["x"], i["y"], i["z"]) for i in good]
    assert [m.current for m in got] == [1, 0, 0]
    # bad items: the right result, the stored mission unchanged
    for bad, result in [(dict(z=math.nan), MR.INVALID_PARAM7), (dict(x=95 * 10 ** 7), MR.INVALID_PARAM5_X),
                        (dict(x=round((ORIGIN[0] + 0.5) * 1e7)), MR.INVALID_PARAM5_X),
                        (dict(frame=M.MAV_FRAME_LOCAL_NED), MR.UNSUPPORTED_FRAME),
                        (dict(command=M.MAV_CMD_DO_JUMP), MR.UNSUPPORTED)]:
        assert upload(link, [item(0, 5, 5), {**item(1, 6, 6), **bad}]) == result, bad
        assert [m.x for m in download(link)] == [i["x"] for i in good]
    # fence and rally: their own lists
    fence = [item(i, 50 + i, 50, 0.0, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, M.MAV_FRAME_GLOBAL, 1,
                  (4, 0, 0, 0)) for i in range(4)]
    rally = [item(0, -20, 5, 10.0, M.MAV_CMD_NAV_RALLY_POINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 2)]
    assert upload(link, fence, 1) == MR.ACCEPTED and upload(link, rally, 2) == MR.ACCEPTED
    assert len(download(link, 1)) == 4 and len(download(link, 2)) == 1 and len(download(link)) == 3
    # set current, by message and by command
    link.send(link.mav.mission_set_current_encode(1, 1, 2).pack(link.mav))
    assert link.wait("MISSION_CURRENT", 2.0, lambda m: m.seq == 2).total == 3
    assert cmd(link, M.MAV_CMD_DO_SET_MISSION_CURRENT, 7) == R.DENIED
    assert cmd(link, M.MAV_CMD_DO_SET_MISSION_CURRENT, 1) == R.ACCEPTED
    # clear all
    link.send(link.mav.mission_clear_all_encode(1, 1, M.MAV_MISSION_TYPE_ALL).pack(link.mav))
    assert link.wait("MISSION_ACK", 2.0).type == MR.ACCEPTED
    assert [len(download(link, t)) for t in (0, 1, 2)] == [0, 0, 0]


# -- flights ------------------------------------------------------------------------------------------

def test_qgc_takeoff_disarmed_then_arm_set_mode_message_rtl_recorded(sitl, tmp_path):
    v = sitl("--speedup", "4")                                           # recording on
    link = v.link()
    assert cmd(link, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 50_000) == R.ACCEPTED
    link.send(link.mav.param_set_encode(1, 1, b"RTL_RETURN_ALT", 8.0, M.MAV_PARAM_TYPE_REAL32).pack(link.mav))
    link.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == "RTL_RETURN_ALT")
    # QGC's guided takeoff: NAV_TAKEOFF (AMSL) while disarmed, then an arm once it is accepted
    assert cmd(link, M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, math.nan, math.nan, math.nan, ORIGIN[2] + 6.0) == R.ACCEPTED
    hb = wait_mode(link, TAKEOFF, 2.5)
    assert not hb.base_mode & 128
    assert cmd(link, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == R.ACCEPTED
    link.wait("EXTENDED_SYS_STATE", 3.0, lambda m: m.landed_state == M.MAV_LANDED_STATE_TAKEOFF)
    wait_mode(link, HOLD, 10.0)
    s = wait_state(link, lambda m: abs(m.z + 6.0) < 0.1, 5.0)
    assert math.hypot(s.x, s.y) < 0.05
    link.wait("EXTENDED_SYS_STATE", 3.0, lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR)
    lat, lon, _ = frames.ned_to_geodetic(ORIGIN, 15.0, 0.0, 0.0)           # QGC's "go here"
    assert cmd_int(link, M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, round(lat * 1e7),
                   round(lon * 1e7), 6.0, -1, 1) == R.ACCEPTED
    wait_state(link, lambda m: abs(m.x - 15.0) < 0.2, 10.0)
    # QGC's mode menu: SET_MODE #11, no ACK, the HEARTBEAT confirms it at once
    link.drain()
    t0 = time.monotonic()
    link.send(link.mav.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | 128, RTL).pack(link.mav))
    wait_mode(link, RTL, 1.0)
    assert time.monotonic() - t0 < 0.5                                 # sent on the change, not at the 1 Hz tick
    high = wait_state(link, lambda m: m.z < -7.5, 10.0)                 # climbs toward RTL_RETURN_ALT 8 m ...
    assert high.x > 10.0                                                 # ... before flying home
    link.wait("EXTENDED_SYS_STATE", 15.0, lambda m: m.landed_state == M.MAV_LANDED_STATE_LANDING)
    hb = heartbeat(link, 15.0, lambda m: not m.base_mode & 128)         # landed, disarmed
    s = wait_state(link, lambda m: True, 1.0)
    assert s.z == 0.0 and math.hypot(s.x, s.y) < 2.0
    assert hb.system_status == M.MAV_STATE_STANDBY                      # not crashed
    assert v.stop() == 0
    (recording,) = v.log_dir.glob("*.mcap")
    info = subprocess.run([sys.executable, "-m", "gcs_tools.info", str(recording)], capture_output=True, text=True,
                          timeout=60)
    out = info.stdout
    assert info.returncode == 0, info.stderr
    for name in ("AUTO.TAKEOFF", "AUTO.LOITER", "AUTO.RTL"):
        assert name in out, out
    assert "mode changes: " in out and "landed" in out


def test_goto_by_command_int_and_command_long_change_speed_and_land(sitl):
    link = sitl(*FAST).link()
    takeoff(link, 5.0)
    lat, lon, _ = frames.ned_to_geodetic(ORIGIN, 10.0, 0.0, 0.0)
    # MAVSDK's goto_location: COMMAND_INT DO_REPOSITION, global frame, AMSL
    assert cmd_int(link, M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, round(lat * 1e7), round(lon * 1e7),
                   ORIGIN[2] + 5.0, -1, 1) == R.ACCEPTED
    s = wait_state(link, lambda m: math.dist((m.x, m.y, m.z), (10, 0, -5)) < 0.1 and abs(m.vx) < 0.05, 10.0)
    assert heartbeat(link).custom_mode == HOLD
    tgt = link.wait("POSITION_TARGET_LOCAL_NED", 1.0)
    assert (tgt.x, tgt.y, tgt.z) == pytest.approx((10.0, 0.0, -5.0), abs=0.02)     # 1e-7 deg on the wire
    control = (M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
               | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION)
    st = link.wait("SYS_STATUS", 2.0)
    assert st.onboard_control_sensors_enabled & control == control == st.onboard_control_sensors_health & control
    # DO_CHANGE_SPEED 2 m/s, then COMMAND_LONG DO_REPOSITION (lat/lon/alt in params 5-7, relative altitude unset)
    assert cmd(link, M.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0, -1) == R.ACCEPTED
    lat, lon, _ = frames.ned_to_geodetic(ORIGIN, 10.0, 8.0, 0.0)
    assert cmd(link, M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, lat, lon, ORIGIN[2] + 7.0) == R.ACCEPTED
    speeds = []
    end = time.monotonic() + 10.0
    while time.monotonic() < end:
        m = link.wait("LOCAL_POSITION_NED", 1.0)
        speeds.append(math.hypot(m.vx, m.vy))
        if math.dist((m.x, m.y, m.z), (10, 8, -7)) < 0.1:
            break
    assert math.dist((m.x, m.y, m.z), (10, 8, -7)) < 0.1 and max(speeds) <= 2.05
    # a reposition beyond the range or below the ground: DENIED, the point held
    assert cmd(link, M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, lat + 1.0, lon, ORIGIN[2] + 5.0) == R.DENIED
    assert cmd(link, M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, lat, lon, ORIGIN[2] - 3.0) == R.DENIED
    # NAV_LAND here: descends, touches down, disarms (COM_DISARM_LAND)
    assert cmd(link, M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, 0) == R.ACCEPTED
    wait_mode(link, LAND, 2.0)
    hb = heartbeat(link, 15.0, lambda m: not m.base_mode & 128)
    s = wait_state(link, lambda m: True, 1.0)
    assert s.z == 0.0 and math.dist((s.x, s.y), (10, 8)) < 0.2 and hb.system_status == M.MAV_STATE_STANDBY
    assert link.wait("EXTENDED_SYS_STATE", 3.0).landed_state == M.MAV_LANDED_STATE_ON_GROUND


def test_mission_flies_reporting_current_and_reached_then_holds(sitl):
    link = sitl(*FAST).link()
    assert upload(link, [item(0, 10, 0), item(1, 10, 10), item(2, 0, 10)]) == MR.ACCEPTED
    takeoff(link, 5.0)
    link.drain()
    assert cmd(link, M.MAV_CMD_MISSION_START, 0, 2) == R.ACCEPTED
    wait_mode(link, MISSION, 2.0)
    reached, currents = [], []
    end = time.monotonic() + 20.0
    while len(reached) < 3 and time.monotonic() < end:
        for m in link.recv(0.1):
            if m.get_type() == "MISSION_ITEM_REACHED":
                reached.append(m.seq)
            elif m.get_type() == "MISSION_CURRENT" and (not currents or currents[-1] != m.seq):
                currents.append(m.seq)
    assert reached == [0, 1, 2] and currents[:3] == [0, 1, 2]
    wait_mode(link, HOLD, 3.0)
    mc = link.wait("MISSION_CURRENT", 3.0)
    assert mc.mission_state == M.MISSION_STATE_COMPLETE and mc.total == 3
    s = wait_state(link, lambda m: math.hypot(m.vx, m.vy) < 0.05, 5.0)
    assert math.dist((s.x, s.y, s.z), (0, 10, -5)) < 0.2


def test_offboard_setpoints_and_offboard_loss(sitl):
    link = sitl(*FAST).link()
    takeoff(link, 5.0)

    def stream(msg, seconds):
        """``msg`` at 20 Hz for ``seconds``; what the vehicle sent meanwhile is dropped (the next
        read is fresh)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            link.send(msg.pack(link.mav))
            time.sleep(0.05)
        link.drain()

    pos = link.mav.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0x9F8, 4.0, -3.0, -8.0,
                                                        0, 0, 0, 0, 0, 0, 0.0, 0.0)
    stream(pos, 0.2)
    assert set_mode(link, 6) == R.ACCEPTED                           # MAVSDK's offboard.start()
    wait_mode(link, OFFBOARD, 1.0)
    stream(pos, 2.5)
    s = link.wait("LOCAL_POSITION_NED", 1.0)
    assert math.dist((s.x, s.y, s.z), (4, -3, -8)) < 0.1
    q = frames.quaternion_from_euler(frames.Euler(phi=0.1, theta=-0.05, psi=0.0))
    stream(link.mav.set_attitude_target_encode(0, 1, 1, 7, q, 0, 0, 0, 0.5), 0.4)
    a = link.wait("ATTITUDE", 1.0)
    assert (a.roll, a.pitch) == pytest.approx((0.1, -0.05), abs=2e-3)
    stream(link.mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 0.0, -0.3, 0, 0.5), 0.1)
    a = link.wait("ATTITUDE", 1.0)
    assert a.pitchspeed == pytest.approx(-0.3, abs=0.01)
    vel = link.mav.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0x9C7, 0, 0, 0,
                                                        0.0, 2.0, 0.0, 0, 0, 0, 0.0, 0.0)
    stream(vel, 1.5)
    s = link.wait("LOCAL_POSITION_NED", 1.0)
    assert s.vy == pytest.approx(2.0, abs=0.05)
    # the stream stops: COM_OF_LOSS_T (1 s of sim time) later the vehicle holds, announced
    link.drain()
    t0, seen, hb = time.monotonic(), [], None
    while hb is None and time.monotonic() - t0 < 2.0:
        msgs = link.recv(0.05)
        seen += msgs
        hb = next((m for m in msgs if m.get_type() == "HEARTBEAT" and m.custom_mode == HOLD), None)
    assert hb is not None and hb.base_mode & 128 and time.monotonic() - t0 < 1.0   # 1 s of sim time at x4
    assert any("FAILSAFE: offboard" in t and "HOLD" in t for t in texts(seen)), texts(seen)
    wait_state(link, lambda m: math.hypot(m.vx, m.vy) < 0.05, 5.0)                  # braked, holding
    # COM_OBL_RC_ACT 4: the same loss lands instead
    link.send(link.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", 4.0, M.MAV_PARAM_TYPE_REAL32).pack(link.mav))
    assert link.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == "COM_OBL_RC_ACT").param_value == 4.0
    stream(vel, 0.2)
    assert set_mode(link, 6) == R.ACCEPTED
    stream(vel, 0.5)
    wait_mode(link, LAND, 2.0)
    heartbeat(link, 20.0, lambda m: not m.base_mode & 128)


def test_takeoff_while_crashed_is_denied_and_a_reset_puts_offboard(sitl):
    link = sitl(*FAST).link()
    link.send(wire.encode_reset(link.mav, (0.0, 0.0, -6.0), 0.0))
    assert link.wait("COMMAND_ACK", 2.0).result == R.ACCEPTED
    assert wait_mode(link, OFFBOARD, 1.0).base_mode & 128             # the reset's OFFBOARD, under the coefficients
    end = time.monotonic() + 3.0
    while time.monotonic() < end:                                     # full descent: a crash
        link.send(wire.encode_coefficients(link.mav, 0, -1.0, 0.0, 0.0))
        time.sleep(0.05)
        if any(m.get_type() == "HEARTBEAT" and m.system_status == M.MAV_STATE_EMERGENCY for m in link.recv(0.0)):
            break
    hb = heartbeat(link, 2.0, lambda m: m.system_status == M.MAV_STATE_EMERGENCY)
    assert not hb.base_mode & 128
    assert cmd(link, M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, math.nan, math.nan, math.nan, math.nan) == R.DENIED
    assert set_mode(link, 4, 2) == R.DENIED and set_mode(link, 4, 6) == R.DENIED
    assert cmd(link, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == R.DENIED
    hb = heartbeat(link)
    assert hb.custom_mode == OFFBOARD and hb.system_status == M.MAV_STATE_EMERGENCY   # unchanged
    # coefficients fly in any armed mode: a reset, then HOLD, then a coefficient command takes over
    link.send(wire.encode_reset(link.mav, (0.0, 0.0, -10.0), 0.0))
    link.wait("COMMAND_ACK", 2.0)
    assert set_mode(link, 4, 3) == R.ACCEPTED
    wait_mode(link, HOLD, 1.0)
    link.send(wire.encode_coefficients(link.mav, 0, 0.2, 0.0, 0.0))
    wait_mode(link, OFFBOARD, 1.0)
    assert link.wait("ACTUATOR_CONTROL_TARGET", 1.0, lambda m: abs(m.controls[3] - 0.6) < 1e-6)


# -- lockstep and the generic identity -----------------------------------------------------------------

def _lockstep_states(link, steps: int) -> list[tuple]:
    link.send(wire.encode_reset(link.mav, (1.0, -2.0, -12.0), 0.3, (0.0, 0.0, -10.0)))
    link.wait("COMMAND_ACK", 2.0)
    lp = link.wait("LOCAL_POSITION_NED", 2.0)
    out = []
    for k in range(steps):
        c = (0.3 * math.sin(0.1 * k), 0.2 * math.cos(0.07 * k), -0.1)
        link.send(wire.encode_coefficients(link.mav, lp.time_boot_ms, *c))
        lp = link.wait("LOCAL_POSITION_NED", 2.0, lambda m, t=lp.time_boot_ms: m.time_boot_ms > t)
        out.append((lp.time_boot_ms, lp.x, lp.y, lp.z, lp.vx, lp.vy, lp.vz))
    return out


def test_lockstep_px4_is_bit_identical_to_generic_and_refuses_the_modes(sitl):
    px4 = sitl("--lockstep", "--no-record").link()
    generic = sitl("--lockstep", "--no-record", "--identity", "generic").link()
    a, b = _lockstep_states(px4, 150), _lockstep_states(generic, 150)
    assert a == b                                                     # float32 telemetry, bit for bit
    assert heartbeat(px4).custom_mode == OFFBOARD and heartbeat(generic).custom_mode == 0
    # the modes fly in real time: refused here, nothing changed
    assert cmd(px4, M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, math.nan, math.nan, math.nan, math.nan) == R.TEMPORARILY_REJECTED
    assert set_mode(px4, 4, 3) == R.TEMPORARILY_REJECTED and set_mode(px4, 6) == R.ACCEPTED
    t = px4.wait("LOCAL_POSITION_NED", 2.0).time_boot_ms
    px4.drain()
    px4.send(px4.mav.set_position_target_local_ned_encode(t, 1, 1, 1, 0x9C7, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0)
             .pack(px4.mav))
    msgs = px4.collect(0.5)
    assert {m.time_boot_ms for m in msgs if m.get_type() == "LOCAL_POSITION_NED"} == {t}   # no step: the state again
    assert any("lockstep" in x for x in texts(msgs)), texts(msgs)
    assert heartbeat(px4).custom_mode == OFFBOARD


def test_the_generic_identity_answers_as_before(sitl):
    link = sitl("--no-record", "--identity", "generic").link()
    hb = heartbeat(link)
    assert hb.autopilot == M.MAV_AUTOPILOT_GENERIC and hb.custom_mode == 0
    for command in (M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_DO_REPOSITION,
                    M.MAV_CMD_MISSION_START, M.MAV_CMD_DO_CHANGE_SPEED):
        assert cmd(link, command) == R.UNSUPPORTED
    link.send(link.mav.mission_count_encode(1, 1, 2, 0).pack(link.mav))
    assert not [m for m in link.collect(0.5) if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK")]   # ignored
    assert set_mode(link, 5) == R.ACCEPTED and heartbeat(link, 1.5, lambda m: m.custom_mode == 5)   # any value shown
    assert cmd(link, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_MISSION_CURRENT) == R.UNSUPPORTED
