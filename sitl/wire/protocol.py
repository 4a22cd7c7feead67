"""MAVLink 2 protocol facts shared by every part of the wire format: identity and command ids,
pymavlink's enums, message ids and names, the lockstep stamp, framing (CRC, header, batching).

``MAVLINK20=1`` is set before pymavlink is imported so that ``mavutil`` connections opened by a
client that imports the wire format speak MAVLink 2 as well.
"""
from __future__ import annotations

import enum
import os
import struct
from typing import Sequence

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

__all__ = ["MAV_COMP_ID_AUTOPILOT1", "MAV_CMD_RESET", "MAV_CMD_RESET_MOTION", "COEFFICIENT_TYPE_MASK",
           "STATUSTEXT_LEN", "MAX_DATAGRAM", "RUN_REPLY_DATAGRAM", "CMD_ARM_DISARM", "CMD_DO_SET_MODE", "CMD_SET_MESSAGE_INTERVAL",
           "CMD_GET_MESSAGE_INTERVAL", "CMD_REQUEST_MESSAGE", "CMD_REQUEST_AUTOPILOT_CAPABILITIES",
           "CMD_GET_HOME_POSITION", "FORCE_ARM_MAGIC", "CAPABILITIES", "SIGNING_EPOCH_S", "SIGNATURE_LEN",
           "V2_HEADER", "CRC", "Result", "Severity", "SystemStatus", "MissionResult", "MissionType", "MissionState",
           "LandedState", "AUTOPILOT_GENERIC", "AUTOPILOT_PX4", "CAPABILITIES_PX4", "enum_name", "message_id",
           "message_name", "batch", "frame_v2", "crc_ok", "unpack_payload", "time_boot_ms", "text_field",
           "mavlink2"]


try:  # pymavlink's own choice: the C CRC when fastcrc is installed
    from fastcrc.crc16 import mcrf4xx as crc16
except ImportError:  # pragma: no cover - fastcrc ships with this project's venv
    def crc16(data: bytes, crc: int = 0xFFFF) -> int:
        for b in data:
            tmp = b ^ (crc & 0xFF)
            tmp = (tmp ^ (tmp << 4)) & 0xFF
            crc = (crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)
        return crc

MAV_COMP_ID_AUTOPILOT1 = mavlink2.MAV_COMP_ID_AUTOPILOT1   # 1
MAV_CMD_RESET = mavlink2.MAV_CMD_USER_1          # 31010: reset / teleport (DESIGN "Reset / teleport")
MAV_CMD_RESET_MOTION = mavlink2.MAV_CMD_USER_2   # 31011: reset in motion (DESIGN "Reset in motion")
COEFFICIENT_TYPE_MASK = (mavlink2.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE          # 128 + 4 = 132
                         | mavlink2.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
STATUSTEXT_LEN = 50                # characters per STATUSTEXT chunk
MAX_DATAGRAM = 1400                # batch frames into datagrams no larger than this (MTU-safe)
# the replies to a datagram of many commands (a control run) from a loopback peer: loopback has no
# 1,500-byte MTU to respect, and a client that packs its commands reads whole datagrams (pymavlink
# and the project's link read 65,535 bytes), so a round's replies go in one send, not one per 1,400 B
RUN_REPLY_DATAGRAM = 65000

CMD_ARM_DISARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM           # 400
CMD_DO_SET_MODE = mavlink2.MAV_CMD_DO_SET_MODE                   # 176
CMD_SET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL  # 511
CMD_GET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL  # 510
CMD_REQUEST_MESSAGE = mavlink2.MAV_CMD_REQUEST_MESSAGE           # 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES  # 520
CMD_GET_HOME_POSITION = mavlink2.MAV_CMD_GET_HOME_POSITION       # 410
FORCE_ARM_MAGIC = 21196            # COMPONENT_ARM_DISARM param2: force (MAVSDK kill())

# Capabilities announced in AUTOPILOT_VERSION: only what is true of this vehicle.
CAPABILITIES = (mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT)

# --identity px4 also does the mission protocol (items as MISSION_ITEM_INT; fence and rally lists
# stored and served), COMMAND_INT and the standard offboard setpoints
CAPABILITIES_PX4 = (CAPABILITIES | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                    | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                    | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                    | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
AUTOPILOT_GENERIC = mavlink2.MAV_AUTOPILOT_GENERIC   # 0: HEARTBEAT.autopilot of --identity generic
AUTOPILOT_PX4 = mavlink2.MAV_AUTOPILOT_PX4           # 12: --identity px4

SIGNING_EPOCH_S = 1420070400      # 2015-01-01T00:00:00Z; signing timestamps count 10 µs from it
SIGNATURE_LEN = 13                # link_id(1) + timestamp(6) + signature(6)
V2_HEADER = struct.Struct("<BBBBBBBHB")
CRC = struct.Struct("<H")


def _enum(name: str, prefix: str, members: tuple[str, ...]) -> type[enum.IntEnum]:
    """An IntEnum of the pymavlink constants ``prefix + member`` (values taken from pymavlink, not re-typed)."""
    return enum.IntEnum(name, {m: getattr(mavlink2, prefix + m) for m in members})


# MAV_RESULT values used in COMMAND_ACK
Result = _enum("Result", "MAV_RESULT_", ("ACCEPTED", "TEMPORARILY_REJECTED", "DENIED", "UNSUPPORTED", "FAILED"))
# MAV_SEVERITY values used in STATUSTEXT
Severity = _enum("Severity", "MAV_SEVERITY_", ("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE",
                                               "INFO", "DEBUG"))
# MAV_STATE values used in HEARTBEAT.system_status
SystemStatus = _enum("SystemStatus", "MAV_STATE_", ("STANDBY", "ACTIVE", "CRITICAL", "EMERGENCY"))
# MAV_MISSION_RESULT values used in MISSION_ACK
MissionResult = _enum("MissionResult", "MAV_MISSION_", (
    "ACCEPTED", "ERROR", "UNSUPPORTED_FRAME", "UNSUPPORTED", "NO_SPACE", "INVALID", "INVALID_PARAM1",
    "INVALID_PARAM2", "INVALID_PARAM3", "INVALID_PARAM4", "INVALID_PARAM5_X", "INVALID_PARAM6_Y",
    "INVALID_PARAM7", "INVALID_SEQUENCE", "DENIED", "OPERATION_CANCELLED"))
# MAV_MISSION_TYPE
MissionType = _enum("MissionType", "MAV_MISSION_TYPE_", ("MISSION", "FENCE", "RALLY", "ALL"))
# MISSION_STATE (MISSION_CURRENT.mission_state)
MissionState = _enum("MissionState", "MISSION_STATE_", ("UNKNOWN", "NO_MISSION", "NOT_STARTED", "ACTIVE",
                                                        "PAUSED", "COMPLETE"))
# MAV_LANDED_STATE (EXTENDED_SYS_STATE.landed_state)
LandedState = _enum("LandedState", "MAV_LANDED_STATE_", ("ON_GROUND", "IN_AIR", "TAKEOFF", "LANDING"))


def enum_name(enum_type: str, value: int) -> str:
    """pymavlink's name of ``value`` in MAVLink enum ``enum_type`` without its prefix
    (``enum_name("MAV_STATE", 4)`` -> "ACTIVE"), or the number as text if unknown."""
    entry = mavlink2.enums.get(enum_type, {}).get(value)
    if entry is None:
        return str(value)
    return entry.name[len(enum_type) + 1:] if entry.name.startswith(enum_type + "_") else entry.name


def message_id(name: str) -> int:
    """MAVLink message id of ``name`` (e.g. 'ATTITUDE' -> 30); KeyError if unknown."""
    return getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")


def message_name(msgid: int) -> str | None:
    """MAVLink message name of ``msgid`` in the common dialect, or None."""
    cls = mavlink2.mavlink_map.get(msgid)
    return cls.msgname if cls is not None else None


def batch(frames: Sequence[bytes], limit: int = MAX_DATAGRAM) -> list[bytes]:
    """Concatenate frames into as few datagrams of at most ``limit`` bytes as possible.

    Several MAVLink frames in one UDP datagram are legal; pymavlink, MAVProxy and MAVSDK parse
    every frame of a datagram.
    """
    if sum(map(len, frames)) <= limit:       # the usual case (a lockstep reply, a stream tick): one datagram
        return [b"".join(frames)] if frames else []
    size = len(frames[0])
    if size <= limit and all(len(f) == size for f in frames):
        step = size * (limit // size)         # parts of one size (many vehicles' replies): cut at a multiple
        data = b"".join(frames)
        return [data[i:i + step] for i in range(0, len(data), step)]
    out: list[bytes] = []
    cur = b""
    for f in frames:
        if cur and len(cur) + len(f) > limit:
            out.append(cur)
            cur = b""
        cur += f
    if cur:
        out.append(cur)
    return out


_BYTE = [bytes((i,)) for i in range(256)]   # crc_extra as one byte, without building it per frame
_HEAD = struct.Struct("<BBBBBBHB")   # the MAVLink 2 header after its magic byte (V2_HEADER[1:]): len, flags, seq, ids


def frame_v2(cls, fields, seq: int, sysid: int, compid: int, signing=None) -> bytes:
    """One MAVLink 2 frame of pymavlink message class ``cls`` (e.g. MAVLink_attitude_message) from
    its fields in wire order, byte for byte what pymavlink's ``msg.pack`` gives (tested), without
    building a message object: one struct call for the payload, the CRC chained over header,
    payload and crc_extra. ``signing``: a :class:`sitl.wire.signing.Signing` to sign it, or None."""
    payload = cls.unpacker.pack(*fields).rstrip(b"\0") or b"\0"   # MAVLink 2 trims trailing zeros
    msgid = cls.id
    head = _HEAD.pack(len(payload), 0 if signing is None else 1, 0, seq, sysid, compid, msgid & 0xFFFF, msgid >> 16)
    crc = CRC.pack(crc16(_BYTE[cls.crc_extra], crc16(payload, crc16(head))))   # over all but the magic
    if signing is None:
        return b"".join((b"\xfd", head, payload, crc))
    buf = bytearray(b"\xfd")
    buf += head
    buf += payload
    buf += crc
    signing.sign(buf)
    return bytes(buf)


_CRC_DISTANCE = None            # crc16_rows: row d, entry b: what byte b followed by d more bytes adds (flat)
_CRC_LENGTHS: dict = {}         # crc16_rows: per message length m, the rows of its bytes and crc(m zeros)


def crc16_rows(rows, extra: int):
    """The X.25 CRC (:func:`crc16` from 0xFFFF) of each row of ``rows`` (a numpy uint8 matrix) followed
    by the byte ``extra``, with a few array operations. A CRC is affine over GF(2) in its input bits:
    for a message of m bytes, crc(b) = crc(m zeros) ⊕ ⨁_j U[d_j][b_j], where U[d][b] is the CRC from 0
    of byte b followed by d zero bytes and d_j = m − 1 − j the bytes after byte j. One table U serves
    every length (extended when a longer message comes)."""
    import numpy as np
    global _CRC_DISTANCE
    m = rows.shape[1] + 1
    if _CRC_DISTANCE is None or len(_CRC_DISTANCE) < 256 * m:
        U = np.empty((max(m, 64), 256), np.uint16)
        U[0] = [crc16(_BYTE[b], 0) for b in range(256)]
        for d in range(1, len(U)):
            U[d] = [crc16(b"\0", c) for c in U[d - 1].tolist()]
        _CRC_DISTANCE = U.ravel()
    entry = _CRC_LENGTHS.get(m)
    if entry is None:                          # where each byte's row starts in the flat table
        entry = _CRC_LENGTHS[m] = (256 * np.arange(m - 1, 0, -1)[:, None], crc16(bytes(m)))
    starts, zero = entry
    flat = _CRC_DISTANCE
    last = flat[extra] ^ zero                  # the byte ``extra``, last (no byte after it)
    if m == 1:
        return np.full(len(rows), last, np.uint16)
    # the table entries of byte j of every row are row j of a (m - 1, n) gather: the XOR then runs
    # along the rows (n at a time), several times faster than along each short message
    return np.bitwise_xor.reduce(flat[rows.T + starts], axis=0) ^ last


def crc_ok(data: bytes, i: int, plen: int, crc_extra: int) -> bool:
    """Whether the MAVLink 2 frame at ``data[i]`` with payload length ``plen`` carries a good CRC
    (X.25 over header and payload, then the message's ``crc_extra``)."""
    crc_end = i + 10 + plen
    return CRC.unpack_from(data, crc_end)[0] == crc16(_BYTE[crc_extra], crc16(data[i + 1:crc_end]))


def unpack_payload(data: bytes, i: int, plen: int, unpacker: struct.Struct) -> tuple:
    """The payload fields of the MAVLink 2 frame at ``data[i]`` by one ``struct`` call; MAVLink 2
    trims trailing zero bytes of a payload, so they are put back first."""
    payload = data[i + 10:i + 10 + plen]
    if plen != unpacker.size:
        payload = payload.ljust(unpacker.size, b"\0")[:unpacker.size]
    return unpacker.unpack(payload)


def time_boot_ms(t_us: int) -> int:
    """time_boot_ms (uint32: wraps after 49.7 days of sim time) of sim time ``t_us`` (µs).

    The lockstep stamp: a command answers the state whose time_boot_ms it carries.
    """
    return (t_us // 1000) & 0xFFFFFFFF


def text_field(raw) -> str:
    """A MAVLink char[] field (param_id, STATUSTEXT text) as text, without its NUL padding."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.rstrip("\0")
