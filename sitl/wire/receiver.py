"""The vehicle's inbound side: a datagram split into checked MAVLink 2 frames (MAVLink 2 only, CRC,
optional signature) and each decoded into an SI request tuple (:class:`Control`, :class:`Reset`,
:class:`ResetMotion`, :class:`Arm`, ...) by :class:`Receiver`.

The coefficient convention (DESIGN §3, thesis §3.3.2): the action (c_T, c_My, c_Mx), each in
[-1, 1], travels as SET_ATTITUDE_TARGET with type_mask 132 (``thrust`` = (c_T + 1)/2,
``body_pitch_rate`` = c_My, ``body_roll_rate`` = c_Mx) or as SET_ACTUATOR_CONTROL_TARGET group 0
(controls[0] = c_Mx, [1] = c_My, [3] = (c_T + 1)/2). The stamp (``time_boot_ms``, or
``time_usec`` / 1000) is the sim time of the state the command answers (lockstep).
"""
from __future__ import annotations

import math
import struct
from typing import NamedTuple

from sitl.wire.protocol import (CMD_ARM_DISARM, CMD_DO_SET_MODE, CMD_GET_HOME_POSITION, CMD_GET_MESSAGE_INTERVAL,
                                CMD_REQUEST_AUTOPILOT_CAPABILITIES, CMD_REQUEST_MESSAGE, CMD_SET_MESSAGE_INTERVAL,
                                COEFFICIENT_TYPE_MASK, FORCE_ARM_MAGIC, MAV_CMD_RESET, MAV_CMD_RESET_MOTION,
                                SIGNATURE_LEN, crc16_rows, crc_ok, mavlink2, text_field, time_boot_ms,
                                unpack_payload)
from sitl.wire import navigation
from sitl.wire.signing import Signing

__all__ = ["CARRIER_ATTITUDE_TARGET", "CARRIER_ACTUATOR_CONTROL", "Control", "Rejected", "Reset",
           "ResetMotion", "Arm", "SetMode", "MessageInterval", "GetMessageInterval", "RequestMessage",
           "OtherCommand", "ParamList", "ParamRead", "ParamSet", "Timesync", "FtpRequest", "MissionList",
           "SetupSigning", "Ignored", "ControlRun", "RUN_MIN", "Inbound", "LinkCounters", "Receiver"]


_M = mavlink2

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
    """DO_SET_MODE: param1 base mode, param2 the custom mode (generic identity) or PX4's main mode,
    param3 PX4's sub mode."""
    command: int
    base_mode: int
    custom_mode: int | None          # None: not a finite uint32
    sub_mode: int | None             # None: not a finite uint8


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


class ControlRun(NamedTuple):
    """A datagram of n >= RUN_MIN coefficient commands (SET_ATTITUDE_TARGET, type_mask 132, unsigned,
    every one valid), decoded at once: one vehicle of many each (DESIGN §3 "Many vehicles in one
    process"). Lists in frame order; :meth:`inbounds` gives the frames as n :class:`Inbound` of
    :class:`Control` requests, exactly what the frame-by-frame path would give."""
    data: bytes                      # the datagram
    frame_len: int                   # every frame has this many bytes
    src: list                        # (sysid, compid) of each frame's sender
    target: list                     # (target_system, target_component)
    stamp_ms: list
    commands: object                 # n x 3 float array: (c_T, c_My, c_Mx) of each frame

    def frame(self, k: int) -> bytes:
        return self.data[k * self.frame_len:(k + 1) * self.frame_len]

    def inbounds(self) -> list:
        return [Inbound(Control(stamp, c_T, c_My, c_Mx, CARRIER_ATTITUDE_TARGET), *src, target, False, True,
                        self.frame(k))
                for k, (stamp, (c_T, c_My, c_Mx), src, target)
                in enumerate(zip(self.stamp_ms, self.commands.tolist(), self.src, self.target))]


RUN_MIN = 32                         # below this many commands a datagram is decoded frame by frame


class Inbound(NamedTuple):
    """One checked frame from a datagram."""
    request: NamedTuple
    sysid: int
    compid: int
    target: tuple[int, int] | None   # (target_system, target_component); None if untargeted
    signed: bool                     # carries a good, fresh signature (only with a key)
    changes_state: bool              # needs a signature when signing is required
    frame: bytes                     # the frame's wire bytes (a vehicle of many records its own frames)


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


def _attitude_target_decoder(other):
    """SET_ATTITUDE_TARGET's decoder: type_mask 132 the coefficients, any other mask ``other(m)``.
    (A closure, so that the coefficients' path, the lockstep hot path, is the same code and cost
    for both identities.)"""
    def decode(m) -> Control | Rejected:
        if m.type_mask != COEFFICIENT_TYPE_MASK:
            return other(m)
        if not _finite_in(m.thrust, 0.0, 1.0):
            return Rejected("thrust", f"must be finite in [0, 1], got {m.thrust!r}")
        if not _finite_in(m.body_pitch_rate, -1.0, 1.0):
            return Rejected("body_pitch_rate", f"c_My must be finite in [-1, 1], got {m.body_pitch_rate!r}")
        if not _finite_in(m.body_roll_rate, -1.0, 1.0):
            return Rejected("body_roll_rate", f"c_Mx must be finite in [-1, 1], got {m.body_roll_rate!r}")
        return Control(m.time_boot_ms, 2.0 * m.thrust - 1.0, m.body_pitch_rate, m.body_roll_rate,
                       CARRIER_ATTITUDE_TARGET)
    return decode


_decode_attitude_target = _attitude_target_decoder(
    lambda m: Rejected("type_mask", f"must be {COEFFICIENT_TYPE_MASK} (coefficients), got {m.type_mask}"))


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
        return SetMode(cmd, int(p1) if _as_uint(p1, 256) is not None else 0, _as_uint(p2, 2 ** 32),
                       _as_uint(m.param3, 256))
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


def _decode_autopilot_command(m, is_int: bool):
    """The autopilot identity's commands: the navigation commands, else as the generic identity."""
    request = navigation.decode_navigation_command(m, is_int)
    return _decode_command(m, is_int) if request is None else request


# Requests that change nothing of the vehicle (allowed unsigned when signing is required);
# SET_MESSAGE_INTERVAL only changes what the requesting peer itself receives.
_READ_ONLY_REQUESTS = (RequestMessage, GetMessageInterval, MessageInterval, OtherCommand, ParamList,
                       ParamRead, Timesync, FtpRequest, MissionList, Ignored, navigation.MissionRequest,
                       navigation.MissionAck)

# msgid -> (decoder(msg) -> request, has target fields)
_DECODERS = {
    _M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: (_decode_attitude_target, True),
    _M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET: (_decode_actuator_target, True),
    _M.MAVLINK_MSG_ID_COMMAND_LONG: (lambda m: _decode_command(m, False), True),
    _M.MAVLINK_MSG_ID_COMMAND_INT: (lambda m: _decode_command(m, True), True),
    _M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: (lambda m: ParamList(), True),
    _M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: (lambda m: ParamRead(text_field(m.param_id), m.param_index), True),
    _M.MAVLINK_MSG_ID_PARAM_SET: (lambda m: ParamSet(text_field(m.param_id), m.param_value), True),
    _M.MAVLINK_MSG_ID_TIMESYNC: (lambda m: Timesync(m.tc1, m.ts1), False),
    _M.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: (
        lambda m: FtpRequest(m.payload[0] | m.payload[1] << 8, m.payload[2], m.payload[3]), True),
    _M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: (lambda m: MissionList(m.mission_type), True),
    _M.MAVLINK_MSG_ID_SETUP_SIGNING: (lambda m: SetupSigning(), True),
    _M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: (
        lambda m: Rejected("SET_POSITION_TARGET_LOCAL_NED", "position setpoints are not supported; "
                           "send coefficients"), True),
}

# --identity px4: the navigation commands, the mission protocol, SET_MODE and the standard setpoints
_AUTOPILOT_DECODERS = {
    **_DECODERS,
    **navigation.NAVIGATION_DECODERS,
    _M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: (_attitude_target_decoder(navigation.decode_attitude_setpoint), True),
    _M.MAVLINK_MSG_ID_COMMAND_LONG: (lambda m: _decode_autopilot_command(m, False), True),
    _M.MAVLINK_MSG_ID_COMMAND_INT: (lambda m: _decode_autopilot_command(m, True), True),
}


class _AttitudeTargetFields(NamedTuple):
    """SET_ATTITUDE_TARGET's fields in wire order (one struct unpack), by pymavlink's names (q in four)."""
    time_boot_ms: int
    q_w: float
    q_x: float
    q_y: float
    q_z: float
    body_roll_rate: float
    body_pitch_rate: float
    body_yaw_rate: float
    thrust: float
    target_system: int
    target_component: int
    type_mask: int

    @property
    def q(self) -> tuple[float, float, float, float]:
        return self[1:5]


class _ActuatorTargetFields(NamedTuple):
    """SET_ACTUATOR_CONTROL_TARGET's fields in wire order, by pymavlink's names (``controls`` as a list)."""
    time_usec: int
    control_0: float
    control_1: float
    control_2: float
    control_3: float
    control_4: float
    control_5: float
    control_6: float
    control_7: float
    group_mlx: int
    target_system: int
    target_component: int

    @property
    def controls(self) -> list[float]:
        return list(self[1:9])


# The lockstep hot path: control messages are unpacked with one struct call into a named tuple
# (the decoder reads it by pymavlink's field names) instead of pymavlink's decode (a message
# object, its own CRC pass): tests/test_wire.py checks both agree request for request;
# bench/bench_sitl.py shows the step rate it buys.
_ATTITUDE_TARGET_SIZE = _M.MAVLink_set_attitude_target_message.unpacker.size
_ATTITUDE_TARGET_CRC_EXTRA = _M.MAVLink_set_attitude_target_message.crc_extra
_RUN_HEADER = [0, 1, 2, 7, 8, 9]      # control_run: the header bytes every frame of a run shares
_RUN_ARRAYS = None                    # control_run: the shared header (filled per datagram) and the lower
                                      # bounds of thrust, pitch, roll (numpy, made once)
_ATTITUDE_TARGET_RECORD = [("time_boot_ms", "<u4"), ("q", "<f4", 4), ("body_roll_rate", "<f4"),
                           ("body_pitch_rate", "<f4"), ("body_yaw_rate", "<f4"), ("thrust", "<f4"),
                           ("target_system", "u1"), ("target_component", "u1"), ("type_mask", "u1")]


def _offsets(record) -> dict:
    """Each field's byte offset in a payload laid out as ``record`` (numpy codes ending in the size)."""
    out, at = {}, 0
    for name, code, *count in record:
        out[name] = at
        at += int(code[-1]) * (count[0] if count else 1)
    out["end"] = at
    return out


# SET_ATTITUDE_TARGET's fields by byte offset in the frame (after the 10 header bytes). A run needs its
# frames to reach type_mask, the last of these: with the coefficients' nonzero mask MAVLink 2's
# trimming never cuts into them, so they are read where they lie
_AT = {name: 10 + at for name, at in _offsets(_ATTITUDE_TARGET_RECORD).items()}
assert (_AT["body_pitch_rate"], _AT["thrust"], _AT["target_component"]) == (
    _AT["body_roll_rate"] + 4, _AT["body_roll_rate"] + 12, _AT["target_system"] + 1)

_FAST_UNPACK = {
    _M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: _AttitudeTargetFields._make,
    _M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET: _ActuatorTargetFields._make,
}


class Receiver:
    """Splits datagrams into checked MAVLink 2 frames and decodes them into :class:`Inbound` requests.

    Drops (and counts in :attr:`counters`) garbage, truncated or corrupted frames, MAVLink 1
    frames, unknown message ids and, with a key, frames whose signature is bad or replayed.
    ``fast`` (default) unpacks control messages directly (``_FAST_UNPACK``); False decodes every
    message with pymavlink (the reference the fast path is tested against). ``autopilot`` (the px4
    identity) also decodes the autopilot face's messages (sitl/wire/navigation.py).
    """

    def __init__(self, signing: Signing | None = None, fast: bool = True, autopilot: bool = False):
        self.signing = signing
        self.counters = LinkCounters()
        self._mav = mavlink2.MAVLink(None)      # decoder only: no key, signatures checked here
        self._fast = _FAST_UNPACK if fast else {}
        self._decoders = _AUTOPILOT_DECODERS if autopilot else _DECODERS

    def control_run(self, data: bytes) -> ControlRun | None:
        """``data`` decoded as a :class:`ControlRun` if it is one (a pilot stepping many vehicles), else
        None: then :meth:`receive` decodes it frame by frame (its errors counted and answered there).
        The frames are checked (CRCs by :func:`crc16_rows`) and unpacked as rows of one numpy array."""
        n = len(data)
        if (n < RUN_MIN * 12 or self.signing is not None or data[0] != 0xFD or data[2] != 0
                or data[7] | data[8] << 8 | data[9] << 16 != _M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET):
            return None
        plen = data[1]
        flen = 12 + plen
        if n % flen or n // flen < RUN_MIN or not _AT["end"] - 10 <= plen <= _ATTITUDE_TARGET_SIZE:
            return None
        import numpy as np
        global _RUN_ARRAYS
        if _RUN_ARRAYS is None:
            _RUN_ARRAYS = (np.array([0xFD, 0, 0, 0, 0, 0], np.uint8), np.array([0.0, -1.0, -1.0]))
        header, low = _RUN_ARRAYS
        header[1], header[3:] = plen, (data[7], data[8], data[9])
        k = n // flen
        A = np.frombuffer(data, np.uint8).reshape(k, flen)
        if np.count_nonzero(A[:, _RUN_HEADER] != header):
            return None                                          # magic, length, flags, message id of every frame
        if (crc16_rows(A[:, 1:10 + plen], _ATTITUDE_TARGET_CRC_EXTRA)
                != A[:, 10 + plen:12 + plen].copy().view("<u2")[:, 0]).any():
            return None
        # roll, pitch, yaw rates and thrust lie side by side: one copy, then (thrust, pitch, roll) per row
        r = _AT["body_roll_rate"]
        C = A[:, r:r + 16].copy().view("<f4")[:, [3, 1, 0]].astype(float)     # (k, 3)
        # in range (NaN fails every comparison): thrust in [0, 1], the two moments in [-1, 1]
        if np.count_nonzero(A[:, _AT["type_mask"]] != COEFFICIENT_TYPE_MASK) or not ((C >= low) & (C <= 1.0)).all():
            return None                                         # Rejected ones: frame by frame
        self.counters.datagrams += 1
        self.counters.frames += k
        C[:, 0] = 2.0 * C[:, 0] - 1.0                           # c_T from the thrust field, as one by one
        t, ts = _AT["time_boot_ms"], _AT["target_system"]
        return ControlRun(data, flen, list(zip(A[:, 5].tolist(), A[:, 6].tolist())),
                          list(zip(A[:, ts].tolist(), A[:, ts + 1].tolist())),
                          A[:, t:t + 4].copy().view("<u4")[:, 0].tolist(), C)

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
            end = i + 12 + plen + (SIGNATURE_LEN if signed else 0)
            if end > n or flags & ~1:
                c.malformed += 1
                return out
            frame = data if i == 0 and end == n else data[i:end]   # one frame per datagram: no copy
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
            entry = self._decoders.get(msgid)
            fast = self._fast.get(msgid)
            if fast is not None:                     # control: a request from one struct call
                if not crc_ok(frame, 0, plen, cls.crc_extra):
                    c.malformed += 1
                    continue
                m = fast(unpack_payload(frame, 0, plen, cls.unpacker))
                c.frames += 1
                # control requests (Control, Rejected) all change state
                out.append(Inbound(entry[0](m), frame[5], frame[6], (m.target_system, m.target_component), good_sig,
                                   True, frame))
                continue
            if entry is None:
                if not crc_ok(frame, 0, plen, cls.crc_extra):
                    c.malformed += 1
                    continue
                c.frames += 1
                out.append(Inbound(Ignored(cls.msgname), frame[5], frame[6], None, good_sig, False, frame))
                continue
            try:
                m = self._mav.decode(bytearray(frame))
            except (mavlink2.MAVError, struct.error, ValueError, TypeError):
                c.malformed += 1
                continue
            decoder, targeted = entry
            request = decoder(m)
            c.frames += 1
            target = ((m.target_system, m.target_component) if targeted is True
                      else (m.target_system, 0) if targeted else None)   # "system": SET_MODE names no component
            out.append(Inbound(request, frame[5], frame[6], target, good_sig,
                               not isinstance(request, _READ_ONLY_REQUESTS), frame))
        return out
