"""The vehicle's hand-built frames (sitl.wire.Encoder, one struct call each) equal, byte for byte,
pymavlink's keyword-built ``*_encode(...).pack()`` of the same message: the fast path is proved
against the reference, field by field and name by name."""
from __future__ import annotations

import math
import types

import pytest

from sitl import frames, wire

M = wire.mavlink2
SYSID, COMPID = 7, 1
S = types.SimpleNamespace(x=1.25, y=-2.5, z=-10.75, x_dot=0.5, y_dot=-0.25, z_dot=1.5, theta=0.1, phi=-0.2,
                          psi=2.9, P=0.01, Q=-0.02, R=0.03)
T_US = 123_456_000
ORIGIN = (47.397742, 8.545594, 488.0)
FTP = wire.FtpRequest(seq=41, session=2, opcode=4)
SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
           | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_EXTERNAL_GROUND_TRUTH)
CONTROL = M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL


ITEM = wire.MissionItem(2, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 1, 1, 0.5, 2.0, 0.0, math.nan,
                        47.397832, 8.545681, 12.5, 0)


def ftp_nak_payload() -> list[int]:
    p = [0] * 251
    p[0], p[1] = 42, 0                      # seq + 1
    p[2], p[3], p[4], p[5] = 2, 129, 1, 4   # session, NAK, size 1, req_opcode
    p[12] = 10                              # FileNotFound
    return p


def lat_lon_alt():
    lat, lon, alt = frames.ned_to_geodetic(ORIGIN, S.x, S.y, S.z)
    return round(lat * 1e7), round(lon * 1e7), round(alt * 1000)


# (Encoder call, pymavlink keyword call): each builds the same message
CASES = {
    "heartbeat": (lambda e: e.heartbeat(True, 5, wire.SystemStatus.ACTIVE),
                  lambda m: m.heartbeat_encode(type=M.MAV_TYPE_QUADROTOR, autopilot=M.MAV_AUTOPILOT_GENERIC,
                                               base_mode=M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED,
                                               custom_mode=5, system_status=M.MAV_STATE_ACTIVE, mavlink_version=3)),
    "local_position": (lambda e: e.local_position(T_US, S),
                       lambda m: m.local_position_ned_encode(time_boot_ms=123456, x=S.x, y=S.y, z=S.z, vx=S.x_dot,
                                                             vy=S.y_dot, vz=S.z_dot)),
    "attitude": (lambda e: e.attitude(T_US, S),
                 lambda m: m.attitude_encode(time_boot_ms=123456, roll=S.phi, pitch=S.theta, yaw=S.psi,
                                             rollspeed=S.P, pitchspeed=S.Q, yawspeed=S.R)),
    "attitude_quaternion": (lambda e: e.attitude_quaternion(T_US, S),
                            lambda m: m.attitude_quaternion_encode(
                                123456, *frames.quaternion_from_euler(frames.Euler(phi=S.phi, theta=S.theta, psi=S.psi)), rollspeed=S.P,
                                pitchspeed=S.Q, yawspeed=S.R, repr_offset_q=[0.0] * 4)),
    "global_position": (lambda e: e.global_position(T_US, S, ORIGIN),
                        lambda m: m.global_position_int_encode(
                            time_boot_ms=123456, lat=lat_lon_alt()[0], lon=lat_lon_alt()[1], alt=lat_lon_alt()[2],
                            relative_alt=10750, vx=50, vy=-25, vz=150, hdg=round(math.degrees(S.psi) * 100))),
    "position_target": (lambda e: e.position_target(T_US, (3.0, 4.0, -30.0)),
                        lambda m: m.position_target_local_ned_encode(
                            time_boot_ms=123456, coordinate_frame=M.MAV_FRAME_LOCAL_NED,
                            type_mask=0b110111111000, x=3.0, y=4.0, z=-30.0, vx=0, vy=0, vz=0, afx=0, afy=0, afz=0,
                            yaw=0, yaw_rate=0)),
    "actuator_target": (lambda e: e.actuator_target(T_US, 0.5, -0.25, 0.125),
                        lambda m: m.actuator_control_target_encode(time_usec=T_US, group_mlx=0,
                                                                   controls=[0.125, -0.25, 0, 0.75, 0, 0, 0, 0])),
    "sys_status": (lambda e: e.sys_status(True, False, True, 420, 12, 3, (1, 2, 3, 4)),
                   lambda m: m.sys_status_encode(
                       onboard_control_sensors_present=SENSORS | M.MAV_SYS_STATUS_PREARM_CHECK
                       | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | CONTROL,
                       onboard_control_sensors_enabled=SENSORS | M.MAV_SYS_STATUS_PREARM_CHECK
                       | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | CONTROL,
                       onboard_control_sensors_health=SENSORS | CONTROL | M.MAV_SYS_STATUS_GEOFENCE
                       | M.MAV_SYS_STATUS_PREARM_CHECK | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS,
                       load=420, voltage_battery=0xFFFF, current_battery=-1, battery_remaining=-1, drop_rate_comm=12,
                       errors_comm=3, errors_count1=1, errors_count2=2, errors_count3=3, errors_count4=4,
                       onboard_control_sensors_present_extended=0, onboard_control_sensors_enabled_extended=0,
                       onboard_control_sensors_health_extended=0)),
    "home_position": (lambda e: e.home_position(T_US, ORIGIN),
                      lambda m: m.home_position_encode(latitude=473977420, longitude=85455940, altitude=488000,
                                                       x=0, y=0, z=0, q=[1, 0, 0, 0], approach_x=0, approach_y=0,
                                                       approach_z=0, time_usec=T_US)),
    "extended_sys_state": (lambda e: e.extended_sys_state(True),
                           lambda m: m.extended_sys_state_encode(vtol_state=M.MAV_VTOL_STATE_UNDEFINED,
                                                                 landed_state=M.MAV_LANDED_STATE_ON_GROUND)),
    "system_time": (lambda e: e.system_time(1_700_000_000_123_456, T_US),
                    lambda m: m.system_time_encode(time_unix_usec=1_700_000_000_123_456, time_boot_ms=123456)),
    "command_ack": (lambda e: e.command_ack(31011, wire.Result.DENIED, (255, 190)),
                    lambda m: m.command_ack_encode(command=31011, result=M.MAV_RESULT_DENIED, progress=0,
                                                   result_param2=0, target_system=255, target_component=190)),
    "autopilot_version": (lambda e: e.autopilot_version(0x000100FF, 7),
                          lambda m: m.autopilot_version_encode(
                              capabilities=wire.CAPABILITIES, flight_sw_version=0x000100FF, middleware_sw_version=0,
                              os_sw_version=0, board_version=0, flight_custom_version=[0] * 8,
                              middleware_custom_version=[0] * 8, os_custom_version=[0] * 8, vendor_id=0,
                              product_id=0, uid=7, uid2=[0] * 18)),
    "param_value": (lambda e: e.param_value("VEH_MASS", 1.5, 3, 27),
                    lambda m: m.param_value_encode(param_id=b"VEH_MASS", param_value=1.5,
                                                   param_type=M.MAV_PARAM_TYPE_REAL32, param_count=27, param_index=3)),
    "timesync": (lambda e: e.timesync(5_000_000, 42),
                 lambda m: m.timesync_encode(tc1=5_000_000, ts1=42)),
    "ftp_nak": (lambda e: e.ftp_nak(FTP, (255, 190)),
                lambda m: m.file_transfer_protocol_encode(target_network=0, target_system=255, target_component=190,
                                                          payload=ftp_nak_payload())),
    "mission_count": (lambda e: e.mission_count(0, (255, 190)),
                      lambda m: m.mission_count_encode(target_system=255, target_component=190, count=0,
                                                       mission_type=0)),
    "message_interval": (lambda e: e.message_interval(30, 50_000),
                         lambda m: m.message_interval_encode(message_id=30, interval_us=50_000)),
    "mission_request_int": (lambda e: e.mission_request_int(4, 1, (255, 190)),
                            lambda m: m.mission_request_int_encode(target_system=255, target_component=190, seq=4,
                                                                   mission_type=1)),
    "mission_ack": (lambda e: e.mission_ack(wire.MissionResult.INVALID_PARAM7, 0, (255, 190)),
                    lambda m: m.mission_ack_encode(target_system=255, target_component=190,
                                                   type=M.MAV_MISSION_INVALID_PARAM7, mission_type=0)),
    "mission_item_int": (lambda e: e.mission_item_int(ITEM, (255, 190)),
                         lambda m: m.mission_item_int_encode(
                             target_system=255, target_component=190, seq=2, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                             command=M.MAV_CMD_NAV_WAYPOINT, current=1, autocontinue=1, param1=0.5, param2=2.0,
                             param3=0.0, param4=math.nan, x=473978320, y=85456810, z=12.5, mission_type=0)),
    "mission_current": (lambda e: e.mission_current(2, 3, wire.MissionState.ACTIVE, True),
                        lambda m: m.mission_current_encode(seq=2, total=3, mission_state=M.MISSION_STATE_ACTIVE,
                                                           mission_mode=1)),
    "mission_item_reached": (lambda e: e.mission_item_reached(2), lambda m: m.mission_item_reached_encode(seq=2)),
    "statustext": (lambda e: e.statustext(wire.Severity.WARNING, "short text")[0],
                   lambda m: m.statustext_encode(severity=M.MAV_SEVERITY_WARNING, text=b"short text", id=0,
                                                 chunk_seq=0)),
}


def test_every_encoder_method_is_covered():
    methods = {n for n in vars(wire.Encoder) if not n.startswith("_")}
    # state_frames: the three below, in one call; state_frames_many: state_frames of many vehicles
    # (byte for byte against state_frames in tests/test_batch_physics.py)
    assert methods == set(CASES) | {"state_frames", "state_frames_many"}


def test_state_frames_are_the_three_state_messages_in_turn():
    one, three = wire.Encoder(SYSID, COMPID), wire.Encoder(SYSID, COMPID)
    for _ in range(2):
        assert one.state_frames(T_US, S) == [three.local_position(T_US, S), three.attitude(T_US, S),
                                             three.attitude_quaternion(T_US, S)]


@pytest.mark.parametrize("name", sorted(CASES))
def test_encoder_bytes_equal_pymavlink(name):
    ours, reference = CASES[name]
    enc = wire.Encoder(SYSID, COMPID)
    mav = M.MAVLink(None, SYSID, COMPID)
    for seq in (0, 1, 2):                        # the sequence number counts per encoder
        frame = ours(enc)
        mav.seq = seq
        assert frame == reference(mav).pack(mav), name


# The autopilot face's variants of the streamed and answered messages (--identity px4)
VARIANTS = {
    "heartbeat px4": (lambda e: e.heartbeat(False, 0x03040000, wire.SystemStatus.STANDBY, wire.AUTOPILOT_PX4),
                      lambda m: m.heartbeat_encode(type=M.MAV_TYPE_QUADROTOR, autopilot=M.MAV_AUTOPILOT_PX4,
                                                   base_mode=M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                                   custom_mode=0x03040000, system_status=M.MAV_STATE_STANDBY,
                                                   mavlink_version=3)),
    "autopilot_version px4": (lambda e: e.autopilot_version(0x000100FF, 7, wire.CAPABILITIES_PX4),
                              lambda m: m.autopilot_version_encode(
                                  capabilities=wire.CAPABILITIES_PX4, flight_sw_version=0x000100FF,
                                  middleware_sw_version=0, os_sw_version=0, board_version=0,
                                  flight_custom_version=[0] * 8, middleware_custom_version=[0] * 8,
                                  os_custom_version=[0] * 8, vendor_id=0, product_id=0, uid=7, uid2=[0] * 18)),
    "extended_sys_state landing": (lambda e: e.extended_sys_state(False, wire.LandedState.LANDING),
                                   lambda m: m.extended_sys_state_encode(vtol_state=M.MAV_VTOL_STATE_UNDEFINED,
                                                                         landed_state=M.MAV_LANDED_STATE_LANDING)),
    "home_position moved": (lambda e: e.home_position(T_US, ORIGIN, (10.0, -20.0, 0.0)),
                            lambda m: m.home_position_encode(
                                latitude=round(frames.ned_to_geodetic(ORIGIN, 10.0, -20.0, 0.0)[0] * 1e7),
                                longitude=round(frames.ned_to_geodetic(ORIGIN, 10.0, -20.0, 0.0)[1] * 1e7),
                                altitude=488000, x=10.0, y=-20.0, z=0, q=[1, 0, 0, 0], approach_x=0, approach_y=0,
                                approach_z=0, time_usec=T_US)),
    "position_target velocity": (lambda e: e.position_target(T_US, None, (0.0, 1.5, -0.5)),
                                 lambda m: m.position_target_local_ned_encode(
                                     time_boot_ms=123456, coordinate_frame=M.MAV_FRAME_LOCAL_NED,
                                     type_mask=0b110111000111, x=0, y=0, z=0, vx=0.0, vy=1.5, vz=-0.5, afx=0, afy=0,
                                     afz=0, yaw=0, yaw_rate=0)),
    "mission_count 3": (lambda e: e.mission_count(2, (255, 190), 3),
                        lambda m: m.mission_count_encode(target_system=255, target_component=190, count=3,
                                                         mission_type=2)),
}


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_autopilot_variants_equal_pymavlink(name):
    ours, reference = VARIANTS[name]
    enc, mav = wire.Encoder(SYSID, COMPID), M.MAVLink(None, SYSID, COMPID)
    assert ours(enc) == reference(mav).pack(mav), name


def test_long_statustext_chunks_equal_pymavlink():
    enc, mav = wire.Encoder(SYSID, COMPID), M.MAVLink(None, SYSID, COMPID)
    text = "x" * 50 + "y" * 30
    got = enc.statustext(wire.Severity.INFO, text)
    want = []
    for i, chunk in enumerate((b"x" * 50, b"y" * 30)):
        mav.seq = i
        want.append(M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, chunk, 1, i).pack(mav))
    assert got == want
