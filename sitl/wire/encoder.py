"""The vehicle's outbound messages: frames built from SI values (:class:`Encoder`), and recorded
datagrams made safe to keep (:func:`strip_signatures`).

``state`` arguments are `sitl.vehicle.VehicleState` snapshots (SI: x, y, z m NED; x_dot, y_dot,
z_dot m/s NED; theta, phi, psi rad; P, Q, R rad/s body FRD; c_T, c_My, c_Mx). MAVLink units
(ms, cm, mm, 1e-7 deg, cdeg) appear only here and in the client codec.
"""
from __future__ import annotations

import math
import struct
from typing import TYPE_CHECKING

from sitl.frames import Euler, ned_to_geodetic, quaternion_from_euler
from sitl.wire.navigation import mission_item_xy_ints
from sitl.wire.protocol import (AUTOPILOT_GENERIC, CAPABILITIES, CRC, MAV_COMP_ID_AUTOPILOT1, SIGNATURE_LEN,
                                STATUSTEXT_LEN, LandedState, MissionResult, MissionState, Result, Severity,
                                SystemStatus, crc16, crc16_rows, frame_v2, mavlink2,
                                time_boot_ms)
from sitl.wire.signing import Signing

__all__ = ["Framer", "Encoder", "strip_signatures"]


if TYPE_CHECKING:
    from sitl.wire.navigation import MissionItem
    from sitl.wire.receiver import FtpRequest

# POSITION_TARGET_LOCAL_NED.type_mask: position only (velocity, acceleration, yaw, yaw rate ignored)
_POSITION_ONLY = (mavlink2.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink2.POSITION_TARGET_TYPEMASK_VY_IGNORE
                  | mavlink2.POSITION_TARGET_TYPEMASK_VZ_IGNORE | mavlink2.POSITION_TARGET_TYPEMASK_AX_IGNORE
                  | mavlink2.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink2.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                  | mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE | mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)


class Framer:
    """Builds MAVLink 2 frames from a pymavlink message class and its fields in wire order
    (:func:`~sitl.wire.protocol.frame_v2`), and owns the sequence number and the optional signature."""

    def __init__(self, sysid: int, compid: int, signing: Signing | None = None):
        self.sysid = sysid
        self.compid = compid
        self.signing = signing
        self.seq = 0

    def frame(self, cls, *fields) -> bytes:
        """One frame of message class ``cls`` (e.g. MAVLink_attitude_message) from wire-order fields."""
        seq = self.seq
        self.seq = (seq + 1) & 0xFF
        return frame_v2(cls, fields, seq, self.sysid, self.compid, self.signing)


def _clamp_i16(v: float) -> int:
    return max(-32768, min(32767, int(round(v))))


_M = mavlink2
_LPN, _ATT, _ATTQ = (_M.MAVLink_local_position_ned_message, _M.MAVLink_attitude_message,
                     _M.MAVLink_attitude_quaternion_message)
# Encoder.state_frames_many: the three payloads of a lockstep reply, as 32-bit words per vehicle:
# LOCAL_POSITION_NED (time_boot_ms, x..vz), ATTITUDE (time_boot_ms, roll..yawspeed), ATTITUDE_QUATERNION
# (time_boot_ms, q, rates, repr_offset_q: zeros)
_PAYLOAD_WORDS = 7 + 7 + 12
_TIME_WORDS = [0, 7, 14]
_FLOAT_WORDS = list(range(1, 7)) + list(range(8, 14)) + list(range(15, 22))
_SLOTS = ((0, 28), (28, 28), (56, 48))                 # (byte offset, size) of each payload
_ROW = 12 + 48                                         # the longest frame: header, payload, CRC
_COLUMNS = None                                        # np.arange(_ROW), made with numpy
_0_1_2 = None
_CRC_EXTRA = [c.crc_extra for c in (_LPN, _ATT, _ATTQ)]
_TEMPLATES: dict = {}


def _frame_template(encoders) -> tuple:
    """(a fresh (n, 3, _ROW) byte matrix with what the n encoders' reply frames share: magic, flags,
    sysid, compid, message ids; the encoders' framers). Kept per fleet of encoders (the same ones
    every step), keyed by their identities: the entry holds the encoders, so no key is reused."""
    import numpy as np
    global _COLUMNS, _0_1_2
    key = tuple(map(id, encoders))
    entry = _TEMPLATES.get(key)
    if entry is None:
        if len(_TEMPLATES) > 64:
            _TEMPLATES.clear()
        T = np.zeros((len(encoders), 3, _ROW), np.uint8)
        T[:, :, 0] = 0xFD
        T[:, :, 5] = np.array([enc.framer.sysid for enc in encoders])[:, None]
        T[:, :, 6] = np.array([enc.framer.compid for enc in encoders])[:, None]
        T[:, :, 7:10] = [[c.id & 0xFF, (c.id >> 8) & 0xFF, c.id >> 16] for c in (_LPN, _ATT, _ATTQ)]
        entry = _TEMPLATES[key] = (T, [enc.framer for enc in encoders], list(encoders))
        _COLUMNS, _0_1_2 = np.arange(_ROW), np.arange(3)
    return entry[0].copy(), entry[1]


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
    def heartbeat(self, armed: bool, custom_mode: int, status: SystemStatus, autopilot: int = AUTOPILOT_GENERIC) -> bytes:
        """``autopilot``: AUTOPILOT_GENERIC or AUTOPILOT_PX4 (then ``custom_mode`` is PX4's encoding)."""
        base_mode = _M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (_M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        return self._frame(_M.MAVLink_heartbeat_message, custom_mode, _M.MAV_TYPE_QUADROTOR,
                           autopilot, base_mode, int(status), 3)

    def local_position(self, t_us: int, s) -> bytes:
        return self._frame(_M.MAVLink_local_position_ned_message, time_boot_ms(t_us),
                           s.x, s.y, s.z, s.x_dot, s.y_dot, s.z_dot)

    def attitude(self, t_us: int, s) -> bytes:
        # ATTITUDE.rollspeed/pitchspeed/yawspeed carry the body rates P, Q, R (as PX4 does).
        return self._frame(_M.MAVLink_attitude_message, time_boot_ms(t_us),
                           s.phi, s.theta, s.psi, s.P, s.Q, s.R)

    def state_frames(self, t_us: int, s) -> list[bytes]:
        """LOCAL_POSITION_NED, ATTITUDE, ATTITUDE_QUATERNION of state ``s`` at ``t_us``: a lockstep
        reply, the same bytes as the three methods in turn (one call: a fleet frames 3 N a batch)."""
        t = time_boot_ms(t_us)
        frame = self._frame
        P, Q, R = s.P, s.Q, s.R
        w, x, y, z = quaternion_from_euler(Euler(phi=s.phi, theta=s.theta, psi=s.psi))   # FRD -> NED attitude
        return [frame(_M.MAVLink_local_position_ned_message, t, s.x, s.y, s.z, s.x_dot, s.y_dot, s.z_dot),
                frame(_M.MAVLink_attitude_message, t, s.phi, s.theta, s.psi, P, Q, R),
                frame(_M.MAVLink_attitude_quaternion_message, t, w, x, y, z, P, Q, R, 0.0, 0.0, 0.0, 0.0)]

    @staticmethod
    def state_frames_many(encoders: list["Encoder"], cols: dict) -> list[bytes]:
        """:meth:`state_frames` of N vehicles at once, each by its own encoder (sequence, sysid): per
        vehicle its three frames as one bytes, the bytes ``b"".join(enc.state_frames(...))`` gives.

        ``cols`` are the states as columns (sitl.vehicle.state_columns: numpy arrays of N, and
        ``t_us`` an int64 array). The 3 N frames are rows of one byte matrix: payloads packed as
        32-bit words (float64 to float32 rounds as struct does), quaternions on arrays with the same
        operations, trailing zeros trimmed by a mask, CRCs by :func:`crc16_rows`. Unsigned links."""
        import numpy as np
        from sitl.frames import quaternion_from_euler_arrays
        n = len(encoders)
        w, x, y, z = quaternion_from_euler_arrays(cols["theta"], cols["phi"], cols["psi"])
        c = cols
        by_word = np.zeros((_PAYLOAD_WORDS, n), "<u4")   # word j of the payloads of every vehicle: row j
        t = time_boot_ms(c["t_us"])
        for j in _TIME_WORDS:
            by_word[j] = t
        f32 = by_word.view("<f4")                        # float64 to float32 as struct rounds
        for j, column in zip(_FLOAT_WORDS, (
                c["x"], c["y"], c["z"], c["x_dot"], c["y_dot"], c["z_dot"],           # LOCAL_POSITION_NED
                c["phi"], c["theta"], c["psi"], c["P"], c["Q"], c["R"],               # ATTITUDE
                w, x, y, z, c["P"], c["Q"], c["R"])):                                # ATTITUDE_QUATERNION
            f32[j] = column
        raw = by_word.T.copy().view(np.uint8)            # each vehicle's three payloads, in wire order
        F, framers = _frame_template(encoders)           # frame j of vehicle k: row [k, j]
        # MAVLink 2 trims a payload's trailing zero bytes. The usual case: every vehicle's payload has
        # the length of the first one's (the yaw rate R is 0 for all of them, M_z being 0), checked
        # by one column that must be nonzero and the columns after it, which must be zeros
        uniform = []
        for a, size in _SLOTS:
            length = len(raw[0, a:a + size].tobytes().rstrip(b"\0"))
            same = (length > 0 and np.count_nonzero(raw[:, a + length - 1]) == n
                    and not np.count_nonzero(raw[:, a + length:a + size]))
            uniform.append(length if same else None)
        for j, (a, size) in enumerate(_SLOTS):
            F[:, j, 10:10 + size] = raw[:, a:a + size]
        if None not in uniform:
            L = np.array(uniform)[None, :].repeat(n, 0)
        else:
            L = np.empty((n, 3), np.int64)               # payload lengths after MAVLink 2's trimming
            for j, (a, size) in enumerate(_SLOTS):
                nz = raw[:, a:a + size] != 0
                L[:, j] = np.where(nz.any(1), size - np.argmax(nz[:, ::-1], 1), 1)
            uniform = [int(L[0, j]) if (L[:, j] == L[0, j]).all() else None for j in range(3)]
        F[:, :, 1] = L
        seqs = np.array([fr.seq for fr in framers])      # each encoder's next three sequence numbers
        F[:, :, 4] = (seqs[:, None] + _0_1_2) & 0xFF
        for fr, seq in zip(framers, ((seqs + 3) & 0xFF).tolist()):
            fr.seq = seq
        crc = np.empty((n, 3), np.int64)
        for j in range(3):                               # the CRC over header and payload, by length
            if uniform[j] is not None:
                crc[:, j] = crc16_rows(F[:, j, 1:10 + uniform[j]], _CRC_EXTRA[j])
                continue
            for length in np.unique(L[:, j]).tolist():
                r = np.flatnonzero(L[:, j] == length)
                crc[r, j] = crc16_rows(F[r, j, 1:10 + length], _CRC_EXTRA[j])
        rows = F.reshape(3 * n, _ROW)
        Lr = L.ravel()
        at = np.arange(3 * n)
        crc = crc.ravel()
        rows[at, 10 + Lr] = crc & 0xFF
        rows[at, 11 + Lr] = crc >> 8
        if None not in uniform:                          # every vehicle's three frames: the same length
            out = np.concatenate([F[:, j, :12 + uniform[j]] for j in range(3)], 1).tobytes()
            k = 36 + sum(uniform)
            return [out[i:i + k] for i in range(0, n * k, k)]
        size = 12 + L                                     # frame bytes: header, payload, CRC
        out = F[_COLUMNS < size[..., None]].tobytes()
        cuts = [0] + np.cumsum(size.sum(1)).tolist()
        return [out[cuts[k]:cuts[k + 1]] for k in range(n)]

    def attitude_quaternion(self, t_us: int, s) -> bytes:
        w, x, y, z = quaternion_from_euler(Euler(phi=s.phi, theta=s.theta, psi=s.psi))   # FRD -> NED attitude
        return self._frame(_M.MAVLink_attitude_quaternion_message, time_boot_ms(t_us),
                           w, x, y, z, s.P, s.Q, s.R, 0.0, 0.0, 0.0, 0.0)

    def global_position(self, t_us: int, s, origin: tuple[float, float, float]) -> bytes:
        lat, lon, alt = ned_to_geodetic(origin, s.x, s.y, s.z)
        hdg = int(round(math.degrees(s.psi) * 100)) % 36000            # cdeg, 0..35999
        return self._frame(_M.MAVLink_global_position_int_message, time_boot_ms(t_us),
                           int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                           int(round(-s.z * 1000)),
                           _clamp_i16(s.x_dot * 100), _clamp_i16(s.y_dot * 100), _clamp_i16(s.z_dot * 100), hdg)

    def position_target(self, t_us: int, target_ned: tuple[float, float, float] | None,
                        velocity_ned: tuple[float, float, float] | None = None) -> bytes:
        """The current target: a position (m, NED), a velocity (m/s, NED), or both (the mask says which)."""
        mask = _POSITION_ONLY
        if velocity_ned is not None:
            mask &= ~(_M.POSITION_TARGET_TYPEMASK_VX_IGNORE | _M.POSITION_TARGET_TYPEMASK_VY_IGNORE
                      | _M.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
        else:
            velocity_ned = (0.0, 0.0, 0.0)
        if target_ned is None:
            mask |= (_M.POSITION_TARGET_TYPEMASK_X_IGNORE | _M.POSITION_TARGET_TYPEMASK_Y_IGNORE
                     | _M.POSITION_TARGET_TYPEMASK_Z_IGNORE)
            target_ned = (0.0, 0.0, 0.0)
        return self._frame(_M.MAVLink_position_target_local_ned_message, time_boot_ms(t_us),
                           target_ned[0], target_ned[1], target_ned[2], *velocity_ned, 0.0, 0.0, 0.0,
                           0.0, 0.0, mask, _M.MAV_FRAME_LOCAL_NED)

    def actuator_target(self, t_us: int, c_T: float, c_My: float, c_Mx: float) -> bytes:
        """ACTUATOR_CONTROL_TARGET group 0: the applied coefficients (controls[3] = (c_T+1)/2)."""
        return self._frame(_M.MAVLink_actuator_control_target_message, t_us,
                           c_Mx, c_My, 0.0, (c_T + 1.0) / 2.0, 0.0, 0.0, 0.0, 0.0, 0)

    def sys_status(self, armed: bool, crashed: bool, stabilizing: bool, load_permille: int,
                   drop_rate_cpercent: int, errors_comm: int, errors: tuple[int, int, int, int],
                   positioning: bool | None = None) -> bytes:
        """SYS_STATUS with truthful sensor bits and the receiver's drop/error counters.

        Present, enabled and healthy: gyro, accel, mag and GPS (ideal sensors: the sim's ground
        truth, also flagged EXTERNAL_GROUND_TRUTH) and the pre-arm check (unhealthy after a
        crash: reset first). Motor outputs: enabled while armed, unhealthy after a crash.
        Attitude stabilization and altitude control: enabled only while the failsafe hover
        flies. No battery, barometer, RC or geofence is simulated, so none is present; the
        geofence health bit is set all the same (no fence, so no breach: MAVProxy reads a clear
        GEOFENCE health bit as "fence breach" even when no fence is present).
        ``positioning`` (the px4 identity; None: generic): XY position control is present, and
        enabled, with attitude and altitude control, while a mode flies the onboard cascade
        (then ``stabilizing`` is true too).
        """
        sensors = (_M.MAV_SYS_STATUS_SENSOR_3D_GYRO | _M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                   | _M.MAV_SYS_STATUS_SENSOR_3D_MAG | _M.MAV_SYS_STATUS_SENSOR_GPS
                   | _M.MAV_SYS_STATUS_SENSOR_EXTERNAL_GROUND_TRUTH)
        prearm, motors = _M.MAV_SYS_STATUS_PREARM_CHECK, _M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        control = _M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | _M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
        if positioning is not None:
            xy = _M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            present_control = control | xy
            control = present_control if positioning else control
        else:
            present_control = control
        present = sensors | prearm | motors | present_control
        enabled = sensors | prearm | (motors if armed else 0) | (control if stabilizing else 0)
        health = sensors | present_control | _M.MAV_SYS_STATUS_GEOFENCE | (0 if crashed else prearm | motors)
        sat = [min(int(e), 0xFFFF) for e in errors]
        # voltage UINT16_MAX, current -1, remaining -1: there is no battery model.
        return self._frame(_M.MAVLink_sys_status_message, present, enabled, health, min(load_permille, 1000),
                           0xFFFF, -1, min(drop_rate_cpercent, 10000), min(errors_comm, 0xFFFF),
                           sat[0], sat[1], sat[2], sat[3], -1, 0, 0, 0)

    def home_position(self, t_us: int, origin: tuple[float, float, float],
                      home_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> bytes:
        """Home at NED point ``home_ned`` (m) of the frame whose origin is ``origin`` (lat, lon deg, alt m AMSL)."""
        lat, lon, alt = ned_to_geodetic(origin, *home_ned)
        return self._frame(_M.MAVLink_home_position_message, int(round(lat * 1e7)), int(round(lon * 1e7)),
                           int(round(alt * 1000)), home_ned[0], home_ned[1], home_ned[2], 1.0, 0.0, 0.0, 0.0,
                           0.0, 0.0, 0.0, t_us)

    def extended_sys_state(self, on_ground: bool, landed: LandedState | None = None) -> bytes:
        """Landed state ``landed``; without it ON_GROUND or IN_AIR from ``on_ground``."""
        if landed is None:
            landed = LandedState.ON_GROUND if on_ground else LandedState.IN_AIR
        return self._frame(_M.MAVLink_extended_sys_state_message, _M.MAV_VTOL_STATE_UNDEFINED, int(landed))

    def system_time(self, unix_us: int, t_us: int) -> bytes:
        return self._frame(_M.MAVLink_system_time_message, unix_us, time_boot_ms(t_us))

    # -- answers -------------------------------------------------------------------------------
    def command_ack(self, command: int, result: Result, target: tuple[int, int]) -> bytes:
        return self._frame(_M.MAVLink_command_ack_message, command, int(result), 0, 0, target[0], target[1])

    def autopilot_version(self, sw_version: int, uid: int, capabilities: int = CAPABILITIES) -> bytes:
        """Our own version and capabilities; vendor and product ids 0: a simulation, no board (USB ids)."""
        zeros8 = (0,) * 8
        return self._frame(_M.MAVLink_autopilot_version_message, capabilities, uid, sw_version, 0, 0, 0, 0, 0,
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

    def mission_count(self, mission_type: int, target: tuple[int, int], count: int = 0) -> bytes:
        return self._frame(_M.MAVLink_mission_count_message, count, target[0], target[1], mission_type)

    # -- the mission protocol (vehicle side) -----------------------------------------------------
    def mission_request_int(self, seq: int, mission_type: int, target: tuple[int, int]) -> bytes:
        return self._frame(_M.MAVLink_mission_request_int_message, seq, target[0], target[1], mission_type)

    def mission_ack(self, result: MissionResult, mission_type: int, target: tuple[int, int]) -> bytes:
        return self._frame(_M.MAVLink_mission_ack_message, target[0], target[1], int(result), mission_type)

    def mission_item_int(self, item: "MissionItem", target: tuple[int, int]) -> bytes:
        """An item of a download, back in MAVLink units (deg -> 1e-7 deg, local m -> 1e-4 m)."""
        x, y = mission_item_xy_ints(item)
        return self._frame(_M.MAVLink_mission_item_int_message, item.param1, item.param2, item.param3, item.param4,
                           x, y, item.z, item.seq, item.command,
                           target[0], target[1], item.frame, item.current, item.autocontinue, item.mission_type)

    def mission_current(self, seq: int, total: int, state: MissionState, in_mission_mode: bool) -> bytes:
        """MISSION_CURRENT: the active item ``seq`` of ``total``; mission_mode 1 in MISSION, else 2."""
        return self._frame(_M.MAVLink_mission_current_message, seq, total, int(state), 1 if in_mission_mode else 2)

    def mission_item_reached(self, seq: int) -> bytes:
        return self._frame(_M.MAVLink_mission_item_reached_message, seq)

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
        end = i + 12 + plen + (SIGNATURE_LEN if flags & 1 else 0)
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
        out += body + CRC.pack(crc16(bytes((cls.crc_extra,)), crc16(body[1:])))
        i = end
    return bytes(out)
