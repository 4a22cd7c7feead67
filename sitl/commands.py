"""The vehicle's answers to commands and requests (DESIGN §3 "Answers", "Reset / teleport", "Reset in motion").

Each handler is ``handler(node, ib, ch)``: the vehicle (a `sitl.node.VehicleNode`), the decoded
request (a `sitl.wire.Inbound`) and the sender's channel with that vehicle (`sitl.node.Channel`).
:data:`HANDLERS` maps each request type of `sitl.wire` to its handler; the endpoint
(sitl/endpoint.py) routes every request but the control messages here. Every COMMAND_LONG/INT
gets its COMMAND_ACK (UNSUPPORTED when not implemented).
"""
from __future__ import annotations

import collections
import math
import time

from sitl import __version__, wire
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
    node.ack(ib, ch, wire.Result.ACCEPTED, lambda: node.state_frames(ch.enc))   # first: ACK, new state
    if ended is not None:
        node.say(wire.Severity.INFO, ended)
    node.flight_start()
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
        if not node.flights.active:
            node.last_cmd_us = v.sim_time_us
            node.flight_start()
    else:
        v.disarm()
        node.changed()
        node.exit_failsafe(None)
        node.ack(ib, ch, wire.Result.ACCEPTED)
        if node.flights.active:
            node.flight_end("disarm")
    node.heartbeat_now()


def on_set_mode(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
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
        node.ack(ib, ch, wire.Result.ACCEPTED, lambda: [enc.autopilot_version(SW_VERSION, node.sysid)])
        return
    name = wire.message_name(mid) if mid >= 0 else None
    make = STREAM_FRAMES.get(name) if name else None
    if make is None:
        node.ack(ib, ch, wire.Result.UNSUPPORTED)
        return
    node.ack(ib, ch, wire.Result.ACCEPTED, lambda: [make(node, enc, node.vehicle.sim_time_us, node.state())])


def on_other_command(node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
    node.ack(ib, ch, wire.Result.UNSUPPORTED)


# The streamed messages, each ``make(node, encoder, t_us, state) -> frame`` (sitl/streams.py schedules them).
STREAM_FRAMES = {
    "HEARTBEAT": lambda n, e, t, s: e.heartbeat(s.armed, n.custom_mode, n.system_status()),
    "ATTITUDE": lambda n, e, t, s: e.attitude(t, s),
    "ATTITUDE_QUATERNION": lambda n, e, t, s: e.attitude_quaternion(t, s),
    "LOCAL_POSITION_NED": lambda n, e, t, s: e.local_position(t, s),
    "GLOBAL_POSITION_INT": lambda n, e, t, s: e.global_position(t, s, n.sim.origin),
    "POSITION_TARGET_LOCAL_NED": lambda n, e, t, s: e.position_target(t, n.flights.target_ned),
    "ACTUATOR_CONTROL_TARGET": lambda n, e, t, s: e.actuator_target(t, s.c_T, s.c_My, s.c_Mx),
    "SYS_STATUS": lambda n, e, t, s: n.sys_status(e, s),
    "HOME_POSITION": lambda n, e, t, s: e.home_position(t, n.sim.origin),
    "EXTENDED_SYS_STATE": lambda n, e, t, s: e.extended_sys_state(s.on_ground),
    "SYSTEM_TIME": lambda n, e, t, s: e.system_time(time.time_ns() // 1000, t),
}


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
    elif node.ep.lockstep and isinstance(req, (wire.Control, wire.Rejected)):
        node.send(ch, node.state_frames(ch.enc))
    node.say(wire.Severity.WARNING, f"unsigned {what} refused: signing required", key="unsigned")


HANDLERS = {
    wire.Reset: on_reset, wire.ResetMotion: on_reset_motion, wire.Arm: on_arm, wire.SetMode: on_set_mode,
    wire.MessageInterval: on_message_interval, wire.GetMessageInterval: on_get_interval,
    wire.RequestMessage: on_request_message, wire.OtherCommand: on_other_command,
    wire.ParamList: on_param_list, wire.ParamRead: on_param_read, wire.ParamSet: on_param_set,
    wire.Timesync: on_timesync, wire.FtpRequest: on_ftp, wire.MissionList: on_mission_list,
    wire.SetupSigning: on_setup_signing, wire.Ignored: lambda node, ib, ch: None,
}
