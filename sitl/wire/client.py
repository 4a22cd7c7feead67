"""The client side of the link (the pilot, ground tools, tests): commands to the vehicle built with a
pymavlink ``MAVLink`` object (:func:`encode_coefficients`, :func:`encode_reset`,
:func:`encode_reset_motion`, ...), and received pymavlink messages turned into SI named tuples
(:func:`decode_local_position`, :func:`decode_attitude`, ...); :func:`parse_reply` splits a
vehicle's datagram with the lockstep state decoded by one ``struct`` call per frame. Frames: NED
inertial, FRD body."""
from __future__ import annotations

import math
import struct
from typing import NamedTuple

from sitl.wire.navigation import NAVIGATION_DECODERS, MissionItem, mission_item_xy_ints
from sitl.wire.protocol import (CMD_ARM_DISARM, CMD_REQUEST_MESSAGE, CMD_SET_MESSAGE_INTERVAL, COEFFICIENT_TYPE_MASK,
                                MAV_CMD_RESET, MAV_CMD_RESET_MOTION, MAV_COMP_ID_AUTOPILOT1, Result, crc_ok,
                                frame_v2, mavlink2, message_id, text_field, unpack_payload)

__all__ = ["encode_coefficients", "encode_actuator_coefficients", "encode_reset", "encode_reset_motion",
           "encode_heartbeat", "encode_arm", "encode_param_read", "encode_message_interval", "LocalPosition",
           "Attitude", "AttitudeQuaternion", "VehicleStatus", "ParamValue", "CommandAck",
           "decode_local_position", "decode_attitude", "decode_attitude_quaternion", "decode_position_target",
           "decode_applied_coefficients", "decode_heartbeat", "decode_param_value", "decode_command_ack",
           "decode_statustext", "parse_reply", "parse_replies", "parse_datagram", "MISSION_REPLY_IDS",
           "encode_mission_request_list", "encode_mission_request_int", "encode_mission_ack", "encode_mission_count",
           "encode_mission_item", "encode_request_message", "HomePosition", "decode_home_position",
           "decode_mission_reply"]


_M = mavlink2
_SET_ATTITUDE_TARGET = _M.MAVLink_set_attitude_target_message      # wire order: time, q, rates, thrust, ids, mask

def _pack(mav, msg) -> bytes:
    buf = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return buf


def encode_coefficients(mav, stamp_ms: int, c_T: float, c_My: float, c_Mx: float,
                        target: tuple[int, int] = (1, MAV_COMP_ID_AUTOPILOT1)) -> bytes:
    """SET_ATTITUDE_TARGET (type_mask 132) carrying the coefficients, each in [-1, 1].

    ``stamp_ms`` is the time_boot_ms of the state this command answers (lockstep: equal to the
    last reply's stamp advances one control period).
    """
    if mav.signing.sign_outgoing:
        return _pack(mav, mav.set_attitude_target_encode(
            stamp_ms & 0xFFFFFFFF, target[0], target[1], COEFFICIENT_TYPE_MASK, [1.0, 0.0, 0.0, 0.0],
            c_Mx, c_My, 0.0, (c_T + 1.0) / 2.0))
    seq = mav.seq            # the pilot's hot path: the same bytes as pymavlink's pack, a fifth of the time
    mav.seq = (seq + 1) % 256
    return frame_v2(_SET_ATTITUDE_TARGET, (stamp_ms & 0xFFFFFFFF, 1.0, 0.0, 0.0, 0.0, c_Mx, c_My, 0.0,
                                           (c_T + 1.0) / 2.0, target[0], target[1], COEFFICIENT_TYPE_MASK),
                    seq, mav.srcSystem, mav.srcComponent)


def encode_actuator_coefficients(mav, stamp_ms: int, c_T: float, c_My: float, c_Mx: float,
                                 target: tuple[int, int] = (1, MAV_COMP_ID_AUTOPILOT1)) -> bytes:
    """SET_ACTUATOR_CONTROL_TARGET group 0 carrying the coefficients (the equivalent carrier)."""
    return _pack(mav, mav.set_actuator_control_target_encode(
        stamp_ms * 1000, 0, target[0], target[1],
        [c_Mx, c_My, 0.0, (c_T + 1.0) / 2.0, 0.0, 0.0, 0.0, 0.0]))


def encode_reset(mav, start_ned: tuple[float, float, float], yaw: float,
                 target_ned: tuple[float, float, float] | None = None,
                 target: tuple[int, int] = (1, MAV_COMP_ID_AUTOPILOT1)) -> bytes:
    """COMMAND_LONG MAV_CMD_USER_1 (31010): teleport to start_ned (m) with yaw (rad), armed.

    ``target_ned`` None keeps the vehicle's current target.
    """
    t = target_ned if target_ned is not None else (math.nan, math.nan, math.nan)
    return _pack(mav, mav.command_long_encode(target[0], target[1], MAV_CMD_RESET, 0,
                                              start_ned[0], start_ned[1], start_ned[2], yaw, t[0], t[1], t[2]))


def encode_reset_motion(mav, vel_ned: tuple[float, float, float], phi: float, theta: float, P: float, Q: float,
                        target: tuple[int, int] = (1, MAV_COMP_ID_AUTOPILOT1)) -> bytes:
    """COMMAND_LONG MAV_CMD_USER_2 (31011): the motion of the flight just reset, before its first step.

    ``vel_ned`` (N, E, D) m/s NED; roll ``phi``, pitch ``theta`` rad; body FRD roll and pitch rates
    ``P``, ``Q`` rad/s. Yaw and yaw rate R stay as the reset set them.
    """
    return _pack(mav, mav.command_long_encode(target[0], target[1], MAV_CMD_RESET_MOTION, 0,
                                              vel_ned[0], vel_ned[1], vel_ned[2], phi, theta, P, Q))


def encode_heartbeat(mav, kind: str = "gcs") -> bytes:
    """A client's own HEARTBEAT (``kind`` "gcs" or "companion"): MAV_AUTOPILOT_INVALID, as ground
    stations and companion computers send; any datagram makes the sender a peer of the vehicle."""
    mav_type = mavlink2.MAV_TYPE_GCS if kind == "gcs" else mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
    return _pack(mav, mav.heartbeat_encode(mav_type, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE))


def encode_arm(mav, arm: bool, target: tuple[int, int] = (1, MAV_COMP_ID_AUTOPILOT1)) -> bytes:
    """COMMAND_LONG COMPONENT_ARM_DISARM."""
    return _pack(mav, mav.command_long_encode(target[0], target[1], CMD_ARM_DISARM, 0,
                                              1.0 if arm else 0.0, 0, 0, 0, 0, 0, 0))


def encode_param_read(mav, name: str, target: tuple[int, int] = (1, MAV_COMP_ID_AUTOPILOT1)) -> bytes:
    """PARAM_REQUEST_READ by name (e.g. 'VEH_T_MAX'); the answer is a PARAM_VALUE."""
    return _pack(mav, mav.param_request_read_encode(target[0], target[1], name.encode(), -1))


def encode_message_interval(mav, name: str, rate_hz: float,
                            target: tuple[int, int] = (1, MAV_COMP_ID_AUTOPILOT1)) -> bytes:
    """SET_MESSAGE_INTERVAL for message ``name``: rate_hz > 0, 0 = default rate, < 0 = off."""
    interval = -1 if rate_hz < 0 else (0 if rate_hz == 0 else int(round(1e6 / rate_hz)))
    return _pack(mav, mav.command_long_encode(target[0], target[1], CMD_SET_MESSAGE_INTERVAL, 0,
                                              message_id(name), interval, 0, 0, 0, 0, 0))


class LocalPosition(NamedTuple):
    """LOCAL_POSITION_NED: position (m) and velocity (m/s), NED; t_ms = sim time (lockstep stamp)."""
    t_ms: int
    x: float
    y: float
    z: float
    x_dot: float
    y_dot: float
    z_dot: float


class Attitude(NamedTuple):
    """ATTITUDE: Euler angles θ pitch, φ roll, ψ yaw (rad) and body rates P, Q, R (rad/s)."""
    t_ms: int
    theta: float
    phi: float
    psi: float
    P: float
    Q: float
    R: float


class AttitudeQuaternion(NamedTuple):
    """ATTITUDE_QUATERNION: attitude (w, x, y, z) of body FRD relative to NED, body rates (rad/s)."""
    t_ms: int
    q_w: float
    q_x: float
    q_y: float
    q_z: float
    P: float
    Q: float
    R: float


class VehicleStatus(NamedTuple):
    """HEARTBEAT: armed flag and MAV_STATE (CRITICAL/EMERGENCY after a crash, until reset), the
    custom mode and the MAV_AUTOPILOT (PX4's custom modes: sitl.px4.mode_of_custom)."""
    armed: bool
    system_status: int
    custom_mode: int
    autopilot: int = 0


class ParamValue(NamedTuple):
    name: str
    value: float
    index: int
    count: int


class CommandAck(NamedTuple):
    command: int
    result: Result


def decode_local_position(m) -> LocalPosition:
    return LocalPosition(m.time_boot_ms, m.x, m.y, m.z, m.vx, m.vy, m.vz)


def decode_attitude(m) -> Attitude:
    return Attitude(m.time_boot_ms, m.pitch, m.roll, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed)


def decode_attitude_quaternion(m) -> AttitudeQuaternion:
    return AttitudeQuaternion(m.time_boot_ms, m.q1, m.q2, m.q3, m.q4, m.rollspeed, m.pitchspeed, m.yawspeed)


def decode_position_target(m) -> tuple[float, float, float]:
    """POSITION_TARGET_LOCAL_NED: the vehicle's current target (m, NED)."""
    return (m.x, m.y, m.z)


def decode_applied_coefficients(m) -> tuple[float, float, float]:
    """ACTUATOR_CONTROL_TARGET group 0: the applied (c_T, c_My, c_Mx)."""
    return (2.0 * m.controls[3] - 1.0, m.controls[1], m.controls[0])


def decode_heartbeat(m) -> VehicleStatus:
    return VehicleStatus(bool(m.base_mode & _M.MAV_MODE_FLAG_SAFETY_ARMED), m.system_status, m.custom_mode,
                         m.autopilot)


def decode_param_value(m) -> ParamValue:
    return ParamValue(text_field(m.param_id), m.param_value, m.param_index, m.param_count)


def decode_command_ack(m) -> CommandAck:
    try:
        result = Result(m.result)
    except ValueError:
        result = m.result
    return CommandAck(m.command, result)


def decode_statustext(m) -> str:
    return text_field(m.text)


# -- the pilot's hot path: one lockstep reply ----------------------------------------------------
_LPN, _ATT = _M.MAVLink_local_position_ned_message, _M.MAVLink_attitude_message
_FAST_REPLY = {   # msgid: (crc_extra, payload unpacker, unpacked fields -> SI tuple)
    _LPN.id: (_LPN.crc_extra, _LPN.unpacker, LocalPosition._make),
    # ATTITUDE's fields are (time, roll, pitch, yaw, rollspeed, pitchspeed, yawspeed); Attitude is (t, θ, φ, ψ, P, Q, R)
    _ATT.id: (_ATT.crc_extra, _ATT.unpacker, lambda v: Attitude(v[0], v[2], v[1], v[3], v[4], v[5], v[6])),
}
_ATTITUDE_QUATERNION_ID = _M.MAVLink_attitude_quaternion_message.id


def parse_reply(mav, data: bytes, keep=None) -> list:
    """The messages of one datagram from the vehicle, for the pilot's lockstep loop: those of
    :func:`parse_replies` without their source system ids."""
    return [m for _, m in parse_replies(mav, data, keep)]


def parse_replies(mav, data: bytes, keep=None) -> list[tuple[int, object]]:
    """The messages of one datagram from the vehicles on a port, each with its source system id
    ``(sysid, message)``: the pilot tells the N vehicles of one ``sitl-run --vehicles N`` apart by it.

    LOCAL_POSITION_NED and ATTITUDE come back as :class:`LocalPosition` and :class:`Attitude`
    (CRC checked, payload unpacked by one ``struct`` call: what pymavlink's ``parse_buffer`` spends
    ~100 µs a datagram on, byte by byte), ATTITUDE_QUATERNION (the same state again) is skipped,
    every other frame is decoded by ``mav`` (pymavlink messages) — only those whose message id is
    in ``keep`` if it is given (the streams a lockstep pilot does not read, such as
    GLOBAL_POSITION_INT, are then skipped undecoded). A frame with a bad CRC is dropped,
    as pymavlink drops it. A datagram that is not plain unsigned MAVLink 2 frames end to end goes to
    :func:`parse_datagram` whole. ``mav``: a pymavlink ``MAVLink`` whose parse state this resets.
    """
    out = []
    i, n = 0, len(data)
    while i < n:
        if data[i] != 0xFD or i + 12 > n or data[i + 2] != 0:      # not MAVLink 2, or signed/flagged
            return [(m.get_srcSystem(), m) for m in parse_datagram(mav, data)]
        plen = data[i + 1]
        end = i + 12 + plen
        if end > n:
            return [(m.get_srcSystem(), m) for m in parse_datagram(mav, data)]
        msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        fast = _FAST_REPLY.get(msgid)
        if fast is not None:
            crc_extra, unpacker, make = fast
            if crc_ok(data, i, plen, crc_extra):
                out.append((data[i + 5], make(unpack_payload(data, i, plen, unpacker))))
        elif msgid != _ATTITUDE_QUATERNION_ID and (keep is None or msgid in keep):
            try:
                out.append((data[i + 5], mav.decode(bytearray(data[i:end]))))
            except (_M.MAVError, struct.error, ValueError, TypeError, IndexError):
                pass                                      # unknown id or corrupt: dropped, as parse_buffer does
        i = end
    return out


def parse_datagram(mav, data: bytes) -> list:
    """The pymavlink messages of one datagram; each datagram stands alone (``mav``'s parse state
    is reset first, so no partial frame of an earlier one carries over)."""
    mav.buf, mav.buf_index = bytearray(), 0
    return mav.parse_buffer(data) or []


# -- the mission protocol, ground side (a GCS or the pilot downloading or uploading a list) ---------
# the vehicle's answers: MISSION_COUNT, MISSION_ITEM_INT, MISSION_REQUEST_INT, MISSION_ACK
MISSION_REPLY_IDS = frozenset(message_id(n) for n in ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_REQUEST_INT",
                                                       "MISSION_ACK"))


def encode_mission_request_list(mav, mission_type: int = 0,
                                target: tuple[int, int] = (1, MAV_COMP_ID_AUTOPILOT1)) -> bytes:
    """MISSION_REQUEST_LIST: a download begins (the vehicle answers MISSION_COUNT)."""
    return _pack(mav, mav.mission_request_list_encode(target[0], target[1], mission_type))


def encode_mission_request_int(mav, seq: int, mission_type: int = 0,
                               target: tuple[int, int] = (1, MAV_COMP_ID_AUTOPILOT1)) -> bytes:
    """MISSION_REQUEST_INT: item ``seq`` of a download (the vehicle answers MISSION_ITEM_INT)."""
    return _pack(mav, mav.mission_request_int_encode(target[0], target[1], seq, mission_type))


def encode_mission_ack(mav, result: int = 0, mission_type: int = 0,
                       target: tuple[int, int] = (1, MAV_COMP_ID_AUTOPILOT1)) -> bytes:
    """MISSION_ACK: the end of a download (``result`` MAV_MISSION_ACCEPTED, 0)."""
    return _pack(mav, mav.mission_ack_encode(target[0], target[1], int(result), mission_type))


def encode_mission_count(mav, count: int, mission_type: int = 0,
                         target: tuple[int, int] = (1, MAV_COMP_ID_AUTOPILOT1)) -> bytes:
    """MISSION_COUNT: an upload of ``count`` items begins (the vehicle asks for each)."""
    return _pack(mav, mav.mission_count_encode(target[0], target[1], count, mission_type))


def encode_mission_item(mav, item: MissionItem, target: tuple[int, int] = (1, MAV_COMP_ID_AUTOPILOT1)) -> bytes:
    """MISSION_ITEM_INT of an upload, from the SI item (sitl.wire.MissionItem: x, y in deg for global frames)."""
    x, y = mission_item_xy_ints(item)
    return _pack(mav, mav.mission_item_int_encode(target[0], target[1], item.seq, item.frame, item.command,
                                                  item.current, item.autocontinue, item.param1, item.param2,
                                                  item.param3, item.param4, x, y, item.z, item.mission_type))


def encode_request_message(mav, name: str, target: tuple[int, int] = (1, MAV_COMP_ID_AUTOPILOT1)) -> bytes:
    """COMMAND_LONG REQUEST_MESSAGE for message ``name`` (e.g. 'HOME_POSITION'): sent once, at once."""
    return _pack(mav, mav.command_long_encode(target[0], target[1], CMD_REQUEST_MESSAGE, 0,
                                              message_id(name), 0, 0, 0, 0, 0, 0))


class HomePosition(NamedTuple):
    """HOME_POSITION: home (lat, lon deg, alt m AMSL) and its NED point (m) in the vehicle's local frame."""
    lat_deg: float
    lon_deg: float
    alt_m: float
    x: float
    y: float
    z: float


def decode_home_position(m) -> HomePosition:
    return HomePosition(m.latitude * 1e-7, m.longitude * 1e-7, m.altitude / 1000.0, m.x, m.y, m.z)


def decode_mission_reply(m):
    """A vehicle's mission-protocol message (MISSION_REPLY_IDS) as sitl.wire's SI tuple: MissionCount,
    MissionItem (x, y in deg for global frames), MissionRequest or MissionAck (its ``result`` a MAV_MISSION_RESULT)."""
    return NAVIGATION_DECODERS[m.get_msgId()][0](m)
