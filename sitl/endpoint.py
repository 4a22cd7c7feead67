"""The vehicle's MAVLink endpoint (DESIGN §3): one UDP socket, its peers, streams, answers and clock.

A single-threaded poll loop owns everything:

* **receive**: each datagram is recorded, split into checked frames by `sitl.wire.Receiver` and
  each decoded request handled at once (answers go back from the same socket to the sender);
* **clock**: in real time the physics runs at its own step, wall clock × speed-up, the last
  command held, with a failsafe when commands stop; in lockstep the sim advances one control
  period per command whose stamp equals the current sim time, and nothing else moves it;
* **streams**: every peer's telemetry on the wall clock (`sitl.streams`), paced parameter lists;
* **housekeeping**: peers silent longer than ``peer_timeout_s`` are dropped, counters for
  SYS_STATUS, the recorder's periodic flush.

The hot path of a lockstep step is recvfrom → Receiver.receive → Vehicle.step_control →
three pre-structured frames → one sendto; the step's bookkeeping and recording run after the
sendto, while the pilot reads the reply and computes its next command.
"""
from __future__ import annotations

import collections
import math
import os
import select
import socket
import time
from typing import Callable

from sitl import __version__, wire
from sitl.failsafe import Failsafe
from sitl.flights import Flights
from sitl.params import Parameters
from sitl.settings import LiveSettings, SimSettings, ned_out_of_range
from sitl.streams import StreamDefaults, Streams
from sitl.vehicle import Vehicle, VehicleParams

PARAMS_PER_TICK = 5          # PARAM_VALUEs per peer per pacing tick ...
PARAM_TICK_S = 0.01          # ... every 10 ms of wall clock
HOUSEKEEPING_S = 0.1
STATUSTEXT_HOLDOFF_S = 1.0   # a repeated warning goes out at most once a second (with a count)
MAX_LAG_S = 0.25             # real time: sim time the loop may owe before it gives up catching up ...
STEP_SLICE_S = 0.02          # ... and wall clock it spends stepping before it looks at the socket again
MAX_YAW_RAD = 2 * math.pi    # reset yaw range

# STATUSTEXT severity -> foxglove.Log level of the recording
_LOG_LEVEL = {wire.Severity.EMERGENCY: "fatal", wire.Severity.ALERT: "fatal", wire.Severity.CRITICAL: "error",
              wire.Severity.ERROR: "error", wire.Severity.WARNING: "warning", wire.Severity.NOTICE: "info",
              wire.Severity.INFO: "info", wire.Severity.DEBUG: "debug"}


def _sw_version() -> int:
    """AUTOPILOT_VERSION.flight_sw_version: major, minor, patch, type (255 = official) bytes, from
    the package's own version (the recording's "version" too; no metadata lookup at start)."""
    try:
        parts = [int(p) for p in __version__.split(".")[:3]]
    except ValueError:
        parts = [0, 0, 0]
    parts += [0] * (3 - len(parts))
    return parts[0] << 24 | parts[1] << 16 | parts[2] << 8 | 255


class Peer:
    """Someone we talk to: a sender (dropped when silent) or an ``--out`` ground station (kept)."""

    __slots__ = ("addr", "name", "last_rx", "permanent", "streams", "enc", "param_queue", "next_param")

    def __init__(self, addr, streams: Streams, enc: wire.Encoder, now: float, permanent: bool = False):
        self.addr = addr
        self.name = f"{addr[0]}:{addr[1]}"
        self.last_rx = now
        self.permanent = permanent
        self.streams = streams
        self.enc = enc                      # per-peer sequence numbers: each peer sees no gaps
        self.param_queue: collections.deque[int] = collections.deque()
        self.next_param = now


class Counters:
    """Endpoint-level counts (the receiver's drop counts are in ``wire.LinkCounters``)."""
    __slots__ = ("rejected", "unsigned_refused", "other_target", "disarmed_commands", "stale_stamps",
                 "steps", "peers_joined", "peers_dropped", "peers_refused", "tx_datagrams", "tx_errors",
                 "lag_s", "failsafes")

    def __init__(self):
        for name in self.__slots__:
            setattr(self, name, 0)


class Endpoint:
    """The vehicle behind one UDP socket. ``run()`` serves until ``stop()``; ``close()`` ends the run.

    ``recorder`` (a `sitl.recorder.Recorder`, or None) may also be attached as ``.rec`` before
    ``run()``: sitl-run binds the socket first, so a busy port leaves no recording behind.
    ``clock`` is the wall clock (s, monotonic) of the real-time mode, the streams and the peer
    timeouts; tests inject a fake one and drive the loop with :meth:`serve_once`.
    """

    def __init__(self, params: VehicleParams, sim: SimSettings, *, bind=("127.0.0.1", 14550), outs=(),
                 sysid: int = 1, recorder=None, signing: wire.Signing | None = None,
                 log: Callable[[str], None] = print, clock: Callable[[], float] = time.monotonic):
        self.params = params
        self.sim = sim
        self._clock = clock                     # wall clock, s (monotonic): real time, streams, peers
        self.live = LiveSettings.from_settings(sim)
        self.sysid = sysid
        self.compid = wire.MAV_COMP_ID_AUTOPILOT1
        self.rec = recorder
        self.signing = signing
        self.log = log
        self.vehicle = Vehicle(params, sim.physics)
        self.parameters = Parameters(params, sim, self.live)
        self.failsafe = Failsafe(params)
        self.flights = Flights(sim.target_ned_m)
        self.receiver = wire.Receiver(signing)
        self.counters = Counters()
        self.lockstep = sim.lockstep
        self.custom_mode = 0
        self.in_failsafe = False
        self.controller: Peer | None = None
        self._ctrl_us = sim.physics.control_period_us
        self._dt_us = sim.physics.physics_dt_us
        self._last_cmd_us = 0                   # sim time of the last valid command (failsafe timer)
        self._snap = None                       # cached snapshot; None whenever the vehicle changed
        self._pending_start = None              # (t_us, state) of a flight start not yet recorded
        self._stream_defaults = StreamDefaults(sim.stream_rate_hz, sim.status_rate_hz)
        self._uid = sysid
        self._sw_version = _sw_version()
        self._said: dict[str, list] = {}        # warning key -> [last wall time, suppressed count]
        self._stopping = False
        self._closed = False

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self._poll = select.poll()
        self._poll.register(self.sock, select.POLLIN)
        # stop() writes here: a signal handler's stop ends the wait at once (an interrupted poll is
        # retried with the rest of its timeout, PEP 475, so a flag alone waited up to max_wait_s)
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_w, False)
        self._poll.register(self._wake_r, select.POLLIN)

        now = self._clock()
        self.started_wall = now
        self.peers: dict[tuple, Peer] = {}
        for addr in outs:
            self.peers[addr] = self._new_peer(addr, now, permanent=True)
        self._last_advance = now
        self._budget_us = 0.0
        self._next_timers = now
        self._next_house = now
        self._busy_s = 0.0
        self._load_permille = 0
        self._drop_window = (0, 0, now)        # (frames, dropped) at the start of the status window
        self._drop_rate = 0
        self._lag_reported = 0.0

        self._handlers = {
            wire.Control: self._on_control, wire.Rejected: self._on_control,
            wire.Reset: self._on_reset, wire.ResetMotion: self._on_reset_motion, wire.Arm: self._on_arm, wire.SetMode: self._on_set_mode,
            wire.MessageInterval: self._on_message_interval, wire.GetMessageInterval: self._on_get_interval,
            wire.RequestMessage: self._on_request_message, wire.OtherCommand: self._on_other_command,
            wire.ParamList: self._on_param_list, wire.ParamRead: self._on_param_read,
            wire.ParamSet: self._on_param_set, wire.Timesync: self._on_timesync,
            wire.FtpRequest: self._on_ftp, wire.MissionList: self._on_mission_list,
            wire.SetupSigning: self._on_setup_signing, wire.Ignored: lambda ib, peer: None,
        }
        self._stream_frames = {
            "HEARTBEAT": lambda e, t, s: e.heartbeat(s.armed, self.custom_mode, self._system_status()),
            "ATTITUDE": lambda e, t, s: e.attitude(t, s),
            "ATTITUDE_QUATERNION": lambda e, t, s: e.attitude_quaternion(t, s),
            "LOCAL_POSITION_NED": lambda e, t, s: e.local_position(t, s),
            "GLOBAL_POSITION_INT": lambda e, t, s: e.global_position(t, s, sim.origin),
            "POSITION_TARGET_LOCAL_NED": lambda e, t, s: e.position_target(t, self.flights.target_ned),
            "ACTUATOR_CONTROL_TARGET": lambda e, t, s: e.actuator_target(t, s.c_T, s.c_My, s.c_Mx),
            "SYS_STATUS": lambda e, t, s: self._sys_status(e, s),
            "HOME_POSITION": lambda e, t, s: e.home_position(t, sim.origin),
            "EXTENDED_SYS_STATE": lambda e, t, s: e.extended_sys_state(s.on_ground),
            "SYSTEM_TIME": lambda e, t, s: e.system_time(time.time_ns() // 1000, t),
        }

    # =========================================================================================
    # loop

    def run(self) -> None:
        """Serve until :meth:`stop` is called (e.g. from a signal handler)."""
        while not self._stopping:
            self.serve_once()

    def serve_once(self, max_wait_s: float = 0.05) -> None:
        """One turn of the loop: wait for a datagram (at most until the next timer or ``max_wait_s``
        of real time), advance the real-time clock, handle the datagram, run the due timers.

        One datagram per turn: poll says one is there, so recvfrom never comes back empty (a
        second recvfrom to find the queue empty cost a system call and an exception per lockstep
        step), and under a flood the timers are looked at after every datagram.
        """
        clock = self._clock
        now = clock()
        ready = self._poll.poll(max(0.0, min(self._next_timers - now, max_wait_s)) * 1000.0)
        t0 = clock()
        if not self.lockstep:
            self._advance_real_time(t0)          # the time that passed ran under the command held until now
        if ready:
            try:
                data, addr = self.sock.recvfrom(65535)
            except OSError:                     # gone after all; ICMP errors surfacing on Linux
                data = None
            if data is not None:
                self._on_datagram(data, addr)
        now = clock()
        if now >= self._next_timers:
            self._timers(now)
        self._busy_s += clock() - t0

    def stop(self) -> None:
        self._stopping = True
        try:
            os.write(self._wake_w, b"\0")
        except OSError:                         # closed already, or a byte is waiting there anyway
            pass

    @property
    def stopping(self) -> bool:
        return self._stopping

    def close(self) -> str:
        """End the run: close the flight (reason 'shutdown'), announce, finish the recording.

        Returns the one-line summary (also announced, shortened, by STATUSTEXT).
        """
        if self._closed:
            return ""
        self._closed = True
        if self.flights.active:
            self._flight_end("shutdown")
        c, rc = self.counters, self.receiver.counters
        self._say(wire.Severity.NOTICE, f"sitl stopping: dropped {rc.dropped} rejected {c.rejected} "
                                        f"unsigned {c.unsigned_refused}")
        summary = self.summary()
        if self.rec is not None:
            self.rec.close()
        self.sock.close()
        os.close(self._wake_r)
        os.close(self._wake_w)
        return summary

    def summary(self) -> str:
        c, rc, v = self.counters, self.receiver.counters, self.vehicle
        wall = self._clock() - self.started_wall
        return (f"ran {wall:.1f} s wall, {v.sim_time_us / 1e6:.2f} s sim, {c.steps} lockstep steps, "
                f"{self.flights.number} flights; rx {rc.datagrams} datagrams {rc.frames} frames, dropped "
                f"{rc.dropped} (malformed {rc.malformed}, mavlink1 {rc.mavlink1}, unknown id {rc.unknown_id}, "
                f"bad signature {rc.bad_signature}); rejected {c.rejected}, unsigned refused "
                f"{c.unsigned_refused}, other target {c.other_target}, stale stamps {c.stale_stamps}, "
                f"while disarmed {c.disarmed_commands}; failsafes {c.failsafes}; peers joined "
                f"{c.peers_joined} dropped {c.peers_dropped} refused {c.peers_refused}; tx {c.tx_datagrams} "
                f"datagrams, {c.tx_errors} errors; lag {c.lag_s:.2f} s")

    # =========================================================================================
    # sending

    def _new_peer(self, addr, now: float, permanent: bool = False) -> Peer:
        return Peer(addr, Streams(self._stream_defaults, now), wire.Encoder(self.sysid, self.compid, self.signing),
                    now, permanent)

    def _send(self, peer: Peer, frames) -> None:
        """Send frames to ``peer``: batched into few datagrams, or one datagram per frame."""
        datagrams = wire.batch(frames) if self.sim.batch_datagrams else frames
        sendto, addr, rec = self.sock.sendto, peer.addr, self.rec
        for dg in datagrams:
            try:
                sendto(dg, addr)
            except OSError:                         # buffer full, unreachable: a lost datagram
                self.counters.tx_errors += 1
                continue
            self.counters.tx_datagrams += 1
            if rec is not None:
                rec.mavlink_out(self.vehicle.sim_time_us, wire.strip_signatures(dg) if self.signing else dg,
                                peer=peer.name)

    def _broadcast(self, make: Callable[[wire.Encoder], list]) -> None:
        for peer in self.peers.values():
            self._send(peer, make(peer.enc))

    def _say(self, severity: wire.Severity, text: str, key: str | None = None) -> None:
        """STATUSTEXT to every peer, and into the log; a keyed warning at most once a second."""
        now = self._clock()
        if key is not None:
            entry = self._said.get(key)
            if entry is not None and now - entry[0] < STATUSTEXT_HOLDOFF_S:
                entry[1] += 1
                return
            if entry is not None and entry[1]:
                text = f"{text} (+{entry[1]} more)"
            self._said[key] = [now, 0]
        self._broadcast(lambda e: e.statustext(severity, text))
        if self.rec is not None:
            self.rec.log(self.vehicle.sim_time_us, _LOG_LEVEL[severity], text)

    def _heartbeat_now(self) -> None:
        """HEARTBEAT to every peer at once (after arm, disarm, reset, crash, mode change)."""
        s = self._state()
        status = self._system_status()
        self._broadcast(lambda e: [e.heartbeat(s.armed, self.custom_mode, status)])

    def _state_frames(self, enc: wire.Encoder) -> list:
        """LOCAL_POSITION_NED, ATTITUDE, ATTITUDE_QUATERNION of the current state (lockstep reply)."""
        t, s = self.vehicle.sim_time_us, self._state()
        return [enc.local_position(t, s), enc.attitude(t, s), enc.attitude_quaternion(t, s)]

    # =========================================================================================
    # state

    def _state(self):
        s = self._snap
        if s is None:
            s = self._snap = self.vehicle.snapshot()
        return s

    def _system_status(self) -> wire.SystemStatus:
        v = self.vehicle
        if v.crashed:
            return wire.SystemStatus.EMERGENCY
        if self.in_failsafe:
            return wire.SystemStatus.CRITICAL
        return wire.SystemStatus.ACTIVE if v.armed else wire.SystemStatus.STANDBY

    def _sys_status(self, enc: wire.Encoder, s) -> bytes:
        c, rc = self.counters, self.receiver.counters
        stabilizing = self.in_failsafe and self.live.failsafe_action == "hover"
        return enc.sys_status(s.armed, s.crashed, stabilizing, self._load_permille, self._drop_rate,
                              rc.dropped, (rc.malformed, rc.mavlink1 + rc.unknown_id, c.rejected,
                                           rc.bad_signature + c.unsigned_refused))

    # =========================================================================================
    # flights

    def _flight_start(self) -> None:
        s = self._state()
        ev = self.flights.start(s.x, s.y, s.z)
        if self.rec is not None:
            # Recorded when the flight's first step (or end) comes, so that a reset in motion
            # (MAV_CMD_USER_2) at the same sim time is part of its recorded start.
            self._pending_start = (self.vehicle.sim_time_us, s)
        self._say(wire.Severity.INFO, wire.format_flight_event(ev))

    def _record_start(self) -> None:
        """Write the pending flight start: /flight start event (with its motion) and the state."""
        t, s = self._pending_start
        self._pending_start = None
        self.rec.flight_start(t, self.flights.number, (s.x, s.y, s.z), s.psi, self.flights.target_ned,
                              velocity_ned=(s.x_dot, s.y_dot, s.z_dot), phi=s.phi, theta=s.theta,
                              rates_frd=(s.P, s.Q, s.R))
        self.rec.state(t, s)

    def _flight_end(self, reason: str, announce: bool = True) -> str:
        """End the flight in the current state; returns its announcement (sent now if ``announce``)."""
        s = self._state()
        ev = self.flights.end(reason, s.x, s.y, s.z, self.live.target_radius_m)
        if self._pending_start is not None:
            self._record_start()
        if self.rec is not None:
            self.rec.flight_end(self.vehicle.sim_time_us, ev.flight, reason, ev.final_distance_m,
                                ev.min_distance_m, ev.reached)
        text = wire.format_flight_event(ev)
        if announce:
            self._say(wire.Severity.INFO, text)
        return text

    def _control_period_done(self) -> None:
        """Bookkeeping once per control period: outcome tracking, recording, crash."""
        s = self._state()
        if self.flights.active:
            self.flights.sample(s.x, s.y, s.z)
        if self.rec is not None:
            if self._pending_start is not None:
                self._record_start()
            self.rec.state(self.vehicle.sim_time_us, s)         # the snapshot itself: no dict built here

    def _check_crash(self) -> None:
        if self.vehicle.crashed and self.flights.active:
            self._exit_failsafe(None)
            self._flight_end("crash")
            self._say(wire.Severity.CRITICAL,
                      f"CRASH: ground contact faster than {self.sim.physics.crash_speed_mps:g} m/s; reset to fly")
            self._heartbeat_now()

    def _exit_failsafe(self, text: str | None) -> None:
        if self.in_failsafe:
            self.in_failsafe = False
            if text:
                self._say(wire.Severity.NOTICE, text)

    # =========================================================================================
    # clock

    def _advance_real_time(self, now: float) -> None:
        """Step the physics to wall clock × speed-up.

        At most STEP_SLICE_S of wall clock is spent per call, so datagrams and streams are never
        starved; sim time the CPU cannot deliver (owed beyond MAX_LAG_S) is given up and counted.
        """
        speed = self.live.speedup
        self._budget_us += (now - self._last_advance) * speed * 1e6
        self._last_advance = now
        dt = self._dt_us
        v = self.vehicle
        deadline = now + STEP_SLICE_S
        n = 0
        while self._budget_us >= dt:
            self._budget_us -= dt
            if v.armed:
                self._failsafe_tick(v)
            v.step_physics()
            self._snap = None
            if v.sim_time_us % self._ctrl_us == 0:
                self._control_period_done()
            if v.crashed:
                self._check_crash()
            n += 1
            if n % 64 == 0 and self._clock() > deadline:
                break
        cap = MAX_LAG_S * speed * 1e6
        if self._budget_us > cap:
            self.counters.lag_s += (self._budget_us - cap) / 1e6
            self._budget_us = cap

    def _failsafe_tick(self, v: Vehicle) -> None:
        """Before a physics step: engage the failsafe after the timeout; fly it each control period."""
        if not self.in_failsafe:
            if v.sim_time_us - self._last_cmd_us <= self.live.failsafe_timeout_s * 1e6:
                return
            self.in_failsafe = True
            self.counters.failsafes += 1
            self.failsafe.engage(self._state())
            self._say(wire.Severity.WARNING, f"FAILSAFE: no command for {self.live.failsafe_timeout_s:g} s, "
                                             f"{self.live.failsafe_action}")
            self._heartbeat_now()
        elif v.sim_time_us % self._ctrl_us != 0:
            return
        v.set_command(*self.failsafe.command(self.live.failsafe_action, self._state()))
        self._snap = None

    # =========================================================================================
    # timers: streams, parameter pacing, housekeeping

    def _timers(self, now: float) -> None:
        if now >= self._next_house:
            self._housekeeping(now)
        t_us = self.vehicle.sim_time_us
        nxt = self._next_house
        frames_for = self._stream_frames
        for peer in self.peers.values():
            streams = peer.streams
            if now >= streams.next_due:
                names = streams.due(now)
                if names:
                    s, enc = self._state(), peer.enc
                    self._send(peer, [frames_for[n](enc, t_us, s) for n in names])
            if peer.param_queue and now >= peer.next_param:
                self._send_params(peer)
                peer.next_param = now + PARAM_TICK_S
            nxt = min(nxt, streams.next_due, peer.next_param if peer.param_queue else nxt)
        self._next_timers = nxt

    def _send_params(self, peer: Peer) -> None:
        n, frames = len(self.parameters), []
        for _ in range(min(PARAMS_PER_TICK, len(peer.param_queue))):
            i = peer.param_queue.popleft()
            name, value = self.parameters.at(i)
            frames.append(peer.enc.param_value(name, value, i, n))
        self._send(peer, frames)

    def _housekeeping(self, now: float) -> None:
        self._next_house = now + HOUSEKEEPING_S
        timeout = self.sim.peer_timeout_s
        for addr in [a for a, p in self.peers.items() if not p.permanent and now - p.last_rx > timeout]:
            peer = self.peers.pop(addr)
            self.counters.peers_dropped += 1
            if self.controller is peer:
                self.controller = None
            self.log(f"peer {peer.name} dropped (silent for more than {timeout:g} s)")
        frames0, dropped0, t0 = self._drop_window
        if now - t0 >= 1.0:                     # load and drop rate over the last second
            rc = self.receiver.counters
            d_frames, d_dropped = rc.frames - frames0, rc.dropped - dropped0
            total = d_frames + d_dropped
            self._drop_rate = int(10000 * d_dropped / total) if total else 0
            self._load_permille = int(1000 * self._busy_s / (now - t0))
            self._busy_s = 0.0
            self._drop_window = (rc.frames, rc.dropped, now)
        if self.counters.lag_s - self._lag_reported >= 1.0:
            self._lag_reported = self.counters.lag_s
            self.log(f"real time: the physics cannot keep up with speed-up {self.live.speedup:g}; "
                     f"sim time is {self.counters.lag_s:.1f} s behind")
        if self.rec is not None:
            self.rec.poll()

    # =========================================================================================
    # receiving

    def _on_datagram(self, data: bytes, addr) -> None:
        inbound = self.receiver.receive(data)
        peer = self.peers.get(addr)
        if self.rec is not None:
            # Recorded per peer; datagrams of strangers (garbage, refused) on one anonymous channel.
            self.rec.mavlink_in(self.vehicle.sim_time_us, wire.strip_signatures(data) if self.signing else data,
                                peer=peer.name if peer is not None else (f"{addr[0]}:{addr[1]}" if inbound
                                                                         and len(self.peers) < self.sim.max_peers
                                                                         else None))
        if not inbound:
            return
        now = self._clock()
        if peer is None:
            if len(self.peers) >= self.sim.max_peers:
                self.counters.peers_refused += 1
                return
            peer = self.peers[addr] = self._new_peer(addr, now)
            self.counters.peers_joined += 1
            self._next_timers = now
            self.log(f"peer {peer.name} joined (sysid {inbound[0].sysid}, compid {inbound[0].compid})")
        peer.last_rx = now
        sysid, compid, handlers = self.sysid, self.compid, self._handlers
        for ib in inbound:
            tgt = ib.target
            if tgt is not None and (tgt[0] not in (0, sysid) or tgt[1] not in (0, compid)):
                self.counters.other_target += 1
                continue
            if self.signing is not None and ib.changes_state and not ib.signed:
                self._refuse_unsigned(ib, peer)
                continue
            handlers[type(ib.request)](ib, peer)

    def _refuse_unsigned(self, ib: wire.Inbound, peer: Peer) -> None:
        self.counters.unsigned_refused += 1
        req = ib.request
        what = type(req).__name__
        if hasattr(req, "command"):
            self._send(peer, [peer.enc.command_ack(req.command, wire.Result.DENIED, (ib.sysid, ib.compid))])
        elif isinstance(req, wire.ParamSet):
            self._echo_param(req.name, peer)
        elif self.lockstep and isinstance(req, (wire.Control, wire.Rejected)):
            self._send(peer, self._state_frames(peer.enc))
        self._say(wire.Severity.WARNING, f"unsigned {what} refused: signing required", key="unsigned")

    # -- control -------------------------------------------------------------------------------

    def _on_control(self, ib: wire.Inbound, peer: Peer) -> None:
        req, v = ib.request, self.vehicle
        why = None
        if type(req) is wire.Rejected:
            self.counters.rejected += 1
            why, key = f"command rejected: {req.field} {req.reason}", "rejected:" + req.field
        elif not self.live.coefficient_mode and req.carrier == wire.CARRIER_ATTITUDE_TARGET:
            self.counters.rejected += 1
            why, key = "SET_ATTITUDE_TARGET refused: SIM_COEF_MODE is 0", "coef_mode"
        elif not v.armed:
            self.counters.disarmed_commands += 1
            why = "command ignored: crashed, reset first" if v.crashed else "command ignored: disarmed"
            key = "disarmed"
        if why is not None:
            self._say(wire.Severity.WARNING, why, key=key)
            if self.lockstep:
                self._send(peer, self._state_frames(peer.enc))
            return
        self.controller = peer
        if self.lockstep:
            if req.stamp_ms != wire.time_boot_ms(v.sim_time_us):
                self.counters.stale_stamps += 1          # duplicate or stale: no step, state again
                self._send(peer, self._state_frames(peer.enc))
                return
            v.set_command(req.c_T, req.c_My, req.c_Mx)
            v.step_control()
            self._snap = None
            self.counters.steps += 1
            # The reply first: the bookkeeping and recording below overlap with the pilot's turn.
            self._send(peer, self._state_frames(peer.enc))
            self._control_period_done()
            if v.crashed:
                self._check_crash()
            return
        v.set_command(req.c_T, req.c_My, req.c_Mx)
        self._snap = None
        self._last_cmd_us = v.sim_time_us
        self._exit_failsafe("control resumed")

    # -- commands ------------------------------------------------------------------------------

    def _ack(self, ib: wire.Inbound, peer: Peer, result: wire.Result, then: Callable[[], list] | None = None) -> None:
        """COMMAND_ACK to the sender, then (same datagram) the frames ``then()`` builds.

        Frames are built in sending order, so sequence numbers and signing timestamps grow.
        """
        frames = [peer.enc.command_ack(ib.request.command, result, (ib.sysid, ib.compid))]
        if then is not None:
            frames += then()
        self._send(peer, frames)

    def _on_reset(self, ib: wire.Inbound, peer: Peer) -> None:
        req = ib.request
        rng = self.sim.reset_range_m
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
            self.counters.rejected += 1
            self._ack(ib, peer, wire.Result.DENIED)
            self._say(wire.Severity.WARNING, f"reset denied: {why}", key="reset")
            return
        v = self.vehicle
        ended = self._flight_end("reset", announce=False) if self.flights.active else None
        v.reset(req.start_ned, req.yaw)
        self._snap = None
        self._last_cmd_us = v.sim_time_us
        self._exit_failsafe(None)
        if req.target_ned is not None and req.target_ned != self.flights.target_ned:
            self.flights.target_ned = tuple(req.target_ned)
            if self.rec is not None:
                self.rec.target(v.sim_time_us, self.flights.target_ned)
        self._ack(ib, peer, wire.Result.ACCEPTED, lambda: self._state_frames(peer.enc))   # first: ACK, new state
        if ended is not None:
            self._say(wire.Severity.INFO, ended)
        self._flight_start()
        self._heartbeat_now()

    def _on_reset_motion(self, ib: wire.Inbound, peer: Peer) -> None:
        """MAV_CMD_USER_2: the motion of the flight just reset (no step runs); DENIED, unchanged, if invalid."""
        req, v = ib.request, self.vehicle
        bound = self.sim.reset_rate_max_rad_s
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
            self.counters.rejected += 1
            self._ack(ib, peer, wire.Result.DENIED)
            self._say(wire.Severity.WARNING, f"reset motion denied: {why}", key="reset_motion")
            return
        self._snap = None
        if self._pending_start is not None:                      # the flight's recorded start carries it
            self._pending_start = (v.sim_time_us, self._state())
        self._ack(ib, peer, wire.Result.ACCEPTED, lambda: self._state_frames(peer.enc))   # first: ACK, new state

    def _on_arm(self, ib: wire.Inbound, peer: Peer) -> None:
        v = self.vehicle
        if ib.request.arm:
            if not v.arm():
                self._ack(ib, peer, wire.Result.DENIED)
                self._say(wire.Severity.WARNING, "arming refused: crashed, reset first", key="arm")
                return
            self._snap = None
            self._ack(ib, peer, wire.Result.ACCEPTED)
            if not self.flights.active:
                self._last_cmd_us = v.sim_time_us
                self._flight_start()
        else:
            v.disarm()
            self._snap = None
            self._exit_failsafe(None)
            self._ack(ib, peer, wire.Result.ACCEPTED)
            if self.flights.active:
                self._flight_end("disarm")
        self._heartbeat_now()

    def _on_set_mode(self, ib: wire.Inbound, peer: Peer) -> None:
        mode = ib.request.custom_mode
        if mode is None:
            self._ack(ib, peer, wire.Result.DENIED)
            return
        self.custom_mode = mode             # shown in HEARTBEAT; the vehicle has one way to fly
        self._ack(ib, peer, wire.Result.ACCEPTED)
        self._heartbeat_now()

    def _on_message_interval(self, ib: wire.Inbound, peer: Peer) -> None:
        req = ib.request
        name = wire.message_name(req.message_id) if req.message_id >= 0 else None
        ok = name is not None and peer.streams.set_interval(name, req.interval_us, self._clock())
        self._next_timers = self._clock()
        self._ack(ib, peer, wire.Result.ACCEPTED if ok else wire.Result.DENIED)

    def _on_get_interval(self, ib: wire.Inbound, peer: Peer) -> None:
        req = ib.request
        name = wire.message_name(req.message_id) if req.message_id >= 0 else None
        iv = peer.streams.interval(name) if name else None
        self._ack(ib, peer, wire.Result.ACCEPTED,
                  lambda: [peer.enc.message_interval(req.message_id, 0 if iv is None else iv)])

    def _on_request_message(self, ib: wire.Inbound, peer: Peer) -> None:
        mid = ib.request.message_id
        enc = peer.enc
        if mid == wire.message_id("AUTOPILOT_VERSION"):
            self._ack(ib, peer, wire.Result.ACCEPTED, lambda: [enc.autopilot_version(self._sw_version, self._uid)])
            return
        name = wire.message_name(mid) if mid >= 0 else None
        make = self._stream_frames.get(name) if name else None
        if make is None:
            self._ack(ib, peer, wire.Result.UNSUPPORTED)
            return
        self._ack(ib, peer, wire.Result.ACCEPTED, lambda: [make(enc, self.vehicle.sim_time_us, self._state())])

    def _on_other_command(self, ib: wire.Inbound, peer: Peer) -> None:
        self._ack(ib, peer, wire.Result.UNSUPPORTED)

    # -- parameters, time, files, missions, signing ---------------------------------------------

    def _on_param_list(self, ib: wire.Inbound, peer: Peer) -> None:
        peer.param_queue = collections.deque(range(len(self.parameters)))
        peer.next_param = self._clock()
        self._next_timers = peer.next_param

    def _on_param_read(self, ib: wire.Inbound, peer: Peer) -> None:
        req = ib.request
        i = self.parameters.index(req.name) if req.index < 0 else req.index
        if 0 <= i < len(self.parameters):
            name, value = self.parameters.at(i)
            self._send(peer, [peer.enc.param_value(name, value, i, len(self.parameters))])

    def _echo_param(self, name: str, peer: Peer | None) -> None:
        """PARAM_VALUE of ``name`` to ``peer`` (None: to every peer)."""
        i = self.parameters.index(name)
        if i < 0:
            return
        name, value = self.parameters.at(i)
        n = len(self.parameters)
        if peer is None:
            self._broadcast(lambda e: [e.param_value(name, value, i, n)])
        else:
            self._send(peer, [peer.enc.param_value(name, value, i, n)])

    def _on_param_set(self, ib: wire.Inbound, peer: Peer) -> None:
        req = ib.request
        why = self.parameters.set(req.name, req.value)
        if why is None:
            self._echo_param(req.name, None)     # everyone sees the new value
            self.log(f"parameter {req.name} set to {req.value:g} by {peer.name}")
            if self.rec is not None:
                self.rec.log(self.vehicle.sim_time_us, "info", f"param {req.name} = {req.value:g}")
        else:
            self._echo_param(req.name, peer)     # the unchanged value
            self._say(wire.Severity.WARNING, f"PARAM_SET refused: {why}", key="param:" + req.name)

    def _on_timesync(self, ib: wire.Inbound, peer: Peer) -> None:
        req = ib.request
        if req.tc1_ns == 0:                      # a request (v2): answer with our clock, sim time in ns
            self._send(peer, [peer.enc.timesync(self.vehicle.sim_time_us * 1000, req.ts1_ns)])

    def _on_ftp(self, ib: wire.Inbound, peer: Peer) -> None:
        self._send(peer, [peer.enc.ftp_nak(ib.request, (ib.sysid, ib.compid))])

    def _on_mission_list(self, ib: wire.Inbound, peer: Peer) -> None:
        self._send(peer, [peer.enc.mission_count(ib.request.mission_type, (ib.sysid, ib.compid))])

    def _on_setup_signing(self, ib: wire.Inbound, peer: Peer) -> None:
        self.counters.rejected += 1
        self._say(wire.Severity.WARNING, "SETUP_SIGNING refused: key comes from --signing-key", key="setup_signing")
