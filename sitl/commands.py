"""The vehicle's answers to commands and requests (DESIGN §3 "Answers", "Reset / teleport", "Reset in motion").

Each handler is ``handler(node, ib, ch)``: the vehicle (a `sitl.node.VehicleNode`), the decoded
request (a `sitl.wire.Inbound`) and the sender's channel with that vehicle (`sitl.node.Channel`).
:data:`HANDLERS` maps each request type of `sitl.wire` to its handler; the endpoint
(sitl/endpoint.py) routes every request but the control messages here. Every COMMAND_LONG/INT
gets its COMMAND_ACK (UNSUPPORTED when not implemented).

The px4 identity's handlers (modes, navigation commands, missions, standard setpoints; DESIGN §3
"Standard autopilot face") follow the generic ones; they turn the wire's requests into the
mode logic's (sitl/modes.py) and mission store's (sitl/mission.py) calls, geodetic coordinates
into the NED frame of the origin, and answer with the right MAV_RESULT or MAV_MISSION_RESULT.
"""
from __future__ import annotations

import collections
import math
import time

from sitl import __version__, wire
from sitl.frames import geodetic_to_ned
from sitl.mission import SendAck, SendCount, SendCurrent, SendItem, SendRequest
from sitl.px4 import Mode, mode_of, mode_of_custom
from sitl.node import Channel, VehicleNode
from sitl.settings import ned_out_of_range

MAX_YAW_RAD = 2 * math.pi    # reset yaw range


def _sw_version() -> int:
    """AUTOPILOT_VERSION.flight_sw_version: major, minor, patch, type (255 = official) bytes, from
    the package's own version (the recording's "version" too; no metadata lookup at start)."""
    try:
        parts = [int(p) for p in __version__.split(".")[:3]]
    except ValueError:
        parts = [0, 0, 0]
    parts += [0] * (3 - len(parts))
    return parts[0] << 24 | parts[1] << 16 | parts[2] << 8 | 255


SW_VERSION = _sw_version()


# -- reset, motion, arming, modes -------------------------------------------------------------

def on_reset(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    """MAV_CMD_USER_1 (31010): place the vehicle, new flight; DENIED, unchanged, if invalid."""
    req = ib.request
    rng = node.sim.reset_range_m
    why = None
    if not req.valid:
        why = "non-finite value"
    elif abs(req.yaw) > MAX_YAW_RAD:
        why = f"yaw {req.yaw:g} rad beyond +-2 pi"
    else:
        why = ned_out_of_range(req.start_ned, rng)
        if why is None and req.target_ned is not None:
            why = ned_out_of_range(req.target_ned, rng)
            why = why and f"target {why}"
    if why is not None:
        node.ep.counters.rejected += 1
        node.ack(ib, ch, wire.Result.DENIED)
        node.say(wire.Severity.WARNING, f"reset denied: {why}", key="reset")
        return
    v = node.vehicle
    ended = node.flight_end("reset", announce=False) if node.flights.active else None
    v.reset(req.start_ned, req.yaw)
    node.changed()
    node.last_cmd_us = v.sim_time_us
    node.exit_failsafe(None)
    if req.target_ned is not None and req.target_ned != node.flights.target_ned:
        node.flights.target_ned = tuple(req.target_ned)
        if node.rec is not None:
            node.rec.target(v.sim_time_us, node.flights.target_ned)
    if node.ap is not None:                          # OFFBOARD under the coefficients, as training needs
        s = node.state()
        node.ap.on_reset(s, v.sim_time_us / 1e6)
        node.ap.on_arm(s)
    node.ack(ib, ch, wire.Result.ACCEPTED, lambda: node.state_frames(ch.enc))   # first: ACK, new state
    if ended is not None:
        node.say(wire.Severity.INFO, ended)
    node.flight_start()
    if node.ap is not None:
        node.autopilot_events()
    node.heartbeat_now()


def on_reset_motion(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    """MAV_CMD_USER_2 (31011): the motion of the flight just reset (no step runs); DENIED, unchanged, if invalid."""
    req, v = ib.request, node.vehicle
    bound = node.sim.reset_rate_max_rad_s
    why = None
    if not req.valid:
        why = "non-finite value"
    elif max(abs(req.P), abs(req.Q)) > bound:
        why = f"rates P {req.P:g}, Q {req.Q:g} rad/s beyond +-{bound:g} (SIM_RST_RATE)"
    else:
        try:
            v.set_motion(req.vel_ned, req.phi, req.theta, req.P, req.Q)
        except ValueError as e:
            why = str(e)
    if why is not None:
        node.ep.counters.rejected += 1
        node.ack(ib, ch, wire.Result.DENIED)
        node.say(wire.Severity.WARNING, f"reset motion denied: {why}", key="reset_motion")
        return
    node.changed()
    node.motion_set()
    node.ack(ib, ch, wire.Result.ACCEPTED, lambda: node.state_frames(ch.enc))   # first: ACK, new state


def on_arm(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    v = node.vehicle
    if ib.request.arm:
        if not v.arm():
            node.ack(ib, ch, wire.Result.DENIED)
            node.say(wire.Severity.WARNING, "arming refused: crashed, reset first", key="arm")
            return
        node.changed()
        node.ack(ib, ch, wire.Result.ACCEPTED)
        if node.ap is not None:
            node.ap.on_arm(node.state())
        if not node.flights.active:
            node.last_cmd_us = v.sim_time_us
            node.flight_start()
    else:
        v.disarm()
        node.changed()
        node.exit_failsafe(None)
        if node.ap is not None:
            node.ap.on_disarm(node.state())
        node.ack(ib, ch, wire.Result.ACCEPTED)
        if node.flights.active:
            node.flight_end("disarm")
    node.heartbeat_now()


def on_set_mode(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    if node.ap is not None:
        req = ib.request
        result = _change_mode(node, mode_of(req.custom_mode, req.sub_mode) if req.base_mode & _CUSTOM else None,
                              f"{req.custom_mode}/{req.sub_mode}")
        node.ack(ib, ch, result)
        node.autopilot_events()
        return
    mode = ib.request.custom_mode
    if mode is None:
        node.ack(ib, ch, wire.Result.DENIED)
        return
    node.custom_mode = mode             # shown in HEARTBEAT; the vehicle has one way to fly
    node.ack(ib, ch, wire.Result.ACCEPTED)
    node.heartbeat_now()


# -- streams and requested messages -------------------------------------------------------------

def on_message_interval(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    req = ib.request
    now = node.ep.clock()
    name = wire.message_name(req.message_id) if req.message_id >= 0 else None
    ok = name is not None and ch.streams.set_interval(name, req.interval_us, now)
    node.ep.timers_due(now)
    node.ack(ib, ch, wire.Result.ACCEPTED if ok else wire.Result.DENIED)


def on_get_interval(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    req = ib.request
    name = wire.message_name(req.message_id) if req.message_id >= 0 else None
    iv = ch.streams.interval(name) if name else None
    node.ack(ib, ch, wire.Result.ACCEPTED, lambda: [ch.enc.message_interval(req.message_id, 0 if iv is None else iv)])


def on_request_message(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    mid = ib.request.message_id
    enc = ch.enc
    if mid == wire.message_id("AUTOPILOT_VERSION"):
        caps = wire.CAPABILITIES if node.ap is None else wire.CAPABILITIES_PX4
        node.ack(ib, ch, wire.Result.ACCEPTED, lambda: [enc.autopilot_version(SW_VERSION, node.sysid, caps)])
        return
    name = wire.message_name(mid) if mid >= 0 else None
    make = STREAM_FRAMES.get(name) if name and (node.ap is not None or name not in PX4_FRAMES) else None
    if make is None:
        node.ack(ib, ch, wire.Result.UNSUPPORTED)
        return
    node.ack(ib, ch, wire.Result.ACCEPTED, lambda: [make(node, enc, node.vehicle.sim_time_us, node.state())])


def on_other_command(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    node.ack(ib, ch, wire.Result.UNSUPPORTED)


# The streamed messages, each ``make(node, encoder, t_us, state) -> frame`` (sitl/streams.py schedules them).
STREAM_FRAMES = {
    "HEARTBEAT": lambda n, e, t, s: e.heartbeat(s.armed, n.custom_mode, n.system_status(), n.autopilot_type),
    "ATTITUDE": lambda n, e, t, s: e.attitude(t, s),
    "ATTITUDE_QUATERNION": lambda n, e, t, s: e.attitude_quaternion(t, s),
    "LOCAL_POSITION_NED": lambda n, e, t, s: e.local_position(t, s),
    "GLOBAL_POSITION_INT": lambda n, e, t, s: e.global_position(t, s, n.sim.origin),
    "POSITION_TARGET_LOCAL_NED": lambda n, e, t, s: n.position_target(e, t, s),
    "ACTUATOR_CONTROL_TARGET": lambda n, e, t, s: e.actuator_target(t, s.c_T, s.c_My, s.c_Mx),
    "SYS_STATUS": lambda n, e, t, s: n.sys_status(e, s),
    "HOME_POSITION": lambda n, e, t, s: e.home_position(t, n.sim.origin, n.home_ned()),
    "EXTENDED_SYS_STATE": lambda n, e, t, s: e.extended_sys_state(s.on_ground, n.landed_state(s)),
    "SYSTEM_TIME": lambda n, e, t, s: e.system_time(time.time_ns() // 1000, t),
    "MISSION_CURRENT": lambda n, e, t, s: n.mission_current(e),
}
PX4_FRAMES = frozenset(("MISSION_CURRENT",))     # the px4 identity's only


# -- parameters, time, files, missions, signing -----------------------------------------------

def on_param_list(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    ch.param_queue = collections.deque(range(len(node.parameters)))
    ch.next_param = node.ep.clock()
    node.ep.timers_due(ch.next_param)


def on_param_read(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    req = ib.request
    i = node.parameters.index(req.name) if req.index < 0 else req.index
    if 0 <= i < len(node.parameters):
        name, value = node.parameters.at(i)
        node.send(ch, [ch.enc.param_value(name, value, i, len(node.parameters))])


def echo_param(node: VehicleNode, name: str, ch: Channel | None) -> None:
    """PARAM_VALUE of ``name`` on ``ch`` (None: to every peer)."""
    i = node.parameters.index(name)
    if i < 0:
        return
    name, value = node.parameters.at(i)
    n = len(node.parameters)
    if ch is None:
        node.broadcast(lambda e: [e.param_value(name, value, i, n)])
    else:
        node.send(ch, [ch.enc.param_value(name, value, i, n)])


def on_param_set(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    req = ib.request
    why = node.parameters.set(req.name, req.value)
    if why is None:
        echo_param(node, req.name, None)     # everyone sees the new value
        node.ep.log(f"parameter {req.name} set to {req.value:g} by {ch.peer.name}"
                    + (f" on sysid {node.sysid}" if len(node.ep.nodes) > 1 else ""))
        if node.rec is not None:
            node.rec.log(node.vehicle.sim_time_us, "info", f"param {req.name} = {req.value:g}")
    else:
        echo_param(node, req.name, ch)       # the unchanged value
        node.say(wire.Severity.WARNING, f"PARAM_SET refused: {why}", key="param:" + req.name)


def on_timesync(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    req = ib.request
    if req.tc1_ns == 0:                      # a request (v2): answer with our clock, sim time in ns
        node.send(ch, [ch.enc.timesync(node.vehicle.sim_time_us * 1000, req.ts1_ns)])


def on_ftp(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    node.send(ch, [ch.enc.ftp_nak(ib.request, (ib.sysid, ib.compid))])


def on_mission_list(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    if node.store is not None:
        mission_replies(node, ch, (ib.sysid, ib.compid), node.store.on_request_list(ib.request.mission_type))
        return
    node.send(ch, [ch.enc.mission_count(ib.request.mission_type, (ib.sysid, ib.compid))])


def on_setup_signing(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    node.ep.counters.rejected += 1
    node.say(wire.Severity.WARNING, "SETUP_SIGNING refused: key comes from --signing-key", key="setup_signing")


def refuse_unsigned(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    """A state-changing request without a good signature while signing is required: refused, answered."""
    node.ep.counters.unsigned_refused += 1
    req = ib.request
    what = type(req).__name__
    if hasattr(req, "command"):
        node.send(ch, [ch.enc.command_ack(req.command, wire.Result.DENIED, (ib.sysid, ib.compid))])
    elif isinstance(req, wire.ParamSet):
        echo_param(node, req.name, ch)
    elif node.ep.lockstep and isinstance(req, (wire.Control, wire.Rejected, wire.PositionTarget,
                                               wire.AttitudeTarget)):
        node.send(ch, node.state_frames(ch.enc))
    node.say(wire.Severity.WARNING, f"unsigned {what} refused: signing required", key="unsigned")


# =============================================================================================
# the px4 identity (node.ap, node.store are set)

_CUSTOM = wire.mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
_LOCKSTEP = "lockstep: the coefficients drive the vehicle; the modes fly in real time"


def _now(node: VehicleNode) -> float:
    return node.vehicle.sim_time_us / 1e6


def _refused(node: VehicleNode, what: str, why: str, result: wire.Result = wire.Result.DENIED) -> wire.Result:
    node.say(wire.Severity.WARNING, f"{what} refused: {why}", key="refused:" + what)
    return result


def _change_mode(node: VehicleNode, mode: Mode | None, asked: str) -> wire.Result:
    """A GCS's mode change: its MAV_RESULT (the change itself is an event of the modes)."""
    if mode is None:
        return _refused(node, "mode", f"{asked} is not a mode of this vehicle "
                                      f"(Hold, Takeoff, Land, Return, Mission, Offboard)")
    ap = node.ap
    if node.ep.lockstep:
        if mode == Mode.OFFBOARD and ap.mode == Mode.OFFBOARD:
            return wire.Result.ACCEPTED
        return _refused(node, "mode", _LOCKSTEP, wire.Result.TEMPORARILY_REJECTED)
    why = ap.set_mode(mode, node.state(), _now(node))
    return wire.Result.ACCEPTED if why is None else _refused(node, "mode", why)


def on_set_mode_message(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    """SET_MODE (#11, QGroundControl's way): no ACK; the HEARTBEAT (sent at once on a change) confirms it."""
    req = ib.request
    _change_mode(node, mode_of_custom(req.custom_mode) if req.base_mode & _CUSTOM else None,
                 f"custom mode 0x{req.custom_mode:08x}")
    node.autopilot_events()


def _navigation(node: VehicleNode, ib: wire.Inbound, ch: Channel, what: str, act) -> None:
    """A navigation command: ``act(state, t)`` returns None (ACCEPTED) or why not (DENIED)."""
    if node.ep.lockstep:
        result = _refused(node, what, _LOCKSTEP, wire.Result.TEMPORARILY_REJECTED)
    else:
        why = act(node.state(), _now(node))
        result = wire.Result.ACCEPTED if why is None else _refused(node, what, why)
    node.ack(ib, ch, result)
    node.autopilot_events()


def _ne(node: VehicleNode, lat: float, lon: float) -> tuple[float, float] | str:
    """NED (n, e) of (lat, lon) deg; (NaN, NaN) for "here"; or why not."""
    if math.isnan(lat) and math.isnan(lon):
        return math.nan, math.nan
    if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) < 90 and abs(lon) <= 180):
        return f"latitude/longitude {lat:g}, {lon:g} invalid"
    n, e, _ = geodetic_to_ned(node.sim.origin, lat, lon, node.sim.origin[2])
    rng = node.sim.reset_range_m
    if max(abs(n), abs(e)) > rng:
        return f"{math.hypot(n, e):.0f} m from home, beyond the range ({rng:g} m)"
    return n, e


def on_takeoff(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    alt = ib.request.alt_amsl_m                       # AMSL (PX4, QGC); the ground at home is the origin's
    height = alt - node.sim.origin[2] if math.isfinite(alt) else math.nan
    _navigation(node, ib, ch, "takeoff", lambda s, t: node.ap.takeoff(s, t, height))


def on_land(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    ne = _ne(node, ib.request.lat_deg, ib.request.lon_deg)
    _navigation(node, ib, ch, "land", lambda s, t: ne if isinstance(ne, str) else node.ap.land(s, t, *ne))


def on_return(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    _navigation(node, ib, ch, "return", lambda s, t: node.ap.rtl(s, t))


def on_reposition(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    req = ib.request
    ne = req.why or _ne(node, req.lat_deg, req.lon_deg)
    alt = req.alt_m
    d = math.nan if math.isnan(alt) else (-alt if req.alt_relative else node.sim.origin[2] - alt)

    def act(s, t):
        if isinstance(ne, str):
            return ne
        if math.isinf(d):
            return "altitude must be finite"
        return node.ap.reposition(s, t, (ne[0], ne[1], d), req.speed_mps, req.change_mode)
    _navigation(node, ib, ch, "reposition", act)


def on_mission_start(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    req = ib.request
    _navigation(node, ib, ch, "mission start", lambda s, t: node.ap.mission_start(s, t, req.first, req.last))


def on_change_speed(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    req = ib.request
    _navigation(node, ib, ch, "change speed", lambda s, t: node.ap.change_speed(req.speed_type, req.speed_mps))


def on_set_mission_current(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    """DO_SET_MISSION_CURRENT (ACK) or MISSION_SET_CURRENT (answered by MISSION_CURRENT)."""
    req = ib.request
    why = node.ap.set_current(node.state(), _now(node), req.seq)
    if req.command is not None:
        node.ack(ib, ch, wire.Result.ACCEPTED if why is None else _refused(node, "mission current", why))
    else:
        if why is not None:
            _refused(node, "mission current", why)
        node.send(ch, [node.mission_current(ch.enc)])
    node.autopilot_events()


def mission_replies(node: VehicleNode, ch: Channel, target: tuple[int, int], replies) -> None:
    """The mission store's replies, as frames to ``ch``; a changed mission list reaches the modes."""
    enc, frames, changed = ch.enc, [], False
    for r in replies:
        kind = type(r)
        if kind is SendRequest:
            frames.append(enc.mission_request_int(r.seq, r.mission_type, target))
        elif kind is SendAck:
            frames.append(enc.mission_ack(r.result, r.mission_type, target))
        elif kind is SendCount:
            frames.append(enc.mission_count(r.mission_type, target, r.count))
        elif kind is SendItem:
            frames.append(enc.mission_item_int(r.item, target))
        elif kind is SendCurrent:
            frames.append(node.mission_current(enc))
            changed = True
    node.send(ch, frames)
    if changed:
        node.ap.mission_changed(node.state(), _now(node))
        node.autopilot_events()


def mission_tick(node: VehicleNode, now: float) -> None:
    """Mission uploads whose request went unanswered: asked again, or cancelled (housekeeping)."""
    peers = node.ep.peers
    for (ch, target), reply in node.store.tick(now):
        if peers.get(ch.peer.addr) is ch.peer:
            mission_replies(node, ch, target, [reply])
        else:
            node.store.forget((ch, target))                 # the uploader is gone


def _mission(method):
    """A mission-protocol handler; the store knows each upload by (channel, the sender's ids)."""
    def handler(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
        before = node.store.version
        replies = method(node.store, ib.request, (ch, (ib.sysid, ib.compid)), node.ep.clock())
        mission_replies(node, ch, (ib.sysid, ib.compid), replies)
        if node.store.version != before and node.rec is not None:
            node.rec.log(node.vehicle.sim_time_us, "info", f"mission: {len(node.store.mission)} items")
    return handler


def on_setpoint(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> wire.Inbound | None:
    """A standard setpoint (px4): kept for OFFBOARD (None returned). In lockstep it cannot step the
    sim: returned as a Rejected control message, answered as every rejected command is."""
    if node.ep.lockstep:
        return ib._replace(request=wire.Rejected(type(ib.request).__name__,
                                                 "lockstep steps on the coefficients only (mask 132)"))
    node.controller = ch.peer
    node.ap.offboard_setpoint(ib.request, _now(node))
    return None


HANDLERS = {
    wire.Reset: on_reset, wire.ResetMotion: on_reset_motion, wire.Arm: on_arm, wire.SetMode: on_set_mode,
    wire.MessageInterval: on_message_interval, wire.GetMessageInterval: on_get_interval,
    wire.RequestMessage: on_request_message, wire.OtherCommand: on_other_command,
    wire.ParamList: on_param_list, wire.ParamRead: on_param_read, wire.ParamSet: on_param_set,
    wire.Timesync: on_timesync, wire.FtpRequest: on_ftp, wire.MissionList: on_mission_list,
    wire.SetupSigning: on_setup_signing, wire.Ignored: lambda node, ib, ch: None,
    # the px4 identity's (a generic receiver never decodes these)
    wire.SetModeMessage: on_set_mode_message, wire.Takeoff: on_takeoff, wire.Land: on_land,
    wire.ReturnToLaunch: on_return, wire.Reposition: on_reposition, wire.MissionStart: on_mission_start,
    wire.ChangeSpeed: on_change_speed, wire.SetMissionCurrent: on_set_mission_current,
    wire.MissionCount: _mission(lambda st, req, ch, now: st.on_count(req, ch, now)),
    wire.MissionItem: _mission(lambda st, req, ch, now: st.on_item(req, ch, now)),
    wire.MissionRequest: _mission(lambda st, req, ch, now: st.on_request(req)),
    wire.MissionAck: _mission(lambda st, req, ch, now: st.on_ack(req)),
    wire.MissionClear: _mission(lambda st, req, ch, now: st.on_clear(req)),
}
