"""One vehicle behind the endpoint (DESIGN §3): its physics, parameters, flights, failsafe, recording.

A :class:`VehicleNode` is a whole vehicle of the brief — MAVLink system ``sysid``, its own
parameter table, lockstep clock, flights, real-time failsafe and recording — without a socket:
the endpoint (sitl/endpoint.py) owns the socket and the peers and hands each node the requests
addressed to it; the command handlers are in sitl/commands.py. ``sitl-run --vehicles N`` runs
N nodes behind one endpoint (DESIGN §3 "Many vehicles in one process").

Everything a node sends goes through a :class:`Channel`: what one peer has with one vehicle
(an encoder with its own sequence numbers, the stream schedule, the parameter-list queue).

Identity (``--identity``): ``generic`` is the vehicle of before, one way to fly (the coefficients);
``px4`` adds the autopilot face (DESIGN §3 "Standard autopilot face"): an :class:`sitl.modes.Autopilot`
whose mode flies the onboard cascade every control period in real time, a mission store
(sitl/mission.py), the PX4 parameters, PX4's HEARTBEAT identity and custom modes.
"""
from __future__ import annotations

import collections
import dataclasses
from typing import TYPE_CHECKING, Callable

from sitl import wire
from sitl.control import ControlGains
from sitl.failsafe import Failsafe
from sitl.flights import Flights, sample_many
from sitl.mission import ItemLimits, MissionStore
from sitl.modes import Autopilot
from sitl.px4 import AutopilotSettings, Mode
from sitl.params import Parameters
from sitl.settings import LiveSettings, SimSettings
from sitl.streams import StreamDefaults, Streams
from sitl.vehicle import Vehicle, VehicleParams

if TYPE_CHECKING:
    from sitl.endpoint import Endpoint, Peer

STATUSTEXT_HOLDOFF_S = 1.0   # a repeated warning goes out at most once a second (with a count)

# STATUSTEXT severity -> foxglove.Log level of the recording
_LOG_LEVEL = {wire.Severity.EMERGENCY: "fatal", wire.Severity.ALERT: "fatal", wire.Severity.CRITICAL: "error",
              wire.Severity.ERROR: "error", wire.Severity.WARNING: "warning", wire.Severity.NOTICE: "info",
              wire.Severity.INFO: "info", wire.Severity.DEBUG: "debug"}


class Channel:
    """One peer's link with one vehicle: the encoder (per-peer, per-system sequence numbers, so each
    peer sees no gaps), the stream schedule and the queue of a parameter list being sent."""

    __slots__ = ("peer", "enc", "streams", "param_queue", "next_param")

    def __init__(self, peer: "Peer", enc: wire.Encoder, streams: Streams, now: float):
        self.peer = peer
        self.enc = enc
        self.streams = streams
        self.param_queue: collections.deque[int] = collections.deque()
        self.next_param = now


class VehicleNode:
    """One vehicle: MAVLink system ``sysid`` (compid 1), index ``index`` among the endpoint's nodes."""

    def __init__(self, ep: "Endpoint", index: int, sysid: int, params: VehicleParams, sim: SimSettings,
                 stream_defaults: StreamDefaults, recorder=None,
                 autopilot: tuple[ControlGains, AutopilotSettings] | None = None):
        self.ep = ep
        self.index = index
        self.sysid = sysid
        self.compid = wire.MAV_COMP_ID_AUTOPILOT1
        self.params = params
        self.sim = sim
        self.live = LiveSettings.from_settings(sim)
        self.vehicle = Vehicle(params, sim.physics)
        self.ap: Autopilot | None = None        # --identity px4: the modes; None: generic
        self.store: MissionStore | None = None
        ap_settings = None
        if autopilot is not None:
            gains, settings = autopilot
            ap_settings = dataclasses.replace(settings)        # PARAM_SET changes this copy
            self.store = MissionStore(ItemLimits(sim.origin, sim.reset_range_m,
                                                 min(params.v_max_x_mps, params.v_max_y_mps)))
            self.ap = Autopilot(params, gains, ap_settings, sim.physics.control_period_us / 1e6, sim.origin,
                                self.store, sim.reset_range_m)
        self.autopilot_type = wire.AUTOPILOT_GENERIC if autopilot is None else wire.AUTOPILOT_PX4
        self.parameters = Parameters(params, sim, self.live, ap_settings)
        self.failsafe = Failsafe(params)
        self.flights = Flights(sim.target_ned_m)
        self.rec = recorder
        self.stream_defaults = stream_defaults
        self.custom_mode = 0 if self.ap is None else self.ap.mode.custom_mode
        self.in_failsafe = False
        self.controller: Peer | None = None     # sender of the last accepted control message
        self.ctrl_us = sim.physics.control_period_us
        self.last_cmd_us = 0                    # sim time of the last valid command (failsafe timer)
        self.budget_us = 0.0                    # real time: sim time owed to the wall clock
        self._snap = None                       # cached snapshot; None whenever the vehicle changed
        self._pending_start = None              # (t_us, state) of a flight start not yet recorded
        self._said: dict[str, list] = {}        # warning key -> [last wall time, suppressed count]

    def channel(self, peer: "Peer", now: float) -> Channel:
        """A new channel of ``peer`` with this vehicle (the endpoint makes one per peer and node)."""
        return Channel(peer, wire.Encoder(self.sysid, self.compid, self.ep.signing),
                       Streams(self.stream_defaults, now), now)

    # -- sending -------------------------------------------------------------------------------

    def send(self, ch: Channel, frames) -> None:
        self.ep.send(ch.peer, frames, self)

    def broadcast(self, make: Callable[[wire.Encoder], list]) -> None:
        """Frames ``make(encoder)`` builds, to every peer (each with its own encoder)."""
        i = self.index
        for peer in self.ep.peers.values():
            ch = peer.channels[i]
            self.send(ch, make(ch.enc))

    def say(self, severity: wire.Severity, text: str, key: str | None = None) -> None:
        """STATUSTEXT to every peer, and into the log; a keyed warning at most once a second."""
        now = self.ep.clock()
        if key is not None:
            entry = self._said.get(key)
            if entry is not None and now - entry[0] < STATUSTEXT_HOLDOFF_S:
                entry[1] += 1
                return
            if entry is not None and entry[1]:
                text = f"{text} (+{entry[1]} more)"
            self._said[key] = [now, 0]
        self.broadcast(lambda e: e.statustext(severity, text))
        if self.rec is not None:
            self.rec.log(self.vehicle.sim_time_us, _LOG_LEVEL[severity], text)

    def ack(self, ib: wire.Inbound, ch: Channel, result: wire.Result, then: Callable[[], list] | None = None) -> None:
        """COMMAND_ACK to the sender, then (same datagram) the frames ``then()`` builds.

        Frames are built in sending order, so sequence numbers and signing timestamps grow.
        """
        frames = [ch.enc.command_ack(ib.request.command, result, (ib.sysid, ib.compid))]
        if then is not None:
            frames += then()
        self.send(ch, frames)

    def heartbeat_now(self) -> None:
        """HEARTBEAT to every peer at once (after arm, disarm, reset, crash, mode change)."""
        s = self.state()
        status = self.system_status()
        self.broadcast(lambda e: [e.heartbeat(s.armed, self.custom_mode, status, self.autopilot_type)])

    def state_frames(self, enc: wire.Encoder) -> list:
        """LOCAL_POSITION_NED, ATTITUDE, ATTITUDE_QUATERNION of the current state (lockstep reply)."""
        return enc.state_frames(self.vehicle.sim_time_us, self.state())

    # -- state ---------------------------------------------------------------------------------

    def state(self):
        s = self._snap
        if s is None:
            s = self._snap = self.vehicle.snapshot()
        return s

    def changed(self) -> None:
        """The vehicle moved or changed: the next :meth:`state` takes a new snapshot."""
        self._snap = None

    def system_status(self) -> wire.SystemStatus:
        v = self.vehicle
        if v.crashed:
            return wire.SystemStatus.EMERGENCY
        if self.in_failsafe:
            return wire.SystemStatus.CRITICAL
        return wire.SystemStatus.ACTIVE if v.armed else wire.SystemStatus.STANDBY

    def sys_status(self, enc: wire.Encoder, s) -> bytes:
        c, rc = self.ep.counters, self.ep.receiver.counters
        stabilizing = self.in_failsafe and self.live.failsafe_action == "hover"
        positioning = None if self.ap is None else self.ap_flying(s)
        return enc.sys_status(s.armed, s.crashed, stabilizing or bool(positioning), self.ep.load_permille,
                              self.ep.drop_rate, rc.dropped, (rc.malformed, rc.mavlink1 + rc.unknown_id, c.rejected,
                                                              rc.bad_signature + c.unsigned_refused), positioning)

    # -- the autopilot face (--identity px4) ------------------------------------------------------

    def ap_flying(self, s) -> bool:
        """A mode flies the onboard cascade now (not the coefficients, not disarmed)."""
        return s.armed and not self.ap.flies_coefficients

    def landed_state(self, s) -> wire.LandedState | None:
        return None if self.ap is None else self.ap.landed_state(s)

    def home_ned(self) -> tuple[float, float, float]:
        return (0.0, 0.0, 0.0) if self.ap is None else self.ap.home

    def position_target(self, enc: wire.Encoder, t_us: int, s) -> bytes:
        """The current target: the mode's while one flies, else the flights' (training) target."""
        ap = self.ap
        if ap is None or not self.ap_flying(s):
            return enc.position_target(t_us, self.flights.target_ned)
        pos, vel = ap.target()
        return enc.position_target(t_us, pos, vel)

    def mission_current(self, enc: wire.Encoder) -> bytes:
        ap, store = self.ap, self.store
        return enc.mission_current(store.current, len(store.mission), ap.mission_state(), ap.mode == Mode.MISSION)

    def autopilot_events(self) -> None:
        """Act on what the modes did: announce and record mode changes, mission progress, a landing's disarm."""
        for ev in self.ap.events():
            kind = ev.kind
            if kind == "mode":
                self._mode_changed(ev.value, ev.text)
            elif kind == "current":
                self.broadcast(lambda e: [self.mission_current(e)])
            elif kind == "reached":
                seq = ev.value
                self.broadcast(lambda e: [e.mission_item_reached(seq)])
                self.say(wire.Severity.INFO, f"mission item {seq} reached")
            elif kind == "disarm":
                self.vehicle.disarm()
                self.changed()
                self.ap.on_disarm(self.state())
                if self.flights.active:
                    self.flight_end("landed")
                self.heartbeat_now()
            elif kind == "warning":
                self.ep.counters.failsafes += 1
                self.say(wire.Severity.WARNING, ev.text)

    def _mode_changed(self, mode: Mode, reason: str) -> None:
        self.custom_mode = mode.custom_mode
        if self.in_failsafe and not self.ap.flies_coefficients:
            self.exit_failsafe(None)                 # the coefficients' failsafe hover gives way to the mode
        self.say(wire.Severity.INFO, f"mode {mode.px4_name}: {reason}")
        if self.rec is not None:
            self.rec.mode(self.vehicle.sim_time_us, self.flights.number, mode.px4_name, reason)
        self.heartbeat_now()

    def coefficients_applied(self) -> None:
        """A coefficient command was applied: OFFBOARD under the coefficients (from any mode)."""
        self.ap.coefficients(self.state(), self.vehicle.sim_time_us / 1e6)
        self.autopilot_events()

    def _autopilot_tick(self) -> None:
        """At a control period's start (real time): the mode's command for the period."""
        v = self.vehicle
        cmd = self.ap.command(self.state(), v.sim_time_us / 1e6)
        if cmd is not None and v.armed:
            v.set_command(*cmd)
            self.changed()
        self.autopilot_events()

    # -- flights -------------------------------------------------------------------------------

    def flight_start(self) -> None:
        s = self.state()
        ev = self.flights.start(s.x, s.y, s.z)
        if self.rec is not None:
            # Recorded when the flight's first step (or end) comes, so that a reset in motion
            # (MAV_CMD_USER_2) at the same sim time is part of its recorded start.
            self._pending_start = (self.vehicle.sim_time_us, s)
        self.say(wire.Severity.INFO, wire.format_flight_event(ev))

    def motion_set(self) -> None:
        """A reset in motion changed the flight just started: its recorded start carries it."""
        if self._pending_start is not None:
            self._pending_start = (self.vehicle.sim_time_us, self.state())

    def _record_start(self) -> None:
        """Write the pending flight start: /flight start event (with its motion) and the state."""
        t, s = self._pending_start
        self._pending_start = None
        self.rec.flight_start(t, self.flights.number, (s.x, s.y, s.z), s.psi, self.flights.target_ned,
                              velocity_ned=(s.x_dot, s.y_dot, s.z_dot), phi=s.phi, theta=s.theta,
                              rates_frd=(s.P, s.Q, s.R))
        self.rec.state(t, s)

    def flight_end(self, reason: str, announce: bool = True) -> str:
        """End the flight in the current state; returns its announcement (sent now if ``announce``)."""
        s = self.state()
        ev = self.flights.end(reason, s.x, s.y, s.z, self.live.target_radius_m)
        if self._pending_start is not None:
            self._record_start()
        if self.rec is not None:
            self.rec.flight_end(self.vehicle.sim_time_us, ev.flight, reason, ev.final_distance_m,
                                ev.min_distance_m, ev.reached)
        text = wire.format_flight_event(ev)
        if announce:
            self.say(wire.Severity.INFO, text)
        return text

    def control_period_done(self) -> None:
        """Bookkeeping once per control period: outcome tracking, recording."""
        if self.flights.active:
            self.flights.sample(*self.vehicle.position)
        if self.rec is not None:
            self._record_period()

    def _record_period(self) -> None:
        if self._pending_start is not None:
            self._record_start()
        self.rec.state(self.vehicle.sim_time_us, self.state())   # the snapshot itself: no dict built here

    @staticmethod
    def control_periods_done(nodes: list["VehicleNode"], stepped=None) -> None:
        """:meth:`control_period_done` of many vehicles stepped together, then each one's crash check;
        ``stepped``: their states when none touched the ground (the step's own result:
        sitl.vehicle.step_control_batch), for the flights' distances on arrays."""
        if stepped is None:
            for node in nodes:
                node.control_period_done()
                if node.vehicle.crashed:
                    node.check_crash()
            return
        S = stepped.S
        sample_many([node.flights for node in nodes], S[0], S[1], S[2])
        for node in nodes:                   # no touchdown, so no new crash
            if node.rec is not None:
                node._record_period()

    def check_crash(self) -> None:
        if self.vehicle.crashed and self.flights.active:
            self.exit_failsafe(None)
            self.flight_end("crash")
            self.say(wire.Severity.CRITICAL,
                     f"CRASH: ground contact faster than {self.sim.physics.crash_speed_mps:g} m/s; reset to fly")
            self.heartbeat_now()

    def exit_failsafe(self, text: str | None) -> None:
        if self.in_failsafe:
            self.in_failsafe = False
            if text:
                self.say(wire.Severity.NOTICE, text)

    # -- real time -----------------------------------------------------------------------------

    def step_real_time(self) -> None:
        """One physics step in real time: the mode's command (px4) or the coefficients' failsafe
        first, then the step and its bookkeeping."""
        v = self.vehicle
        ap = self.ap
        if ap is not None and v.sim_time_us % self.ctrl_us == 0:
            self._autopilot_tick()
        if v.armed and (ap is None or ap.flies_coefficients):
            self._failsafe_tick(v)
        v.step_physics()
        self._snap = None
        if v.sim_time_us % self.ctrl_us == 0:
            self.control_period_done()
        if v.crashed:
            self.check_crash()

    def _failsafe_tick(self, v: Vehicle) -> None:
        """Before a physics step: engage the failsafe after the timeout; fly it each control period."""
        if not self.in_failsafe:
            if v.sim_time_us - self.last_cmd_us <= self.live.failsafe_timeout_s * 1e6:
                return
            self.in_failsafe = True
            self.ep.counters.failsafes += 1
            self.failsafe.engage(self.state())
            self.say(wire.Severity.WARNING, f"FAILSAFE: no command for {self.live.failsafe_timeout_s:g} s, "
                                            f"{self.live.failsafe_action}")
            self.heartbeat_now()
        elif v.sim_time_us % self.ctrl_us != 0:
            return
        v.set_command(*self.failsafe.command(self.live.failsafe_action, self.state()))
        self._snap = None

    def close(self) -> None:
        """End the run: close the flight (reason 'shutdown'); the recording is the endpoint's to finish."""
        if self.flights.active:
            self.flight_end("shutdown")
