"""The MAVLink 2 wire format: the only module that knows MAVLink field names and units.

Both sides of the link use it:

* **vehicle side** (`sitl.endpoint`): :class:`Receiver` splits a UDP datagram into frames,
  checks them (MAVLink 2 only, CRC, optional signature) and decodes each into an SI request
  tuple (:class:`Control`, :class:`Reset`, :class:`Arm`, ...); :class:`Encoder` builds the
  vehicle's telemetry and answers as wire bytes from SI values.
* **client side** (the pilot, ground tools, tests): :func:`encode_coefficients`,
  :func:`encode_actuator_coefficients`, :func:`encode_reset`, ... build commands with a
  pymavlink ``MAVLink`` object; :func:`decode_local_position`, :func:`decode_attitude`, ...
  turn received pymavlink messages into SI named tuples.

Units inside the project are SI (m, m/s, rad, rad/s, s); MAVLink units (ms, µs, cm, mm,
1e-7 deg, cdeg) appear only here. Frames: NED inertial, FRD body (DESIGN §2).

The coefficient convention (DESIGN §3, thesis §3.3.2): the action (c_T, c_My, c_Mx), each in
[-1, 1], travels as SET_ATTITUDE_TARGET with type_mask 132 (``thrust`` = (c_T + 1)/2,
``body_pitch_rate`` = c_My, ``body_roll_rate`` = c_Mx) or as SET_ACTUATOR_CONTROL_TARGET group 0
(controls[0] = c_Mx, [1] = c_My, [3] = (c_T + 1)/2). The stamp (``time_boot_ms``, or
``time_usec`` / 1000) is the sim time of the state the command answers (lockstep).

``MAVLINK20=1`` is set before pymavlink is imported so that ``mavutil`` connections opened by a
client that imports this module speak MAVLink 2 as well.
"""
from __future__ import annotations

import enum
import hashlib
import math
import os
import re
import struct
import time
from typing import NamedTuple, Sequence

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from sitl.frames import quaternion_from_euler  # noqa: E402

try:  # pymavlink's own choice: the C CRC when fastcrc is installed
    from fastcrc.crc16 import mcrf4xx as _crc16
except ImportError:  # pragma: no cover - fastcrc ships with this project's venv
    def _crc16(data: bytes, crc: int = 0xFFFF) -> int:
        for b in data:
            tmp = b ^ (crc & 0xFF)
            tmp = (tmp ^ (tmp << 4)) & 0xFF
            crc = (crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)
        return crc

# ---------------------------------------------------------------------------------------------
# Identity and fixed protocol values (DESIGN §3)

MAV_COMP_ID_AUTOPILOT1 = 1
MAV_CMD_RESET = mavlink2.MAV_CMD_USER_1          # 31010: reset / teleport (DESIGN "Reset / teleport")
MAV_CMD_RESET_MOTION = mavlink2.MAV_CMD_USER_2   # 31011: reset in motion (DESIGN "Reset in motion")
COEFFICIENT_TYPE_MASK = 132        # ATTITUDE_IGNORE 128 + BODY_YAW_RATE_IGNORE 4
STATUSTEXT_LEN = 50                # characters per STATUSTEXT chunk
MAX_DATAGRAM = 1400                # batch frames into datagrams no larger than this (MTU-safe)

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

_SIGNING_EPOCH_S = 1420070400      # 2015-01-01T00:00:00Z; signing timestamps count 10 µs from it
_SIGNATURE_LEN = 13                # link_id(1) + timestamp(6) + signature(6)
_V2_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")


class Result(enum.IntEnum):
    """MAV_RESULT values used in COMMAND_ACK."""
    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class Severity(enum.IntEnum):
    """MAV_SEVERITY values used in STATUSTEXT."""
    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class SystemStatus(enum.IntEnum):
    """MAV_STATE values used in HEARTBEAT.system_status."""
    STANDBY = 3
    ACTIVE = 4
    CRITICAL = 5
    EMERGENCY = 6


def message_id(name: str) -> int:
    """MAVLink message id of ``name`` (e.g. 'ATTITUDE' -> 30); KeyError if unknown."""
    return getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")


def message_name(msgid: int) -> str | None:
    """MAVLink message name of ``msgid`` in the common dialect, or None."""
    cls = mavlink2.mavlink_map.get(msgid)
    return cls.msgname if cls is not None else None


# ---------------------------------------------------------------------------------------------
# Geodesy: NED offsets from the home point -> WGS-84 coordinates (flat-earth, valid for the
# few kilometres a flight covers; the error at 1 km is below 0.1 m).

_R_EARTH_M = 6378137.0


def ned_to_geodetic(origin: tuple[float, float, float], x: float, y: float, z: float) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt m AMSL) of NED point (x, y, z) m relative to origin (lat, lon, alt)."""
    lat0, lon0, alt0 = origin
    lat = lat0 + math.degrees(x / _R_EARTH_M)
    lon = lon0 + math.degrees(y / (_R_EARTH_M * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - z


# ---------------------------------------------------------------------------------------------
# Signing (MAVLink 2 message signing, devguide "message_signing")

def load_signing_key(path: str) -> bytes:
    """Read a 32-byte signing key from ``path``.

    The file holds either 64 hex digits (the raw key) or a passphrase; a passphrase becomes
    SHA-256(passphrase), which is what MAVProxy's ``signing setup PASSPHRASE`` uses, so the same
    text works on both ends. Raises ValueError for an empty file.
    """
    with open(path, "rb") as f:
        text = f.read().strip()
    if not text:
        raise ValueError(f"{path}: signing key file is empty")
    if re.fullmatch(rb"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text.decode())
    return hashlib.sha256(text).digest()


def signing_timestamp_now() -> int:
    """Signing timestamp (10 µs units since 2015-01-01) for the current wall clock."""
    return int((time.time() - _SIGNING_EPOCH_S) * 100_000)


class Signing:
    """A secret key plus the state that signs outgoing frames and checks incoming ones.

    Incoming: the signature must match and the timestamp must grow per (link_id, sysid, compid)
    stream; a new stream may be at most one minute behind our clock. Unlike pymavlink's check,
    the stream timestamp is only advanced by a frame whose signature is good, so forged frames
    cannot push a legitimate sender out.
    """

    def __init__(self, key: bytes, link_id: int = 0):
        if len(key) != 32:
            raise ValueError("signing key must be 32 bytes")
        self.key = key
        self.link_id = link_id
        self.timestamp = signing_timestamp_now()
        self._streams: dict[tuple[int, int, int], int] = {}

    def sign(self, frame: bytearray) -> None:
        """Append link_id, timestamp and signature to an (already flagged) frame."""
        self.timestamp = max(self.timestamp + 1, signing_timestamp_now())
        frame += struct.pack("<BQ", self.link_id, self.timestamp)[:7]
        frame += hashlib.sha256(self.key + frame).digest()[:6]

    def verify(self, frame: bytes, sysid: int, compid: int) -> bool:
        """True if the signed ``frame`` carries a good, fresh signature."""
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        if hashlib.sha256(self.key + frame[:-6]).digest()[:6] != frame[-6:]:
            return False
        stream = (link_id, sysid, compid)
        last = self._streams.get(stream)
        if last is not None:
            if ts <= last:
                return False                       # replayed or reordered
        elif ts + 60 * 100_000 < self.timestamp:
            return False                           # new stream, more than a minute old
        self._streams[stream] = ts
        self.timestamp = max(self.timestamp, ts)
        return True


# ---------------------------------------------------------------------------------------------
# Vehicle side, outbound: frame building and the vehicle's messages

class Framer:
    """Builds MAVLink 2 frames from a pymavlink message class and its fields in wire order.

    Faster than pymavlink's ``msg.pack`` (no message object, one struct call) and owns the
    sequence number and the optional signature.
    """

    def __init__(self, sysid: int, compid: int, signing: Signing | None = None):
        self.sysid = sysid
        self.compid = compid
        self.signing = signing
        self.seq = 0

    def frame(self, cls, *fields) -> bytes:
        """One frame of message class ``cls`` (e.g. MAVLink_attitude_message) from wire-order fields."""
        payload = cls.unpacker.pack(*fields).rstrip(b"\0") or b"\0"   # MAVLink 2 trims trailing zeros
        msgid = cls.id
        flags = 1 if self.signing is not None else 0
        buf = bytearray(_V2_HEADER.pack(0xFD, len(payload), flags, 0, self.seq, self.sysid, self.compid,
                                        msgid & 0xFFFF, msgid >> 16))
        self.seq = (self.seq + 1) & 0xFF
        buf += payload
        buf += _CRC.pack(_crc16(bytes((cls.crc_extra,)), _crc16(bytes(buf[1:]))))
        if flags:
            self.signing.sign(buf)
        return bytes(buf)


def batch(frames: Sequence[bytes], limit: int = MAX_DATAGRAM) -> list[bytes]:
    """Concatenate frames into as few datagrams of at most ``limit`` bytes as possible.

    Several MAVLink frames in one UDP datagram are legal; pymavlink, MAVProxy and MAVSDK parse
    every frame of a datagram.
    """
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


def time_boot_ms(t_us: int) -> int:
    """time_boot_ms (uint32: wraps after 49.7 days of sim time) of sim time ``t_us`` (µs).

    The lockstep stamp: a command answers the state whose time_boot_ms it carries.
    """
    return (t_us // 1000) & 0xFFFFFFFF




def _clamp_i16(v: float) -> int:
    return max(-32768, min(32767, int(round(v))))


_M = mavlink2


class Encoder:
    """The vehicle's outbound messages, from SI values, as MAVLink 2 frames (bytes).

    ``state`` arguments are `sitl.vehicle.VehicleState` snapshots (SI: x, y, z m NED; x_dot,
    y_dot, z_dot m/s NED; theta, phi, psi rad; P, Q, R rad/s body FRD; c_T, c_My, c_Mx).
    """

    def __init__(self, sysid: int, compid: int = MAV_COMP_ID_AUTOPILOT1, signing: Signing | None = None):
        self.framer = Framer(sysid, compid, signing)
        self._frame = self.framer.frame
        self._statustext_id = 0

    # -- streamed state ------------------------------------------------------------------------
    def heartbeat(self, armed: bool, custom_mode: int, status: SystemStatus) -> bytes:
        base_mode = _M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (_M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        return self._frame(_M.MAVLink_heartbeat_message, custom_mode, _M.MAV_TYPE_QUADROTOR,
                           _M.MAV_AUTOPILOT_GENERIC, base_mode, int(status), 3)

    def local_position(self, t_us: int, s) -> bytes:
        return self._frame(_M.MAVLink_local_position_ned_message, time_boot_ms(t_us),
                           s.x, s.y, s.z, s.x_dot, s.y_dot, s.z_dot)

    def attitude(self, t_us: int, s) -> bytes:
        # ATTITUDE.rollspeed/pitchspeed/yawspeed carry the body rates P, Q, R (as PX4 does).
        return self._frame(_M.MAVLink_attitude_message, time_boot_ms(t_us),
                           s.phi, s.theta, s.psi, s.P, s.Q, s.R)

    def attitude_quaternion(self, t_us: int, s) -> bytes:
        w, x, y, z = quaternion_from_euler(s.theta, s.phi, s.psi)   # FRD -> NED attitude
        return self._frame(_M.MAVLink_attitude_quaternion_message, time_boot_ms(t_us),
                           w, x, y, z, s.P, s.Q, s.R, 0.0, 0.0, 0.0, 0.0)

    def global_position(self, t_us: int, s, origin: tuple[float, float, float]) -> bytes:
        lat, lon, alt = ned_to_geodetic(origin, s.x, s.y, s.z)
        hdg = int(round(math.degrees(s.psi) * 100)) % 36000            # cdeg, 0..35999
        return self._frame(_M.MAVLink_global_position_int_message, time_boot_ms(t_us),
                           int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                           int(round(-s.z * 1000)),
                           _clamp_i16(s.x_dot * 100), _clamp_i16(s.y_dot * 100), _clamp_i16(s.z_dot * 100), hdg)

    def position_target(self, t_us: int, target_ned: tuple[float, float, float]) -> bytes:
        mask = 0b110111111000           # use position only: ignore velocity, acceleration, yaw, yaw rate
        return self._frame(_M.MAVLink_position_target_local_ned_message, time_boot_ms(t_us),
                           target_ned[0], target_ned[1], target_ned[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                           0.0, 0.0, mask, _M.MAV_FRAME_LOCAL_NED)

    def actuator_target(self, t_us: int, c_T: float, c_My: float, c_Mx: float) -> bytes:
        """ACTUATOR_CONTROL_TARGET group 0: the applied coefficients (controls[3] = (c_T+1)/2)."""
        return self._frame(_M.MAVLink_actuator_control_target_message, t_us,
                           c_Mx, c_My, 0.0, (c_T + 1.0) / 2.0, 0.0, 0.0, 0.0, 0.0, 0)

    def sys_status(self, armed: bool, crashed: bool, stabilizing: bool, load_permille: int,
                   drop_rate_cpercent: int, errors_comm: int, errors: tuple[int, int, int, int]) -> bytes:
        """SYS_STATUS with truthful sensor bits and the receiver's drop/error counters.

        Present, enabled and healthy: gyro, accel, mag and GPS (ideal sensors: the sim's ground
        truth, also flagged EXTERNAL_GROUND_TRUTH) and the pre-arm check (unhealthy after a
        crash: reset first). Motor outputs: enabled while armed, unhealthy after a crash.
        Attitude stabilization and altitude control: enabled only while the failsafe hover
        flies. No battery, barometer, RC or geofence is simulated, so none is present; the
        geofence health bit is set all the same (no fence, so no breach: MAVProxy reads a clear
        GEOFENCE health bit as "fence breach" even when no fence is present).
        """
        sensors = (_M.MAV_SYS_STATUS_SENSOR_3D_GYRO | _M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | _M.MAV_SYS_STATUS_SENSOR_3D_MAG | _M.MAV_SYS_STATUS_SENSOR_GPS
                   | _M.MAV_SYS_STATUS_SENSOR_EXTERNAL_GROUND_TRUTH)
        prearm, motors = _M.MAV_SYS_STATUS_PREARM_CHECK, _M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        control = _M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | _M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
        present = sensors | prearm | motors | control
        enabled = sensors | prearm | (motors if armed else 0) | (control if stabilizing else 0)
        health = sensors | control | _M.MAV_SYS_STATUS_GEOFENCE | (0 if crashed else prearm | motors)
        sat = [min(int(e), 0xFFFF) for e in errors]
        # voltage UINT16_MAX, current -1, remaining -1: there is no battery model.
        return self._frame(_M.MAVLink_sys_status_message, present, enabled, health, min(load_permille, 1000),
                           0xFFFF, -1, min(drop_rate_cpercent, 10000), min(errors_comm, 0xFFFF),
                           sat[0], sat[1], sat[2], sat[3], -1, 0, 0, 0)

    def home_position(self, t_us: int, origin: tuple[float, float, float]) -> bytes:
        lat, lon, alt = origin
        return self._frame(_M.MAVLink_home_position_message, int(round(lat * 1e7)), int(round(lon * 1e7)),
                           int(round(alt * 1000)), 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, t_us)

    def extended_sys_state(self, on_ground: bool) -> bytes:
        landed = _M.MAV_LANDED_STATE_ON_GROUND if on_ground else _M.MAV_LANDED_STATE_IN_AIR
        return self._frame(_M.MAVLink_extended_sys_state_message, _M.MAV_VTOL_STATE_UNDEFINED, landed)

    def system_time(self, unix_us: int, t_us: int) -> bytes:
        return self._frame(_M.MAVLink_system_time_message, unix_us, time_boot_ms(t_us))

    # -- answers -------------------------------------------------------------------------------
    def command_ack(self, command: int, result: Result, target: tuple[int, int]) -> bytes:
        return self._frame(_M.MAVLink_command_ack_message, command, int(result), 0, 0, target[0], target[1])

    def autopilot_version(self, sw_version: int, uid: int) -> bytes:
        zeros8 = (0,) * 8
        return self._frame(_M.MAVLink_autopilot_version_message, CAPABILITIES, uid, sw_version, 0, 0, 0, 0, 0,
                           *zeros8, *zeros8, *zeros8, *((0,) * 18))

    def param_value(self, name: str, value: float, index: int, count: int) -> bytes:
        return self._frame(_M.MAVLink_param_value_message, value, count, index, name.encode(),
                           _M.MAV_PARAM_TYPE_REAL32)

    def timesync(self, tc1_ns: int, ts1_ns: int) -> bytes:
        """TIMESYNC v2 answer: tc1 = our clock (ns), ts1 echoed from the request."""
        return self._frame(_M.MAVLink_timesync_message, tc1_ns, ts1_ns)

    def ftp_nak(self, request: "FtpRequest", target: tuple[int, int]) -> bytes:
        """MAVFTP NAK: FileNotFound (10) for OpenFileRO, UnknownCommand (7) for anything else.

        MAVProxy then falls back to PARAM_REQUEST_LIST at once instead of after an ~11 s timeout.
        """
        error = 10 if request.opcode == 4 else 7          # 4 = OpenFileRO
        payload = bytearray(251)
        struct.pack_into("<HBBBBBBIB", payload, 0, (request.seq + 1) & 0xFFFF, request.session, 129, 1,
                         request.opcode, 0, 0, 0, error)    # opcode 129 = NAK, size 1, data[0] = error
        return self._frame(_M.MAVLink_file_transfer_protocol_message, 0, target[0], target[1], *payload)

    def mission_count(self, mission_type: int, target: tuple[int, int]) -> bytes:
        return self._frame(_M.MAVLink_mission_count_message, 0, target[0], target[1], mission_type)

    def message_interval(self, msgid: int, interval_us: int) -> bytes:
        return self._frame(_M.MAVLink_message_interval_message, interval_us, msgid)

    def statustext(self, severity: Severity, text: str) -> list[bytes]:
        """STATUSTEXT frames for ``text``: one frame, or MAVLink 2 chunks (id, chunk_seq) if longer than 50."""
        raw = text.encode("ascii", "replace")
        if len(raw) <= STATUSTEXT_LEN:
            return [self._frame(_M.MAVLink_statustext_message, int(severity), raw, 0, 0)]
        self._statustext_id = self._statustext_id % 0xFFFF + 1
        chunks = [raw[i:i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)]
        if len(chunks[-1]) == STATUSTEXT_LEN:
            chunks.append(b"")          # a NUL in the text marks the last chunk
        return [self._frame(_M.MAVLink_statustext_message, int(severity), c, self._statustext_id, i)
                for i, c in enumerate(chunks)]


def strip_signatures(datagram: bytes) -> bytes:
    """A copy of ``datagram`` safe to record: signatures removed, SETUP_SIGNING keys blanked.

    Each well-formed MAVLink 2 frame loses its 13-byte signature block and its signed flag
    (its CRC recomputed); SETUP_SIGNING's secret_key is replaced by 0xFF bytes (mavlink devguide:
    never log keys). Bytes that are not a recognisable frame are kept as they are.
    """
    out = bytearray()
    i, n = 0, len(datagram)
    while i < n:
        if datagram[i] != 0xFD or i + 12 > n:
            out.append(datagram[i])
            i += 1
            continue
        plen, flags = datagram[i + 1], datagram[i + 2]
        end = i + 12 + plen + (_SIGNATURE_LEN if flags & 1 else 0)
        msgid = datagram[i + 7] | datagram[i + 8] << 8 | datagram[i + 9] << 16
        cls = mavlink2.mavlink_map.get(msgid)
        if end > n or cls is None:
            out += datagram[i:min(end, n)]
            i = end
            continue
        header = bytearray(datagram[i:i + 10])
        header[2] = flags & ~1
        payload = bytearray(datagram[i + 10:i + 10 + plen])
        if msgid == _M.MAVLINK_MSG_ID_SETUP_SIGNING:
            payload = bytearray(payload.ljust(cls.unpacker.size, b"\0"))
            payload[10:42] = b"\xff" * 32                # secret_key[32] after timestamp(8), target(2)
            header[1] = len(payload)
        body = bytes(header + payload)
        out += body + _CRC.pack(_crc16(bytes((cls.crc_extra,)), _crc16(body[1:])))
        i = end
    return bytes(out)


# ---------------------------------------------------------------------------------------------
# Vehicle side, inbound: datagram -> checked frames -> SI requests

CARRIER_ATTITUDE_TARGET = "SET_ATTITUDE_TARGET"
CARRIER_ACTUATOR_CONTROL = "SET_ACTUATOR_CONTROL_TARGET"


class Control(NamedTuple):
    """A coefficient command (thesis §3.3.2), each in [-1, 1].

    ``stamp_ms``: the time_boot_ms of the state it answers (uint32, see :func:`time_boot_ms`), or
    -1 when a SET_ACTUATOR_CONTROL_TARGET time_usec is not a whole millisecond (matches nothing).
    """
    stamp_ms: int
    c_T: float
    c_My: float
    c_Mx: float
    carrier: str


class Rejected(NamedTuple):
    """A control message that may not be applied; ``field`` names the offending wire field."""
    field: str
    reason: str


class Reset(NamedTuple):
    """MAV_CMD_USER_1: start (N, E, D) m, yaw rad, target (N, E, D) m or None (keep the target)."""
    command: int
    start_ned: tuple[float, float, float]
    yaw: float
    target_ned: tuple[float, float, float] | None
    valid: bool                      # False: non-finite values or a partly-NaN target


class ResetMotion(NamedTuple):
    """MAV_CMD_USER_2: the motion of the flight just reset.

    ``vel_ned`` (N, E, D) m/s NED; roll ``phi`` and pitch ``theta`` rad; body FRD rates ``P``, ``Q`` rad/s.
    """
    command: int
    vel_ned: tuple[float, float, float]
    phi: float
    theta: float
    P: float
    Q: float
    valid: bool                      # False: a non-finite value


class Arm(NamedTuple):
    command: int
    arm: bool
    force: bool


class SetMode(NamedTuple):
    command: int
    base_mode: int
    custom_mode: int | None          # None: not a finite uint32


class MessageInterval(NamedTuple):
    """SET_MESSAGE_INTERVAL: interval_us -1 = disable, 0 = default rate, > 0 = interval."""
    command: int
    message_id: int
    interval_us: int


class GetMessageInterval(NamedTuple):
    command: int
    message_id: int


class RequestMessage(NamedTuple):
    command: int
    message_id: int


class OtherCommand(NamedTuple):
    """A command this vehicle does not implement (answered UNSUPPORTED)."""
    command: int


class ParamList(NamedTuple):
    pass


class ParamRead(NamedTuple):
    name: str
    index: int                       # -1: by name


class ParamSet(NamedTuple):
    name: str
    value: float


class Timesync(NamedTuple):
    tc1_ns: int
    ts1_ns: int


class FtpRequest(NamedTuple):
    seq: int
    session: int
    opcode: int


class MissionList(NamedTuple):
    mission_type: int


class SetupSigning(NamedTuple):
    pass


class Ignored(NamedTuple):
    """A well-formed message with nothing to do (HEARTBEAT, PING, REQUEST_DATA_STREAM, ...)."""
    name: str


class Inbound(NamedTuple):
    """One checked frame from a datagram."""
    request: NamedTuple
    sysid: int
    compid: int
    target: tuple[int, int] | None   # (target_system, target_component); None if untargeted
    signed: bool                     # carries a good, fresh signature (only with a key)
    changes_state: bool              # needs a signature when signing is required


class LinkCounters:
    """What the receiver dropped, by cause (reported in SYS_STATUS and at shutdown)."""
    __slots__ = ("datagrams", "frames", "malformed", "mavlink1", "unknown_id", "bad_signature")

    def __init__(self):
        self.datagrams = 0        # datagrams received
        self.frames = 0           # well-formed MAVLink 2 frames accepted
        self.malformed = 0        # garbage, truncated frames, bad CRC, bad flags
        self.mavlink1 = 0         # MAVLink 1 frames (MAVLink 2 only)
        self.unknown_id = 0       # message ids outside the common dialect
        self.bad_signature = 0    # signed frames whose signature is wrong or replayed

    @property
    def dropped(self) -> int:
        return self.malformed + self.mavlink1 + self.unknown_id + self.bad_signature


def _finite_in(v: float, lo: float, hi: float) -> bool:
    return math.isfinite(v) and lo <= v <= hi


def _decode_attitude_target(m) -> Control | Rejected:
    if m.type_mask != COEFFICIENT_TYPE_MASK:
        return Rejected("type_mask", f"must be {COEFFICIENT_TYPE_MASK} (coefficients), got {m.type_mask}")
    if not _finite_in(m.thrust, 0.0, 1.0):
        return Rejected("thrust", f"must be finite in [0, 1], got {m.thrust!r}")
    if not _finite_in(m.body_pitch_rate, -1.0, 1.0):
        return Rejected("body_pitch_rate", f"c_My must be finite in [-1, 1], got {m.body_pitch_rate!r}")
    if not _finite_in(m.body_roll_rate, -1.0, 1.0):
        return Rejected("body_roll_rate", f"c_Mx must be finite in [-1, 1], got {m.body_roll_rate!r}")
    return Control(m.time_boot_ms, 2.0 * m.thrust - 1.0, m.body_pitch_rate, m.body_roll_rate,
                   CARRIER_ATTITUDE_TARGET)


def _decode_actuator_target(m) -> Control | Rejected:
    if m.group_mlx != 0:
        return Rejected("group_mlx", f"must be 0, got {m.group_mlx}")
    c = m.controls
    if not _finite_in(c[3], 0.0, 1.0):
        return Rejected("controls[3]", f"thrust must be finite in [0, 1], got {c[3]!r}")
    if not _finite_in(c[1], -1.0, 1.0):
        return Rejected("controls[1]", f"c_My must be finite in [-1, 1], got {c[1]!r}")
    if not _finite_in(c[0], -1.0, 1.0):
        return Rejected("controls[0]", f"c_Mx must be finite in [-1, 1], got {c[0]!r}")
    stamp = time_boot_ms(m.time_usec) if m.time_usec % 1000 == 0 else -1
    return Control(stamp, 2.0 * c[3] - 1.0, c[1], c[0], CARRIER_ACTUATOR_CONTROL)


def _as_uint(v: float, limit: int) -> int | None:
    return int(v) if math.isfinite(v) and 0 <= v < limit and v == int(v) else None


def _msgid(v: float) -> int:
    """A message id from a float command param; -1 if it is not one."""
    mid = _as_uint(v, 2 ** 24)
    return -1 if mid is None else mid


def _decode_command(m, is_int: bool):
    cmd = m.command
    p1, p2, p4 = m.param1, m.param2, m.param4
    if cmd == MAV_CMD_RESET and not is_int:
        start = (m.param1, m.param2, m.param3)
        tgt = (m.param5, m.param6, m.param7)
        nan = [math.isnan(v) for v in tgt]
        valid = all(math.isfinite(v) for v in (*start, p4)) and (all(nan) or
                                                                 all(math.isfinite(v) for v in tgt))
        return Reset(cmd, start, p4, None if all(nan) else tgt, valid)
    if cmd == MAV_CMD_RESET_MOTION and not is_int:
        values = (m.param1, m.param2, m.param3, p4, m.param5, m.param6, m.param7)
        return ResetMotion(cmd, values[:3], p4, m.param5, m.param6, m.param7,
                           all(math.isfinite(v) for v in values))
    if cmd == CMD_ARM_DISARM:
        return Arm(cmd, p1 == 1.0, p2 == FORCE_ARM_MAGIC)
    if cmd == CMD_DO_SET_MODE:
        return SetMode(cmd, int(p1) if _as_uint(p1, 256) is not None else 0, _as_uint(p2, 2 ** 32))
    if cmd == CMD_SET_MESSAGE_INTERVAL:
        iv = int(p2) if math.isfinite(p2) and -1 <= p2 < 2 ** 31 else -2      # -2: invalid
        return MessageInterval(cmd, _msgid(p1), iv)
    if cmd == CMD_GET_MESSAGE_INTERVAL:
        return GetMessageInterval(cmd, _msgid(p1))
    if cmd == CMD_REQUEST_MESSAGE:
        return RequestMessage(cmd, _msgid(p1))
    if cmd == CMD_REQUEST_AUTOPILOT_CAPABILITIES:
        return RequestMessage(cmd, _M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    if cmd == CMD_GET_HOME_POSITION:
        return RequestMessage(cmd, _M.MAVLINK_MSG_ID_HOME_POSITION)
    return OtherCommand(cmd)


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.rstrip("\0")


# Requests that change nothing of the vehicle (allowed unsigned when signing is required);
# SET_MESSAGE_INTERVAL only changes what the requesting peer itself receives.
_READ_ONLY_REQUESTS = (RequestMessage, GetMessageInterval, MessageInterval, OtherCommand, ParamList,
                       ParamRead, Timesync, FtpRequest, MissionList, Ignored)

# msgid -> (decoder(msg) -> request, has target fields)
_DECODERS = {
    _M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: (_decode_attitude_target, True),
    _M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET: (_decode_actuator_target, True),
    _M.MAVLINK_MSG_ID_COMMAND_LONG: (lambda m: _decode_command(m, False), True),
    _M.MAVLINK_MSG_ID_COMMAND_INT: (lambda m: _decode_command(m, True), True),
    _M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: (lambda m: ParamList(), True),
    _M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: (lambda m: ParamRead(_param_name(m.param_id), m.param_index), True),
    _M.MAVLINK_MSG_ID_PARAM_SET: (lambda m: ParamSet(_param_name(m.param_id), m.param_value), True),
    _M.MAVLINK_MSG_ID_TIMESYNC: (lambda m: Timesync(m.tc1, m.ts1), False),
    _M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: (
        lambda m: FtpRequest(m.payload[0] | m.payload[1] << 8, m.payload[2], m.payload[3]), True),
    _M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: (lambda m: MissionList(m.mission_type), True),
    _M.MAVLINK_MSG_ID_SETUP_SIGNING: (lambda m: SetupSigning(), True),
    _M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: (
        lambda m: Rejected("SET_POSITION_TARGET_LOCAL_NED", "position setpoints are not supported; "
                           "send coefficients"), True),
}


class _Fields:
    """The decoded fields of a control message, by the names pymavlink gives them."""

    def __init__(self, **fields):
        self.__dict__.update(fields)


def _unpack_attitude_target(v: tuple) -> _Fields:
    # wire order: time_boot_ms, q[4], body_roll_rate, body_pitch_rate, body_yaw_rate, thrust,
    # target_system, target_component, type_mask
    return _Fields(time_boot_ms=v[0], q=list(v[1:5]), body_roll_rate=v[5], body_pitch_rate=v[6], body_yaw_rate=v[7],
                   thrust=v[8], target_system=v[9], target_component=v[10], type_mask=v[11])


def _unpack_actuator_target(v: tuple) -> _Fields:
    # wire order: time_usec, controls[8], group_mlx, target_system, target_component
    return _Fields(time_usec=v[0], controls=list(v[1:9]), group_mlx=v[9], target_system=v[10], target_component=v[11])


# The lockstep hot path: control messages are unpacked with one struct call instead of
# pymavlink's decode (a message object, its own CRC pass): tests/test_wire.py checks both agree
# field for field; bench/bench_sitl.py shows the step rate it buys.
_FAST_UNPACK = {
    _M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: (_M.MAVLink_set_attitude_target_message, _unpack_attitude_target),
    _M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET: (_M.MAVLink_set_actuator_control_target_message,
                                                    _unpack_actuator_target),
}


class Receiver:
    """Splits datagrams into checked MAVLink 2 frames and decodes them into :class:`Inbound` requests.

    Drops (and counts in :attr:`counters`) garbage, truncated or corrupted frames, MAVLink 1
    frames, unknown message ids and, with a key, frames whose signature is bad or replayed.
    ``fast`` (default) unpacks control messages directly (``_FAST_UNPACK``); False decodes every
    message with pymavlink (the reference the fast path is tested against).
    """

    def __init__(self, signing: Signing | None = None, fast: bool = True):
        self.signing = signing
        self.counters = LinkCounters()
        self._mav = mavlink2.MAVLink(None)      # decoder only: no key, signatures checked here
        self._fast = _FAST_UNPACK if fast else {}

    def receive(self, data: bytes) -> list[Inbound]:
        c = self.counters
        c.datagrams += 1
        out: list[Inbound] = []
        i, n = 0, len(data)
        if n == 0:
            c.malformed += 1
        while i < n:
            magic = data[i]
            if magic == 0xFE:                        # MAVLink 1: count, skip the frame
                c.mavlink1 += 1
                i += 8 + data[i + 1] if i + 1 < n else n
                continue
            if magic != 0xFD or i + 12 > n:
                c.malformed += 1                     # garbage (or a truncated header): skip the rest
                return out
            plen, flags = data[i + 1], data[i + 2]
            signed = flags & 1
            end = i + 12 + plen + (_SIGNATURE_LEN if signed else 0)
            if end > n or flags & ~1:
                c.malformed += 1
                return out
            frame = data[i:end]
            i = end
            msgid = frame[7] | frame[8] << 8 | frame[9] << 16
            cls = mavlink2.mavlink_map.get(msgid)
            if cls is None:
                c.unknown_id += 1
                continue
            good_sig = False
            if signed and self.signing is not None:
                good_sig = self.signing.verify(frame, frame[5], frame[6])
                if not good_sig:
                    c.bad_signature += 1
                    continue
            entry = _DECODERS.get(msgid)
            fast = self._fast.get(msgid)
            if fast is not None:
                crc_end = 10 + plen
                if _CRC.unpack_from(frame, crc_end)[0] != _crc16(bytes((cls.crc_extra,)), _crc16(frame[1:crc_end])):
                    c.malformed += 1
                    continue
                size = cls.unpacker.size            # MAVLink 2 trims trailing zero bytes: put them back
                m = fast[1](cls.unpacker.unpack(frame[10:crc_end].ljust(size, b"\0")[:size]))
                c.frames += 1
                request = entry[0](m)
                out.append(Inbound(request, frame[5], frame[6], (m.target_system, m.target_component), good_sig,
                                   not isinstance(request, _READ_ONLY_REQUESTS)))
                continue
            if entry is None:
                crc_end = 10 + plen
                if _CRC.unpack_from(frame, crc_end)[0] != _crc16(bytes((cls.crc_extra,)), _crc16(frame[1:crc_end])):
                    c.malformed += 1
                    continue
                c.frames += 1
                out.append(Inbound(Ignored(cls.msgname), frame[5], frame[6], None, good_sig, False))
                continue
            try:
                m = self._mav.decode(bytearray(frame))
            except (mavlink2.MAVError, struct.error, ValueError, TypeError):
                c.malformed += 1
                continue
            decoder, targeted = entry
            request = decoder(m)
            c.frames += 1
            target = (m.target_system, m.target_component) if targeted else None
            out.append(Inbound(request, frame[5], frame[6], target, good_sig,
                               not isinstance(request, _READ_ONLY_REQUESTS)))
        return out


# ---------------------------------------------------------------------------------------------
# Flight announcements (STATUSTEXT, severity INFO), built and parsed only here

class FlightEvent(NamedTuple):
    """A flight boundary: kind 'start' or 'end'; the end carries the outcome."""
    kind: str
    flight: int
    reason: str = ""                    # end: 'reset', 'crash', 'disarm', 'shutdown'
    final_distance_m: float = math.nan  # end: distance to the target when the flight ended
    min_distance_m: float = math.nan    # end: closest approach to the target
    reached: bool = False               # end: min distance <= sim target radius


_EVENT_RE = re.compile(r"FLT (\d+) (START|END)(?: (\w+) d=([\d.]+) min=([\d.]+) ok=([01]))?$")


def format_flight_event(ev: FlightEvent) -> str:
    """STATUSTEXT text (<= 50 characters), e.g. 'FLT 3 END crash d=4.21 min=0.37 ok=1'."""
    if ev.kind == "start":
        return f"FLT {ev.flight} START"
    d = min(ev.final_distance_m, 9999.99)
    dmin = min(ev.min_distance_m, 9999.99)
    return f"FLT {ev.flight} END {ev.reason} d={d:.2f} min={dmin:.2f} ok={int(ev.reached)}"


def parse_flight_event(text: str) -> FlightEvent | None:
    """The FlightEvent announced by a STATUSTEXT text, or None if the text is something else."""
    mt = _EVENT_RE.match(text.rstrip("\0"))
    if mt is None:
        return None
    if mt.group(2) == "START":
        return FlightEvent("start", int(mt.group(1)))
    if mt.group(3) is None:
        return None
    return FlightEvent("end", int(mt.group(1)), mt.group(3), float(mt.group(4)), float(mt.group(5)),
                       mt.group(6) == "1")


# ---------------------------------------------------------------------------------------------
# Client side: commands to the vehicle (pymavlink MAVLink object ``mav`` packs and signs them)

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
    return _pack(mav, mav.set_attitude_target_encode(
        stamp_ms & 0xFFFFFFFF, target[0], target[1], COEFFICIENT_TYPE_MASK, [1.0, 0.0, 0.0, 0.0],
        c_Mx, c_My, 0.0, (c_T + 1.0) / 2.0))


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


# ---------------------------------------------------------------------------------------------
# Client side: received pymavlink messages -> SI named tuples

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
    """HEARTBEAT: armed flag and MAV_STATE (CRITICAL/EMERGENCY after a crash, until reset)."""
    armed: bool
    system_status: int
    custom_mode: int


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
    return VehicleStatus(bool(m.base_mode & _M.MAV_MODE_FLAG_SAFETY_ARMED), m.system_status, m.custom_mode)


def decode_param_value(m) -> ParamValue:
    return ParamValue(_param_name(m.param_id), m.param_value, m.param_index, m.param_count)


def decode_command_ack(m) -> CommandAck:
    try:
        result = Result(m.result)
    except ValueError:
        result = m.result
    return CommandAck(m.command, result)


def decode_statustext(m) -> str:
    return _param_name(m.text)
