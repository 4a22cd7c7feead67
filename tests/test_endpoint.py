"""sitl-run's MAVLink endpoint, over real UDP: identity, streams, answers, parameters, CLI (DESIGN §3)."""
from __future__ import annotations

import collections
import math
import signal
import socket
import struct
import time
from importlib import resources

import pytest
import yaml

from sitl import config, wire
from pymavlink.dialects.v20 import common as mavlink2
from conftest import free_udp_port

ARCHITECTURE_PARAMS = [
    "VEH_MASS", "VEH_G", "VEH_ARM_L", "VEH_IXX", "VEH_IYY", "VEH_IZZ", "VEH_KT", "VEH_KMT", "VEH_W_MAX",
    "VEH_T_MIN", "VEH_T_MAX", "VEH_MX_MAX", "VEH_MY_MAX", "VEH_VX_MAX", "VEH_VY_MAX", "VEH_VZ_MAX",
    "SIM_CTRL_MS", "SIM_SUBSTEPS", "SIM_INTEGRATOR", "SIM_LOCKSTEP", "SIM_SPEEDUP", "SIM_COEF_MODE",
    "SIM_FS_TIMEOUT", "SIM_FS_ACTION", "SIM_CRASH_SPD", "SIM_RST_RATE", "SIM_TGT_RADIUS"]


def f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def shipped(name: str) -> dict:
    return yaml.safe_load((resources.files("sitl") / "configs" / name).read_text())


@pytest.fixture(scope="module")
def vehicle(sitl_module):
    """One real-time sitl-run shared by the read-mostly tests of this module: the generic identity,
    the vehicle as it was before the autopilot face (the px4 identity's counterparts of these
    tests are in tests/test_autopilot_link.py)."""
    return sitl_module("--no-record", "--identity", "generic")


@pytest.fixture
def link(vehicle):
    lk = vehicle.link()
    yield lk
    lk.close()


def statustexts(msgs) -> list[str]:
    return [wire.decode_statustext(m) for m in msgs if m.get_type() == "STATUSTEXT"]


# -- identity and streams --------------------------------------------------------------------

def test_heartbeat_identity(link):
    hb = link.wait("HEARTBEAT", 2.0)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.type == mavlink2.MAV_TYPE_QUADROTOR and hb.autopilot == mavlink2.MAV_AUTOPILOT_GENERIC
    assert hb.base_mode == mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED        # disarmed at start
    assert hb.system_status == mavlink2.MAV_STATE_STANDBY and hb.mavlink_version == 3
    assert hb.get_header().mlen and hb._msgbuf[0] == 0xFD                     # MAVLink 2 frame


def test_default_streams_and_rates(link):
    msgs = link.collect(2.0)
    n = collections.Counter(m.get_type() for m in msgs)
    for name in ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
                 "POSITION_TARGET_LOCAL_NED", "ACTUATOR_CONTROL_TARGET"):
        assert 28 <= n[name] <= 44, (name, n[name])                         # 20 Hz x 2 s
    for name in ("HEARTBEAT", "SYS_STATUS", "HOME_POSITION", "EXTENDED_SYS_STATE", "SYSTEM_TIME"):
        assert 1 <= n[name] <= 3, (name, n[name])                           # 1 Hz
    sim = shipped("sim.yaml")["sim"]
    gp = next(m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT")
    assert gp.lat == round(sim["origin_lat_deg"] * 1e7) and gp.lon == round(sim["origin_lon_deg"] * 1e7)
    assert gp.relative_alt == 0 and gp.alt == round(sim["origin_alt_m"] * 1000)   # resting at home
    home = next(m for m in msgs if m.get_type() == "HOME_POSITION")
    assert (home.latitude, home.longitude) == (gp.lat, gp.lon)
    tgt = next(m for m in msgs if m.get_type() == "POSITION_TARGET_LOCAL_NED")
    assert [tgt.x, tgt.y, tgt.z] == sim["target_ned_m"] and tgt.coordinate_frame == mavlink2.MAV_FRAME_LOCAL_NED
    ess = next(m for m in msgs if m.get_type() == "EXTENDED_SYS_STATE")
    assert ess.landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND
    st = next(m for m in msgs if m.get_type() == "SYS_STATUS")
    for bit in (mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO, mavlink2.MAV_SYS_STATUS_SENSOR_GPS, mavlink2.MAV_SYS_STATUS_PREARM_CHECK):
        assert st.onboard_control_sensors_present & st.onboard_control_sensors_enabled & st.onboard_control_sensors_health & bit
    assert not st.onboard_control_sensors_present & mavlink2.MAV_SYS_STATUS_SENSOR_BATTERY   # no battery model
    assert not st.onboard_control_sensors_enabled & mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS  # disarmed
    st_time = next(m for m in msgs if m.get_type() == "SYSTEM_TIME")
    assert abs(st_time.time_unix_usec / 1e6 - time.time()) < 5


def test_set_message_interval_is_per_peer_and_capped(vehicle, link):
    other = vehicle.link()
    ack = link.command(wire.CMD_SET_MESSAGE_INTERVAL, 30, 10_000)           # ATTITUDE at 100 Hz: capped to 50
    assert ack.result == wire.Result.ACCEPTED
    ack = link.command(wire.CMD_SET_MESSAGE_INTERVAL, 32, -1)               # LOCAL_POSITION_NED off
    assert ack.result == wire.Result.ACCEPTED
    link.drain()
    mine = link.collect(1.0)
    other.drain()
    theirs = other.collect(1.0)
    n, m = collections.Counter(x.get_type() for x in mine), collections.Counter(x.get_type() for x in theirs)
    assert 38 <= n["ATTITUDE"] <= 55 and n["LOCAL_POSITION_NED"] == 0
    assert 14 <= m["ATTITUDE"] <= 24 and 14 <= m["LOCAL_POSITION_NED"] <= 24      # the other peer keeps defaults
    link.send(link.mav.command_long_encode(1, 1, wire.CMD_GET_MESSAGE_INTERVAL, 0, 30, 0, 0, 0, 0, 0, 0).pack(link.mav))
    assert link.wait("MESSAGE_INTERVAL", 1.0, lambda x: x.message_id == 30).interval_us == 20_000
    assert link.command(wire.CMD_SET_MESSAGE_INTERVAL, 32, 0).result == wire.Result.ACCEPTED   # default again
    link.drain()
    assert 14 <= collections.Counter(x.get_type() for x in link.collect(1.0))["LOCAL_POSITION_NED"] <= 24
    assert link.command(wire.CMD_SET_MESSAGE_INTERVAL, 0, -1).result == wire.Result.DENIED        # HEARTBEAT always
    assert link.command(wire.CMD_SET_MESSAGE_INTERVAL, 24, 100_000).result == wire.Result.DENIED  # not streamed
    other.close()


# -- answers ---------------------------------------------------------------------------------

@pytest.mark.parametrize("command,params,result", [
    (wire.CMD_REQUEST_MESSAGE, (148,), wire.Result.ACCEPTED),
    (wire.CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,), wire.Result.ACCEPTED),
    (wire.CMD_GET_HOME_POSITION, (), wire.Result.ACCEPTED),
    (wire.CMD_REQUEST_MESSAGE, (31,), wire.Result.ACCEPTED),                   # a streamed message
    (wire.CMD_REQUEST_MESSAGE, (397,), wire.Result.UNSUPPORTED),               # COMPONENT_METADATA: not here
    (wire.CMD_DO_SET_MODE, (1, 4), wire.Result.ACCEPTED),
    (mavlink2.MAV_CMD_NAV_TAKEOFF, (), wire.Result.UNSUPPORTED),
    (mavlink2.MAV_CMD_DO_LAND_START, (), wire.Result.UNSUPPORTED),
    (mavlink2.MAV_CMD_DO_REPOSITION, (), wire.Result.UNSUPPORTED),
    (777, (), wire.Result.UNSUPPORTED),                                        # no such command
    (wire.MAV_CMD_RESET, (math.nan, 0, -5, 0), wire.Result.DENIED),
    (wire.CMD_ARM_DISARM, (0,), wire.Result.ACCEPTED),                          # disarm while disarmed
])
def test_every_command_is_acked_within_half_a_second(link, command, params, result):
    t0 = time.monotonic()
    ack = link.command(command, *params, timeout=0.5)
    assert time.monotonic() - t0 < 0.5
    assert ack.result == result
    assert (ack.target_system, ack.target_component) == (255, 190)           # the sender
    assert (ack.get_srcSystem(), ack.get_srcComponent()) == (1, 1)


def test_command_int_is_acked(link):
    link.send(link.mav.command_int_encode(1, 1, 0, 777, 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(link.mav))
    assert link.wait("COMMAND_ACK", 0.5, lambda m: m.command == 777).result == wire.Result.UNSUPPORTED
    link.send(link.mav.command_int_encode(1, 1, 0, wire.CMD_REQUEST_MESSAGE, 0, 0, 242, 0, 0, 0, 0, 0, 0).pack(link.mav))
    assert link.wait("COMMAND_ACK", 0.5, lambda m: m.command == wire.CMD_REQUEST_MESSAGE).result == wire.Result.ACCEPTED
    assert link.wait("HOME_POSITION", 0.5)


def test_autopilot_version_follows_its_ack(link):
    link.send(link.mav.command_long_encode(1, 1, wire.CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0).pack(link.mav))
    first = link.wait("COMMAND_ACK", 1.0)
    av = link.wait("AUTOPILOT_VERSION", 0.5)
    assert first.result == wire.Result.ACCEPTED
    caps = mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT \
        | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    assert av.capabilities & caps == caps
    assert not av.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert av.uid == 1 and av.flight_sw_version & 0xFF == 255


def test_set_mode_shows_in_the_heartbeat(link):
    assert link.command(wire.CMD_DO_SET_MODE, 1, 5).result == wire.Result.ACCEPTED
    hb = link.wait("HEARTBEAT", 0.3)                                          # sent at once, not at the next second
    assert hb.custom_mode == 5 and hb.base_mode & 1
    assert link.command(wire.CMD_DO_SET_MODE, 1, 0).result == wire.Result.ACCEPTED


def test_parameters_list_read_set(link):
    link.send(link.mav.param_request_list_encode(1, 1).pack(link.mav))
    seen = {}
    end = time.monotonic() + 3.0
    while len(seen) < len(ARCHITECTURE_PARAMS) and time.monotonic() < end:
        for m in link.recv(0.1):
            if m.get_type() == "PARAM_VALUE":
                seen[m.param_index] = m
    assert sorted(seen) == list(range(len(ARCHITECTURE_PARAMS)))             # distinct indices 0..n-1
    assert all(m.param_count == len(ARCHITECTURE_PARAMS) for m in seen.values())
    assert all(m.param_type == mavlink2.MAV_PARAM_TYPE_REAL32 for m in seen.values())
    by_name = {m.param_id: m for m in seen.values()}
    assert sorted(by_name) == sorted(ARCHITECTURE_PARAMS)
    veh, sim = shipped("vehicle.yaml")["vehicle"], shipped("sim.yaml")["sim"]
    assert by_name["VEH_MASS"].param_value == f32(veh["mass_kg"])
    assert by_name["VEH_T_MAX"].param_value == f32(veh["T_max_N"])
    assert by_name["SIM_CTRL_MS"].param_value == sim["physics"]["control_period_ms"]
    assert by_name["SIM_LOCKSTEP"].param_value == 0.0 and by_name["SIM_COEF_MODE"].param_value == 1.0
    assert by_name["SIM_RST_RATE"].param_value == sim["reset_rate_max_rad_s"]

    link.send(wire.encode_param_read(link.mav, "VEH_VZ_MAX"))
    assert link.wait("PARAM_VALUE", 1.0).param_value == f32(veh["v_max_z_mps"])
    i = by_name["SIM_TGT_RADIUS"].param_index
    link.send(link.mav.param_request_read_encode(1, 1, b"", i).pack(link.mav))
    assert link.wait("PARAM_VALUE", 1.0).param_id == "SIM_TGT_RADIUS"

    link.send(link.mav.param_set_encode(1, 1, b"SIM_TGT_RADIUS", 0.75, mavlink2.MAV_PARAM_TYPE_REAL32).pack(link.mav))
    echo = link.wait("PARAM_VALUE", 1.0)
    assert (echo.param_id, echo.param_value, echo.param_index) == ("SIM_TGT_RADIUS", 0.75, i)
    link.send(wire.encode_param_read(link.mav, "SIM_TGT_RADIUS"))
    assert link.wait("PARAM_VALUE", 1.0).param_value == 0.75
    link.send(link.mav.param_set_encode(1, 1, b"SIM_TGT_RADIUS", sim["target_radius_m"], 9).pack(link.mav))
    link.wait("PARAM_VALUE", 1.0)


@pytest.mark.parametrize("name,value,why", [("VEH_MASS", 3.0, "read-only"), ("SIM_LOCKSTEP", 1.0, "read-only"),
                                            ("SIM_FS_ACTION", 5.0, "SIM_FS_ACTION"), ("SIM_SPEEDUP", -1.0, "SIM_SPEEDUP")])
def test_refused_param_set_echoes_the_unchanged_value(link, name, value, why):
    link.send(wire.encode_param_read(link.mav, name))
    before = link.wait("PARAM_VALUE", 1.0).param_value
    link.send(link.mav.param_set_encode(1, 1, name.encode(), value, 9).pack(link.mav))
    echo = link.wait("PARAM_VALUE", 1.0)
    assert (echo.param_id, echo.param_value) == (name, before)
    text = wire.decode_statustext(link.wait("STATUSTEXT", 1.0))
    assert "PARAM_SET refused" in text and why in text


def test_ftp_is_refused_with_a_nak(link):
    payload = [0] * 251
    payload[0], payload[3], payload[4] = 5, 4, 1                       # seq 5, OpenFileRO, size 1
    link.send(link.mav.file_transfer_protocol_encode(0, 1, 1, payload).pack(link.mav))
    p = link.wait("FILE_TRANSFER_PROTOCOL", 1.0).payload
    assert (p[0], p[3], p[4], p[5], p[12]) == (6, 129, 1, 4, 10)


def test_mission_list_is_empty_and_ping_is_ignored(link):
    link.send(link.mav.ping_encode(1, 0, 0, 0).pack(link.mav))
    link.send(link.mav.mission_request_list_encode(1, 1, 0).pack(link.mav))
    mc = link.wait("MISSION_COUNT", 1.0)
    assert mc.count == 0 and (mc.target_system, mc.target_component) == (255, 190)


def test_timesync_answers_requests(link):
    link.send(link.mav.timesync_encode(0, 123456789).pack(link.mav))
    ts = link.wait("TIMESYNC", 1.0)
    assert ts.ts1 == 123456789 and ts.tc1 > 0                           # our clock: sim time, ns
    link.send(link.mav.timesync_encode(5, 6).pack(link.mav))           # a reply: not answered
    with pytest.raises(AssertionError):
        link.wait("TIMESYNC", 0.3)


def test_commands_for_another_system_or_component_are_ignored(link):
    for target in ((2, 1), (1, 2)):
        link.send(link.mav.command_long_encode(*target, wire.CMD_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(link.mav))
        with pytest.raises(AssertionError):
            link.wait("COMMAND_ACK", 0.3)
    assert not wire.decode_heartbeat(link.wait("HEARTBEAT", 1.5)).armed
    ack = link.command(wire.CMD_REQUEST_MESSAGE, 148, target=(0, 0))    # broadcast is ours
    assert ack.result == wire.Result.ACCEPTED


# -- arming and flights ------------------------------------------------------------------------

def test_arm_and_disarm_update_the_heartbeat_at_once(sitl):
    v = sitl("--no-record")
    link = v.link()
    link.wait("HEARTBEAT", 1.5)                        # just after one: the next periodic is ~1 s away
    assert link.command(wire.CMD_ARM_DISARM, 1).result == wire.Result.ACCEPTED
    msgs = link.collect(0.3)
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    assert hb and wire.decode_heartbeat(hb[0]).armed and hb[0].system_status == mavlink2.MAV_STATE_ACTIVE
    assert "FLT 1 START" in statustexts(msgs)
    assert link.command(wire.CMD_ARM_DISARM, 0).result == wire.Result.ACCEPTED
    msgs = link.collect(0.3)
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    assert hb and not wire.decode_heartbeat(hb[0]).armed
    end = [wire.parse_flight_event(t) for t in statustexts(msgs) if t.startswith("FLT")]
    assert end and end[0].kind == "end" and end[0].reason == "disarm" and end[0].flight == 1
    sim = shipped("sim.yaml")["sim"]
    assert end[0].final_distance_m == pytest.approx(math.dist((0, 0, 0), sim["target_ned_m"]), abs=0.01)


# -- processes, CLI --------------------------------------------------------------------------

def test_instance_sets_port_and_sysid(sitl):
    instance = 211                                     # port 16660: away from anything conventional
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind(("127.0.0.1", 14550 + 10 * instance))
        except OSError:
            pytest.skip("instance port busy")
    v = sitl("--instance", str(instance), "--no-record")
    assert v.port == 16660
    hb = v.link().wait("HEARTBEAT", 2.0)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (212, 1)


@pytest.mark.parametrize("text,key", [
    ("sim:\n  bogus_key: 1\n", "sim.bogus_key"),
    ("vehicle:\n  mass_kg: -2\n", "vehicle.mass_kg"),
    ("sim:\n  physics:\n    integrator: euler\n", "sim.physics.integrator"),
    ("sim:\n  stream_rate_hz: 500\n", "sim.stream_rate_hz"),
    ("agent:\n  gamma: 0.9\n", "agent"),
    ("sim:\n  target_ned_m: [3.0, 4.0\n", "invalid YAML (line 3, column 1)"),
])
def test_bad_config_exits_2_naming_the_key(sitl, tmp_path, text, key):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    v = sitl("--config", str(cfg), wait=False)
    assert v.proc.wait(20) == 2
    err = v.stderr()
    assert key in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_shipped_files_parse_as_pyyaml_parses_them_and_each_call_gets_its_own_copy():
    for package, name in (("sitl", "vehicle.yaml"), ("sitl", "sim.yaml"), ("agent", "task.yaml")):
        text = (resources.files(package) / "configs" / name).read_text()
        assert config.parse_yaml(text) == yaml.safe_load(text)       # libyaml or not: the same data
        first = config.shipped_yaml(package, name)
        first[next(iter(first))] = "changed by a caller"
        assert config.shipped_yaml(package, name) == yaml.safe_load(text)


def test_config_file_overrides_keys(sitl, tmp_path):
    cfg = tmp_path / "ok.yaml"
    cfg.write_text("sim:\n  target_ned_m: [3.0, 4.0, -7.0]\n  physics:\n    integrator: bdf5\nvehicle:\n  mass_kg: 1.4\n")
    link = sitl("--config", str(cfg), "--no-record").link()
    tgt = link.wait("POSITION_TARGET_LOCAL_NED", 1.0)
    assert (tgt.x, tgt.y, tgt.z) == (3.0, 4.0, -7.0)
    link.send(wire.encode_param_read(link.mav, "SIM_INTEGRATOR"))
    assert link.wait("PARAM_VALUE", 1.0).param_value == 1.0
    link.send(wire.encode_param_read(link.mav, "VEH_MASS"))
    assert link.wait("PARAM_VALUE", 1.0).param_value == f32(1.4)


def test_shutdown_announces_summarizes_and_finishes_the_recording(sitl):
    v = sitl()                                          # recording on (the default)
    link = v.link()
    link.send(b"\x00 not mavlink")
    link.send(wire.encode_reset(link.mav, (0, 0, -5), 0.0))
    link.wait("COMMAND_ACK", 1.0)
    link.drain()
    v.proc.send_signal(signal.SIGTERM)
    texts = statustexts(link.collect(1.5))
    assert any(t.startswith("FLT 1 END shutdown") for t in texts)
    assert any(t.startswith("sitl stopping: dropped 1") for t in texts)
    assert v.proc.wait(10) == 0
    last = v.stderr().strip().splitlines()[-1]
    assert "stopped:" in last and "dropped 1 (malformed 1" in last
    files = sorted(p.name for p in v.log_dir.iterdir())
    assert len(files) == 1 and files[0].startswith("sitl-") and files[0].endswith("-i0.mcap")


def test_silent_peers_are_dropped(sitl, tmp_path):
    cfg = tmp_path / "fast.yaml"
    cfg.write_text("sim:\n  peer_timeout_s: 1.0\n")
    v = sitl("--config", str(cfg), "--no-record")
    link = v.link()
    assert link.collect(0.5)
    time.sleep(1.2)
    link.drain()
    assert link.collect(0.5) == []
    assert "dropped (silent" in v.stderr()


def test_out_pushes_telemetry_to_a_listening_station(sitl):
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(5.0)
    port = gcs.getsockname()[1]
    sitl("--out", f"127.0.0.1:{port}", "--no-record", wait=False)
    mav = mavlink2.MAVLink(None)
    types_seen = set()
    end = time.monotonic() + 8
    while not {"HEARTBEAT", "LOCAL_POSITION_NED"} <= types_seen and time.monotonic() < end:
        data, _ = gcs.recvfrom(65535)
        types_seen |= {m.get_type() for m in mav.parse_buffer(data) or []}
    gcs.close()
    assert {"HEARTBEAT", "LOCAL_POSITION_NED"} <= types_seen


def test_binding_a_non_loopback_address_is_logged(sitl):
    port = free_udp_port()
    v = sitl("--bind", "0.0.0.0", "--no-record", port=port)
    assert "WARNING: binding 0.0.0.0" in v.stderr()


def test_a_busy_port_exits_1_with_one_line(sitl):
    first = sitl("--no-record")
    second = sitl("--no-record", port=first.port, wait=False)
    assert second.proc.wait(20) == 1
    assert f"cannot bind udp 127.0.0.1:{first.port}" in second.stderr() and "Traceback" not in second.stderr()
