"""The autopilot face's inbound messages (DESIGN §3 "Standard autopilot face"), decoded into SI
requests: the SET_MODE message, the navigation commands (NAV_TAKEOFF, NAV_LAND,
NAV_RETURN_TO_LAUNCH, DO_REPOSITION, MISSION_START, DO_CHANGE_SPEED, DO_SET_MISSION_CURRENT), the
mission protocol (MISSION_COUNT, MISSION_ITEM_INT, MISSION_REQUEST_INT, MISSION_ACK,
MISSION_CLEAR_ALL, MISSION_SET_CURRENT) and the standard offboard setpoints
(SET_POSITION_TARGET_LOCAL_NED, SET_ATTITUDE_TARGET with any type_mask but 132).

Only a :class:`sitl.wire.Receiver` built with ``autopilot=True`` decodes these (``--identity px4``);
the generic identity keeps the receiver of before (these commands UNSUPPORTED, these messages
ignored or rejected as they were). Decoders convert units only (1e-7 deg → deg, AMSL or relative
altitude named, quaternion → Euler); what a value means for the vehicle is judged by the modes
(sitl/modes.py) and the mission store (sitl/mission.py).
"""
from __future__ import annotations

import math
from typing import NamedTuple

from sitl.frames import Euler, canonical_euler
from sitl.wire.protocol import mavlink2

__all__ = ["SetModeMessage", "Takeoff", "Land", "ReturnToLaunch", "Reposition", "MissionStart", "ChangeSpeed",
           "SetMissionCurrent", "MissionCount", "MissionItem", "MissionRequest", "MissionAck", "MissionClear",
           "PositionTarget", "AttitudeTarget", "GLOBAL_FRAMES", "RELATIVE_ALT_FRAMES", "LOCAL_FRAMES",
           "NAVIGATION_COMMANDS", "decode_navigation_command", "decode_attitude_setpoint",
           "decode_position_setpoint", "NAVIGATION_DECODERS", "mission_item_xy_ints"]

_M = mavlink2

# MISSION_ITEM_INT / COMMAND_INT frames by how x, y, z are read
GLOBAL_FRAMES = frozenset((_M.MAV_FRAME_GLOBAL, _M.MAV_FRAME_GLOBAL_INT, _M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                           _M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, _M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                           _M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT))                 # x, y: 1e-7 deg; z: m
RELATIVE_ALT_FRAMES = frozenset((_M.MAV_FRAME_GLOBAL_RELATIVE_ALT, _M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT))
LOCAL_FRAMES = frozenset((_M.MAV_FRAME_LOCAL_NED, _M.MAV_FRAME_LOCAL_OFFSET_NED, _M.MAV_FRAME_BODY_NED,
                          _M.MAV_FRAME_BODY_OFFSET_NED))                         # x, y: 1e-4 m; z: m
_INT32_MAX = 2 ** 31 - 1      # COMMAND_INT x/y: "not used" (current position)


class SetModeMessage(NamedTuple):
    """SET_MODE (#11, QGroundControl's way): no COMMAND_ACK; the HEARTBEAT confirms it."""
    base_mode: int
    custom_mode: int


class Takeoff(NamedTuple):
    """NAV_TAKEOFF: ``alt_amsl_m`` (param7, m AMSL as PX4 reads it), NaN: MIS_TAKEOFF_ALT above home."""
    command: int
    alt_amsl_m: float


class Land(NamedTuple):
    """NAV_LAND at (lat, lon) deg (param5/6), NaN: where the vehicle is."""
    command: int
    lat_deg: float
    lon_deg: float


class ReturnToLaunch(NamedTuple):
    command: int


class Reposition(NamedTuple):
    """DO_REPOSITION: fly to (lat, lon, alt) and hold. NaN lat/lon: here; NaN alt: the current
    altitude. ``alt_relative``: alt above home (GLOBAL_RELATIVE_ALT frames), else AMSL.
    ``speed_mps`` NaN or < 0: MPC_XY_CRUISE. ``why``: the request is malformed (DENIED)."""
    command: int
    speed_mps: float
    change_mode: bool             # MAV_DO_REPOSITION_FLAGS_CHANGE_MODE: switch to HOLD to go there
    lat_deg: float
    lon_deg: float
    alt_m: float
    alt_relative: bool
    why: str | None


class MissionStart(NamedTuple):
    """MISSION_START: fly items ``first`` .. ``last`` (-1: to the end)."""
    command: int
    first: int
    last: int


class ChangeSpeed(NamedTuple):
    """DO_CHANGE_SPEED: ``speed_type`` (0 airspeed, 1 ground speed, 2 climb, 3 descent), ``speed_mps``
    (-1: the default again)."""
    command: int | None           # None: a mission item's
    speed_type: int
    speed_mps: float


class SetMissionCurrent(NamedTuple):
    """DO_SET_MISSION_CURRENT (``command``) or the MISSION_SET_CURRENT message (``command`` None)."""
    command: int | None
    seq: int


class MissionCount(NamedTuple):
    """MISSION_COUNT: an upload of ``count`` items of ``mission_type`` begins."""
    count: int
    mission_type: int


class MissionItem(NamedTuple):
    """MISSION_ITEM_INT in SI: ``x``, ``y`` in deg for global frames, m for local ones, as sent
    (params 5, 6) for MAV_FRAME_MISSION; ``z`` m (param 7)."""
    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: float
    y: float
    z: float
    mission_type: int


class MissionRequest(NamedTuple):
    """MISSION_REQUEST_INT (download): item ``seq`` of ``mission_type``."""
    seq: int
    mission_type: int


class MissionAck(NamedTuple):
    result: int
    mission_type: int


class MissionClear(NamedTuple):
    mission_type: int


class PositionTarget(NamedTuple):
    """SET_POSITION_TARGET_LOCAL_NED in SI: each of ``pos`` (m), ``vel`` (m/s), ``acc`` (m/s²) a
    (N, E, D) triple of the frame or None (ignored by the type mask). ``body``: MAV_FRAME_BODY_NED
    (the triples are along the vehicle's heading, positions relative to it)."""
    stamp_ms: int
    body: bool
    pos: tuple[float, float, float] | None
    vel: tuple[float, float, float] | None
    acc: tuple[float, float, float] | None


class AttitudeTarget(NamedTuple):
    """SET_ATTITUDE_TARGET with its standard meaning. ``kind`` 'attitude' (mask 7 and the like:
    roll ``phi``, pitch ``theta`` rad from the quaternion; yaw is not followed) or 'rates' (mask 128
    and the like: body rates ``P``, ``Q`` rad/s); ``thrust`` in [0, 1]. ``type_mask`` as sent."""
    stamp_ms: int
    kind: str
    phi: float
    theta: float
    P: float
    Q: float
    thrust: float
    type_mask: int


def _rejected(field: str, reason: str):
    from sitl.wire.receiver import Rejected      # the receiver's type (it imports this module)
    return Rejected(field, reason)


# -- commands ----------------------------------------------------------------------------------

def _mode_flag(v: float) -> bool:
    return math.isfinite(v) and int(v) & _M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE != 0


def _int_coord(v: int) -> float:
    return math.nan if v == _INT32_MAX else v * 1e-7


def _reposition(m, is_int: bool) -> Reposition:
    why = None
    if is_int:
        frame = m.frame
        lat, lon, alt = _int_coord(m.x), _int_coord(m.y), m.z
        if frame not in (_M.MAV_FRAME_GLOBAL, _M.MAV_FRAME_GLOBAL_INT, *RELATIVE_ALT_FRAMES):
            why = f"frame {frame} not supported (global frames only)"
        relative = frame in RELATIVE_ALT_FRAMES
    else:
        lat, lon, alt, relative = m.param5, m.param6, m.param7, False       # COMMAND_LONG: AMSL
    return Reposition(m.command, m.param1, _mode_flag(m.param2), lat, lon, alt, relative, why)


def _uint_or(v: float, default: int) -> int:
    return int(v) if math.isfinite(v) and 0 <= v < 2 ** 16 and v == int(v) else default


NAVIGATION_COMMANDS = {
    _M.MAV_CMD_NAV_TAKEOFF: lambda m, is_int: Takeoff(m.command, m.z if is_int else m.param7),
    _M.MAV_CMD_NAV_LAND: lambda m, is_int: Land(m.command, *((_int_coord(m.x), _int_coord(m.y)) if is_int
                                                              else (m.param5, m.param6))),
    _M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda m, is_int: ReturnToLaunch(m.command),
    _M.MAV_CMD_DO_REPOSITION: _reposition,
    _M.MAV_CMD_MISSION_START: lambda m, is_int: MissionStart(m.command, _uint_or(m.param1, 0),
                                                             _uint_or(m.param2, -1)),
    _M.MAV_CMD_DO_CHANGE_SPEED: lambda m, is_int: ChangeSpeed(m.command, _uint_or(m.param1, 1), m.param2),
    _M.MAV_CMD_DO_SET_MISSION_CURRENT: lambda m, is_int: SetMissionCurrent(m.command, _uint_or(m.param1, -1)),
}


def decode_navigation_command(m, is_int: bool):
    """The request of a navigation command, or None if ``m.command`` is not one."""
    decode = NAVIGATION_COMMANDS.get(m.command)
    return None if decode is None else decode(m, is_int)


# -- setpoints ---------------------------------------------------------------------------------

_RATE_BITS = (_M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE | _M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE)
_ATTITUDE_IGNORE = _M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
_THROTTLE_IGNORE = _M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
_THRUST_BODY = 32                # ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET (common.xml; not in pymavlink 2.4.50)


def decode_attitude_setpoint(m):
    """SET_ATTITUDE_TARGET with a type_mask other than 132: an :class:`AttitudeTarget` or a Rejected."""
    mask = m.type_mask
    if mask & _THROTTLE_IGNORE or mask & _THRUST_BODY:
        return _rejected("type_mask", f"{mask}: thrust must be given in 'thrust' (bits 32, 64 clear)")
    if not (math.isfinite(m.thrust) and 0.0 <= m.thrust <= 1.0):
        return _rejected("thrust", f"must be finite in [0, 1], got {m.thrust!r}")
    if mask & _ATTITUDE_IGNORE:
        if mask & _RATE_BITS:
            return _rejected("type_mask", f"{mask}: attitude and roll/pitch rates both ignored")
        P, Q = m.body_roll_rate, m.body_pitch_rate
        if not (math.isfinite(P) and math.isfinite(Q)):
            return _rejected("body_roll_rate", f"rates must be finite, got {P!r}, {Q!r}")
        return AttitudeTarget(m.time_boot_ms, "rates", 0.0, 0.0, P, Q, m.thrust, mask)
    w, x, y, z = m.q
    n = w * w + x * x + y * y + z * z
    if not (math.isfinite(n) and abs(n - 1.0) < 1e-3):
        return _rejected("q", f"must be a unit quaternion, got {(w, x, y, z)!r}")
    # Z-Y-X Euler angles of the body FRD -> NED rotation (eq 3.25), the inverse of
    # sitl.frames.quaternion_from_euler
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    e = canonical_euler(Euler(phi=phi, theta=theta, psi=0.0))
    return AttitudeTarget(m.time_boot_ms, "attitude", e.phi, e.theta, 0.0, 0.0, m.thrust, mask)


_POS_BITS, _VEL_BITS, _ACC_BITS = 0b111, 0b111000, 0b111000000
_FORCE = _M.POSITION_TARGET_TYPEMASK_FORCE_SET


def _triple(mask: int, bits: int, values, name: str):
    """(N, E, D) if the mask uses this group (all three or none), None if it ignores it, else a reason."""
    used = mask & bits
    if used == bits:
        return None, None
    if used:
        return None, f"type_mask {mask}: {name} partly ignored (all three axes or none)"
    if not all(math.isfinite(v) for v in values):
        return None, f"{name} must be finite, got {tuple(values)!r}"
    return tuple(float(v) for v in values), None


def decode_position_setpoint(m):
    """SET_POSITION_TARGET_LOCAL_NED: a :class:`PositionTarget` or a Rejected naming the problem."""
    if m.coordinate_frame not in (_M.MAV_FRAME_LOCAL_NED, _M.MAV_FRAME_BODY_NED):
        return _rejected("coordinate_frame", f"must be LOCAL_NED (1) or BODY_NED (8), got {m.coordinate_frame}")
    mask = m.type_mask
    if mask & _FORCE:
        return _rejected("type_mask", f"{mask}: force setpoints (bit 512) are not supported")
    pos, why_p = _triple(mask, _POS_BITS, (m.x, m.y, m.z), "position")
    vel, why_v = _triple(mask, _VEL_BITS, (m.vx, m.vy, m.vz), "velocity")
    acc, why_a = _triple(mask, _ACC_BITS, (m.afx, m.afy, m.afz), "acceleration")
    why = why_p or why_v or why_a
    if why is None and pos is None and vel is None and acc is None:
        why = f"type_mask {mask}: position, velocity and acceleration all ignored"
    if why is not None:
        return _rejected("type_mask" if "type_mask" in why else "SET_POSITION_TARGET_LOCAL_NED", why)
    return PositionTarget(m.time_boot_ms, m.coordinate_frame == _M.MAV_FRAME_BODY_NED, pos, vel, acc)


# -- missions ----------------------------------------------------------------------------------

def _item_xy(frame: int, v: int) -> float:
    if frame in GLOBAL_FRAMES:
        return v * 1e-7
    if frame in LOCAL_FRAMES:
        return v * 1e-4
    return float(v)


def mission_item_xy_ints(item: MissionItem) -> tuple[int, int]:
    """``item``'s x, y back in MAVLink units (deg -> 1e-7 deg, local m -> 1e-4 m): :func:`_item_xy`'s inverse."""
    f = item.frame
    scale = 1e7 if f in GLOBAL_FRAMES else (1e4 if f in LOCAL_FRAMES else 1.0)
    return int(round(item.x * scale)), int(round(item.y * scale))


def _mission_item(m) -> MissionItem:
    f = m.frame
    return MissionItem(m.seq, f, m.command, m.current, m.autocontinue, m.param1, m.param2, m.param3, m.param4,
                       _item_xy(f, m.x), _item_xy(f, m.y), m.z, m.mission_type)


# msgid -> (decoder(msg) -> request, target fields: True both, "system" target_system only),
# added to the receiver's table
NAVIGATION_DECODERS = {
    _M.MAVLINK_MSG_ID_SET_MODE: (lambda m: SetModeMessage(m.base_mode, m.custom_mode), "system"),
    _M.MAVLINK_MSG_ID_MISSION_COUNT: (lambda m: MissionCount(m.count, m.mission_type), True),
    _M.MAVLINK_MSG_ID_MISSION_ITEM_INT: (_mission_item, True),
    _M.MAVLINK_MSG_ID_MISSION_REQUEST_INT: (lambda m: MissionRequest(m.seq, m.mission_type), True),
    _M.MAVLINK_MSG_ID_MISSION_ACK: (lambda m: MissionAck(m.type, m.mission_type), True),
    _M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: (lambda m: MissionClear(m.mission_type), True),
    _M.MAVLINK_MSG_ID_MISSION_SET_CURRENT: (lambda m: SetMissionCurrent(None, m.seq), True),
    _M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: (decode_position_setpoint, True),
}
