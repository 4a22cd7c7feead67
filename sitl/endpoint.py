"""The vehicles' MAVLink endpoint (DESIGN §3): one UDP socket, its peers, the clock and the dispatch.

A single-threaded poll loop owns everything:

* **receive**: each datagram is recorded, split into checked frames by `sitl.wire.Receiver` and
  each request routed to the vehicle its target_system names (sitl/node.py; target 0: every
  vehicle), the commands to their handlers (sitl/commands.py); answers go back from the same
  socket to the sender;
* **clock**: in real time each vehicle's physics runs at its own step, wall clock × its speed-up,
  the last command held, with a failsafe when commands stop; in lockstep a vehicle advances one
  control period per command whose stamp equals its sim time, and nothing else moves it. The
  lockstep commands of one datagram are stepped together (`sitl.vehicle.step_control_batch`:
  one batched physics call, each vehicle's result bit-identical to its own step) and their
  replies to one peer go out packed, several frames to a datagram (DESIGN §3 "Many vehicles
  in one process");
* **streams**: every peer's telemetry of every vehicle on the wall clock (`sitl.streams`), paced
  parameter lists;
* **housekeeping**: peers silent longer than ``peer_timeout_s`` are dropped, counters for
  SYS_STATUS, the recorders' periodic flush.

The hot path of a lockstep step is recvfrom → Receiver.receive → Vehicle.step_control → three
pre-structured frames a vehicle → one sendto; the step's bookkeeping and recording run after the
sendto, while the pilot reads the reply and computes its next command.

Over 500 lines on purpose: the loop, the dispatch, the lockstep batch and the timers all work on
the one socket and peer table; what acts on one vehicle lives in sitl/node.py and sitl/commands.py.
"""
from __future__ import annotations

import ipaddress
import os
import select
import socket
import time
from typing import Callable

from sitl import wire
from sitl.commands import HANDLERS, STREAM_FRAMES, mission_tick, on_setpoint, refuse_unsigned
from sitl.control import ControlGains, load_control_gains
from sitl.px4 import AutopilotSettings, load_autopilot_settings
from sitl.node import Channel, VehicleNode
from sitl.settings import SimSettings
from sitl.streams import StreamDefaults
from sitl.vehicle import BATCH_MIN, VehicleParams, set_command_batch, state_columns, step_control_batch

PARAMS_PER_TICK = 5          # PARAM_VALUEs per peer per pacing tick ...
PARAM_TICK_S = 0.01          # ... every 10 ms of wall clock
HOUSEKEEPING_S = 0.1
MAX_LAG_S = 0.25             # real time: sim time the loop may owe before it gives up catching up ...
STEP_SLICE_S = 0.02          # ... and wall clock it spends stepping before it looks at the socket again
MAX_VEHICLES = 250           # DESIGN §3: 1 <= N <= 250 (sysids up to 250; 255 is the ground station's)
FLEET_STREAM_MIN_HZ = 1.0    # with N > 1 vehicles each streams at stream_rate_hz / N, at least this


class Peer:
    """Someone we talk to: a sender (dropped when silent) or an ``--out`` ground station (kept).
    ``channels[i]`` is its link with vehicle i (sitl.node.Channel)."""

    __slots__ = ("addr", "name", "last_rx", "permanent", "channels", "run_datagram")

    def __init__(self, addr, now: float, permanent: bool = False):
        self.addr = addr
        self.name = f"{addr[0]}:{addr[1]}"
        # how large the replies to its control runs may be packed (wire.RUN_REPLY_DATAGRAM on loopback)
        self.run_datagram = wire.RUN_REPLY_DATAGRAM if _is_loopback(addr[0]) else wire.MAX_DATAGRAM
        self.last_rx = now
        self.permanent = permanent
        self.channels: list[Channel] = []


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class Counters:
    """Endpoint-level counts (the receiver's drop counts are in ``wire.LinkCounters``)."""
    __slots__ = ("rejected", "unsigned_refused", "other_target", "disarmed_commands", "stale_stamps",
                 "steps", "peers_joined", "peers_dropped", "peers_refused", "tx_datagrams", "tx_errors",
                 "lag_s", "failsafes")

    def __init__(self):
        for name in self.__slots__:
            setattr(self, name, 0)


def fleet_stream_defaults(sim: SimSettings, vehicles: int, autopilot: bool = False) -> StreamDefaults:
    """The streams' default rates: sim.yaml's for one vehicle; for N > 1 the telemetry rate divided
    among the vehicles (a fleet streams to a peer about what one vehicle does), at least 1 Hz each.
    A peer raises any vehicle's rates with SET_MESSAGE_INTERVAL addressed to it."""
    if vehicles == 1:
        return StreamDefaults(sim.stream_rate_hz, sim.status_rate_hz, autopilot)
    fast = max(FLEET_STREAM_MIN_HZ, sim.stream_rate_hz / vehicles)
    return StreamDefaults(fast, min(sim.status_rate_hz, fast), autopilot)


class Endpoint:
    """The vehicles behind one UDP socket. ``run()`` serves until ``stop()``; ``close()`` ends the run.

    ``vehicles`` N: MAVLink systems ``sysid`` … ``sysid + N − 1`` (``nodes[i]``, sitl/node.py).
    A recorder (`sitl.recorder.Recorder`, or None) per vehicle may be attached as
    ``nodes[i].rec`` before ``run()``: sitl-run binds the socket first, so a busy port leaves no
    recording behind. ``clock`` is the wall clock (s, monotonic) of the real-time mode, the
    streams and the peer timeouts; tests inject a fake one and drive the loop with :meth:`serve_once`.
    ``identity`` "px4" (sitl-run's default) or "generic" (sitl/node.py); the px4 identity's
    controller gains and mode settings are ``gains`` and ``autopilot`` (vehicle.yaml's by default).
    """

    def __init__(self, params: VehicleParams, sim: SimSettings, *, bind=("127.0.0.1", 14550), outs=(),
                 sysid: int = 1, vehicles: int = 1, signing: wire.Signing | None = None,
                 log: Callable[[str], None] = print, clock: Callable[[], float] = time.monotonic,
                 identity: str = "px4", gains: ControlGains | None = None,
                 autopilot: AutopilotSettings | None = None):
        if not 1 <= vehicles <= MAX_VEHICLES or not 1 <= sysid or sysid + vehicles - 1 > MAX_VEHICLES:
            raise ValueError(f"vehicles {vehicles} from sysid {sysid}: sysids must stay in 1..{MAX_VEHICLES}")
        self.sim = sim
        self.clock = clock                      # wall clock, s (monotonic): real time, streams, peers
        self.signing = signing
        self.log = log
        if identity not in ("px4", "generic"):
            raise ValueError(f"identity: must be 'px4' or 'generic', got {identity!r}")
        self.identity = identity
        px4 = identity == "px4"
        self.receiver = wire.Receiver(signing, autopilot=px4)
        self.counters = Counters()
        self.lockstep = sim.lockstep
        defaults = fleet_stream_defaults(sim, vehicles, px4)
        face = ((gains or load_control_gains(), autopilot or load_autopilot_settings()) if px4 else None)
        self.nodes = [VehicleNode(self, i, sysid + i, params, sim, defaults, autopilot=face) for i in range(vehicles)]
        self._by_sysid = {n.sysid: n for n in self.nodes}
        self._single = vehicles == 1
        self._dt_us = sim.physics.physics_dt_us
        self._pending: list = []                # lockstep commands of this datagram: (node, request, channel)
        self._stepping: set = set()             # their nodes
        self._run_target, self._run_target_nodes = None, None   # _run_nodes' last answer
        self._stopping = False
        self._closed = False

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20 if self._single else 1 << 23)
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

        now = self.clock()
        self.started_wall = now
        self.peers: dict[tuple, Peer] = {}
        for addr in outs:
            self.peers[addr] = self._new_peer(addr, now, permanent=True)
        self._last_advance = now
        self._next_timers = now
        self._next_house = now
        self._busy_s = 0.0
        self.load_permille = 0
        self._drop_window = (0, 0, now)        # (frames, dropped) at the start of the status window
        self.drop_rate = 0
        self._lag_reported = 0.0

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
        clock = self.clock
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

    def timers_due(self, when: float) -> None:
        """Look at the streams and parameter queues again no later than ``when``."""
        self._next_timers = min(self._next_timers, when)

    def close(self) -> str:
        """End the run: close each flight (reason 'shutdown'), announce, finish the recordings.

        Returns the one-line summary (also announced, shortened, by STATUSTEXT).
        """
        if self._closed:
            return ""
        self._closed = True
        c, rc = self.counters, self.receiver.counters
        for node in self.nodes:
            node.close()
            node.say(wire.Severity.NOTICE, f"sitl stopping: dropped {rc.dropped} rejected {c.rejected} "
                                           f"unsigned {c.unsigned_refused}")
        summary = self.summary()
        for node in self.nodes:
            if node.rec is not None:
                node.rec.close()
        self.sock.close()
        os.close(self._wake_r)
        os.close(self._wake_w)
        return summary

    def summary(self) -> str:
        c, rc = self.counters, self.receiver.counters
        wall = self.clock() - self.started_wall
        sim_s = max(n.vehicle.sim_time_us for n in self.nodes) / 1e6
        flights = sum(n.flights.number for n in self.nodes)
        fleet = "" if self._single else f"{len(self.nodes)} vehicles, "
        return (f"ran {wall:.1f} s wall, {fleet}{sim_s:.2f} s sim, {c.steps} lockstep steps, "
                f"{flights} flights; rx {rc.datagrams} datagrams {rc.frames} frames, dropped "
                f"{rc.dropped} (malformed {rc.malformed}, mavlink1 {rc.mavlink1}, unknown id {rc.unknown_id}, "
                f"bad signature {rc.bad_signature}); rejected {c.rejected}, unsigned refused "
                f"{c.unsigned_refused}, other target {c.other_target}, stale stamps {c.stale_stamps}, "
                f"while disarmed {c.disarmed_commands}; failsafes {c.failsafes}; peers joined "
                f"{c.peers_joined} dropped {c.peers_dropped} refused {c.peers_refused}; tx {c.tx_datagrams} "
                f"datagrams, {c.tx_errors} errors; lag {c.lag_s:.2f} s")

    # =========================================================================================
    # sending

    def _new_peer(self, addr, now: float, permanent: bool = False) -> Peer:
        peer = Peer(addr, now, permanent)
        peer.channels = [node.channel(peer, now) for node in self.nodes]
        return peer

    def send(self, peer: Peer, frames, node: VehicleNode) -> None:
        """Send ``node``'s frames to ``peer``: batched into few datagrams, or one datagram per frame."""
        datagrams = wire.batch(frames) if self.sim.batch_datagrams else frames
        rec = node.rec
        if rec is not None and not self._single and datagrams:      # a vehicle of many: its own frames
            rec.mavlink_out(node.vehicle.sim_time_us, self._for_record(b"".join(frames)), peer=peer.name)
            rec = None
        sendto, addr = self.sock.sendto, peer.addr
        for dg in datagrams:
            try:
                sendto(dg, addr)
            except OSError:                         # buffer full, unreachable: a lost datagram
                self.counters.tx_errors += 1
                continue
            self.counters.tx_datagrams += 1
            if rec is not None:
                rec.mavlink_out(node.vehicle.sim_time_us, self._for_record(dg), peer=peer.name)

    def _send_packed(self, peer: Peer, nodes: list, frames: list, limit: int = wire.MAX_DATAGRAM) -> None:
        """Several vehicles' replies to one peer (``frames[k]``: the bytes of ``nodes[k]``'s frames),
        packed into as few datagrams of at most ``limit`` bytes as they fit; each vehicle records its
        own frames."""
        for node, fs in zip(nodes, frames):
            if node.rec is not None:
                node.rec.mavlink_out(node.vehicle.sim_time_us, self._for_record(fs), peer=peer.name)
        sendto, addr, c = self.sock.sendto, peer.addr, self.counters
        for dg in wire.batch(frames, limit) if self.sim.batch_datagrams else frames:
            try:
                sendto(dg, addr)
            except OSError:
                c.tx_errors += 1
                continue
            c.tx_datagrams += 1

    def _for_record(self, data: bytes) -> bytes:
        return wire.strip_signatures(data) if self.signing else data

    # =========================================================================================
    # receiving

    def _on_datagram(self, data: bytes, addr) -> None:
        run = self.receiver.control_run(data) if self.lockstep and not self._single else None
        if run is not None and self._on_control_run(run, addr):
            return
        inbound = run.inbounds() if run is not None else self.receiver.receive(data)
        peer = self.peers.get(addr)
        self._record_in(data, addr, inbound, peer)
        if not inbound:
            return
        now = self.clock()
        if peer is None:
            if len(self.peers) >= self.sim.max_peers:
                self.counters.peers_refused += 1
                return
            peer = self.peers[addr] = self._new_peer(addr, now)
            self.counters.peers_joined += 1
            self._next_timers = now
            self.log(f"peer {peer.name} joined (sysid {inbound[0].sysid}, compid {inbound[0].compid})")
        peer.last_rx = now
        compid, signing, single = wire.MAV_COMP_ID_AUTOPILOT1, self.signing, self._single
        for ib in inbound:
            tgt = ib.target
            targets = self._targets(tgt)
            if not targets or (tgt is not None and tgt[1] not in (0, compid)):
                self.counters.other_target += 1
                continue
            req = ib.request
            setpoint = type(req) is wire.PositionTarget or type(req) is wire.AttitudeTarget
            is_control = type(req) is wire.Control or type(req) is wire.Rejected or setpoint
            if is_control and not single and tgt[0] == 0:
                self.counters.other_target += 1          # a control message must name one vehicle of many
                continue
            if signing is not None and ib.changes_state and not ib.signed:
                self._step_pending()
                for node in targets:
                    refuse_unsigned(node, ib, peer.channels[node.index])
                continue
            if setpoint:                                 # px4's standard setpoints (the generic receiver rejects them)
                node = targets[0]
                ib = on_setpoint(node, ib, peer.channels[node.index])
                if ib is None:
                    continue                             # flown (real time); lockstep: refused as a control message
            if is_control:
                node = targets[0]
                self._on_control(node, ib, peer.channels[node.index])
                continue
            self._step_pending()                         # what came before a command happens before it
            handler = HANDLERS[type(req)]
            for node in targets:
                handler(node, ib, peer.channels[node.index])
        self._step_pending()

    def _targets(self, tgt) -> tuple | list:
        """The vehicles a frame addressed to ``tgt`` (target system, component; None) is for: all of
        them for no target or target_system 0, else the one with that sysid (none if unknown)."""
        if tgt is None or tgt[0] == 0:
            return self.nodes
        node = self._by_sysid.get(tgt[0])
        return (node,) if node is not None else ()

    def _on_control_run(self, run: wire.ControlRun, addr) -> bool:
        """A known pilot's lockstep step of many vehicles (one command each, every one to be stepped):
        stepped at once, as :meth:`_on_control` would queue them. False, with nothing changed, if any
        command needs more than that (a stranger, an unknown or repeated vehicle, disarmed, a stale
        stamp, SIM_COEF_MODE 0): then the datagram goes frame by frame."""
        peer = self.peers.get(addr)
        if peer is None:
            return False
        nodes = self._run_nodes(run.target)
        if nodes is None:
            return False
        vehicles = [node.vehicle for node in nodes]
        if not (all([v.armed for v in vehicles]) and all([node.live.coefficient_mode for node in nodes])):
            return False
        if run.stamp_ms != [wire.time_boot_ms(v.sim_time_us) for v in vehicles]:
            return False                                 # a stale or early stamp
        self._record_in(run.data, addr, run, peer)
        peer.last_rx = self.clock()
        for node in nodes:
            node.controller = peer
            ap = node.ap
            if ap is not None and not ap.flies_coefficients:
                node.coefficients_applied()              # OFFBOARD under the coefficients, from any mode
        channels = peer.channels if nodes is self.nodes else [peer.channels[node.index] for node in nodes]
        self.counters.steps += len(nodes)
        self._step_many(nodes, channels, run.commands, peer, vehicles)
        return True

    def _run_nodes(self, target: list) -> list | None:
        """The vehicles of a control run's frames, in frame order (``self.nodes`` itself when they
        are all of them in order); None if one is unknown, not addressed to the autopilot component
        or named twice. The last answer is kept: a pilot names the same vehicles every step."""
        if target == self._run_target:
            return self._run_target_nodes
        by_sysid, compid, nodes = self._by_sysid, wire.MAV_COMP_ID_AUTOPILOT1, []
        for sysid, comp in target:
            node = by_sysid.get(sysid)
            if node is None or comp not in (0, compid):
                return None
            nodes.append(node)
        if len(set(map(id, nodes))) != len(nodes):
            return None
        if nodes == self.nodes:
            nodes = self.nodes
        self._run_target, self._run_target_nodes = list(target), nodes
        return nodes

    def _record_in(self, data: bytes, addr, inbound, peer: Peer | None) -> None:
        """/mavlink/in: per peer; datagrams of strangers (garbage, refused) on one anonymous channel.
        With many vehicles each records the frames addressed to it (and those to every vehicle)."""
        first = self.nodes[0]
        name = peer.name if peer is not None else (f"{addr[0]}:{addr[1]}" if inbound
                                                   and len(self.peers) < self.sim.max_peers else None)
        if self._single or not inbound:
            if first.rec is not None:
                first.rec.mavlink_in(first.vehicle.sim_time_us, self._for_record(data), peer=name)
            return
        parts: dict[int, list] = {}
        if isinstance(inbound, wire.ControlRun):            # one frame to each vehicle
            for k, (sysid, _) in enumerate(inbound.target):
                if self._by_sysid[sysid].rec is not None:
                    parts[self._by_sysid[sysid].index] = [inbound.frame(k)]
            inbound = ()
        for ib in inbound:
            for node in self._targets(ib.target):
                if node.rec is not None:
                    parts.setdefault(node.index, []).append(ib.frame)
        for i, frames in parts.items():
            node = self.nodes[i]
            node.rec.mavlink_in(node.vehicle.sim_time_us, self._for_record(b"".join(frames)), peer=name)

    # -- control -------------------------------------------------------------------------------

    def _on_control(self, node: VehicleNode, ib: wire.Inbound, ch: Channel) -> None:
        req, v = ib.request, node.vehicle
        why = None
        if type(req) is wire.Rejected:
            self.counters.rejected += 1
            why, key = f"command rejected: {req.field} {req.reason}", "rejected:" + req.field
        elif not node.live.coefficient_mode and req.carrier == wire.CARRIER_ATTITUDE_TARGET:
            self.counters.rejected += 1
            why, key = "SET_ATTITUDE_TARGET refused: SIM_COEF_MODE is 0", "coef_mode"
        elif not v.armed:
            self.counters.disarmed_commands += 1
            why = "command ignored: crashed, reset first" if v.crashed else "command ignored: disarmed"
            key = "disarmed"
        if why is not None:
            node.say(wire.Severity.WARNING, why, key=key)
            if self.lockstep:
                if node in self._stepping:               # its state after the command queued before
                    self._step_pending()
                node.send(ch, node.state_frames(ch.enc))
            return
        node.controller = ch.peer
        ap = node.ap
        if ap is not None and (not self.lockstep or not ap.flies_coefficients):
            node.coefficients_applied()                  # OFFBOARD under the coefficients, from any mode
        if self.lockstep:
            if node in self._stepping:                   # a second command of this vehicle: the first one steps first
                self._step_pending()
            if req.stamp_ms != wire.time_boot_ms(v.sim_time_us):
                self.counters.stale_stamps += 1          # duplicate or stale: no step, state again
                node.send(ch, node.state_frames(ch.enc))
                return
            self._pending.append((node, req, ch))
            self._stepping.add(node)
            return
        v.set_command(req.c_T, req.c_My, req.c_Mx)
        node.changed()
        node.last_cmd_us = v.sim_time_us
        node.exit_failsafe("control resumed")

    def _step_pending(self) -> None:
        """Step the lockstep commands gathered so far, together; reply, then the bookkeeping."""
        pending = self._pending
        if not pending:
            return
        self._pending = []
        self._stepping.clear()
        self.counters.steps += len(pending)
        if len(pending) == 1:
            node, req, ch = pending[0]
            v = node.vehicle
            v.set_command(req.c_T, req.c_My, req.c_Mx)
            v.step_control()
            node.changed()
            # The reply first: the bookkeeping and recording below overlap with the pilot's turn.
            node.send(ch, node.state_frames(ch.enc))
            node.control_period_done()
            if v.crashed:
                node.check_crash()
            return
        nodes = [node for node, _, _ in pending]
        if len(pending) >= BATCH_MIN and self.signing is None:    # arrays pay from here (docs/benchmarks.md)
            self._step_many(nodes, [ch for _, _, ch in pending],
                            [(req.c_T, req.c_My, req.c_Mx) for _, req, _ in pending])
            return
        for node, req, _ in pending:
            node.vehicle.set_command(req.c_T, req.c_My, req.c_Mx)
        step_control_batch([node.vehicle for node in nodes])
        for node in nodes:
            node.changed()
        channels = [ch for _, _, ch in pending]
        self._reply(nodes, channels, [b"".join(node.state_frames(ch.enc)) for node, ch in zip(nodes, channels)])
        VehicleNode.control_periods_done(nodes)

    def _step_many(self, nodes: list, channels: list, commands, peer: Peer | None = None,
                   vehicles: list | None = None) -> None:
        """One lockstep step of many vehicles on arrays: their commands (n x 3 c_T, c_My, c_Mx) mixed,
        their physics stepped and their replies framed together (sitl/vehicle.py, sitl/wire/encoder.py:
        each vehicle's bits and bytes as its own step's); sent packed to each peer (``peer``: all of
        them go to that one), then the bookkeeping."""
        vehicles = vehicles or [node.vehicle for node in nodes]
        stepped = step_control_batch(vehicles, wrench=set_command_batch(vehicles, commands))
        frames = wire.Encoder.state_frames_many([ch.enc for ch in channels], state_columns(vehicles, stepped))
        for node in nodes:
            node.changed()
        self._reply(nodes, channels, frames, peer)
        VehicleNode.control_periods_done(nodes, stepped)

    def _reply(self, nodes: list, channels: list, frames: list, peer: Peer | None = None) -> None:
        """Each vehicle's reply bytes (``frames[k]`` of ``nodes[k]``) to its channel's peer, packed per
        peer (``peer``: all of them go to that one, the sender of a control run: in datagrams as large
        as its ``run_datagram``)."""
        if peer is not None:
            self._send_packed(peer, nodes, frames, peer.run_datagram)
            return
        replies: dict[Peer, tuple] = {}
        for node, ch, fs in zip(nodes, channels, frames):
            nodes_of, frames_of = replies.setdefault(ch.peer, ([], []))
            nodes_of.append(node)
            frames_of.append(fs)
        for p, (nodes_of, frames_of) in replies.items():
            self._send_packed(p, nodes_of, frames_of)

    # =========================================================================================
    # clock

    def _advance_real_time(self, now: float) -> None:
        """Step each vehicle's physics to wall clock × its speed-up.

        At most STEP_SLICE_S of wall clock is spent per call, so datagrams and streams are never
        starved; sim time the CPU cannot deliver (owed beyond MAX_LAG_S) is given up and counted.
        """
        elapsed = now - self._last_advance
        self._last_advance = now
        dt = self._dt_us
        deadline = now + STEP_SLICE_S
        lag = 0.0
        for node in self.nodes:
            speed = node.live.speedup
            node.budget_us += elapsed * speed * 1e6
            n = 0
            while node.budget_us >= dt:
                node.budget_us -= dt
                node.step_real_time()
                n += 1
                if n % 64 == 0 and self.clock() > deadline:
                    break
            cap = MAX_LAG_S * speed * 1e6
            if node.budget_us > cap:
                lag = max(lag, (node.budget_us - cap) / 1e6)
                node.budget_us = cap
        self.counters.lag_s += lag

    # =========================================================================================
    # timers: streams, parameter pacing, housekeeping

    def _timers(self, now: float) -> None:
        if now >= self._next_house:
            self._housekeeping(now)
        nxt = self._next_house
        nodes = self.nodes
        for peer in self.peers.values():
            for node, ch in zip(nodes, peer.channels):
                streams = ch.streams
                if now >= streams.next_due:
                    names = streams.due(now)
                    if names:
                        t_us, s, enc = node.vehicle.sim_time_us, node.state(), ch.enc
                        node.send(ch, [STREAM_FRAMES[n](node, enc, t_us, s) for n in names])
                if ch.param_queue and now >= ch.next_param:
                    self._send_params(node, ch)
                    ch.next_param = now + PARAM_TICK_S
                nxt = min(nxt, streams.next_due, ch.next_param if ch.param_queue else nxt)
        self._next_timers = nxt

    def _send_params(self, node: VehicleNode, ch: Channel) -> None:
        n, frames = len(node.parameters), []
        for _ in range(min(PARAMS_PER_TICK, len(ch.param_queue))):
            i = ch.param_queue.popleft()
            name, value = node.parameters.at(i)
            frames.append(ch.enc.param_value(name, value, i, n))
        node.send(ch, frames)

    def _housekeeping(self, now: float) -> None:
        self._next_house = now + HOUSEKEEPING_S
        timeout = self.sim.peer_timeout_s
        for addr in [a for a, p in self.peers.items() if not p.permanent and now - p.last_rx > timeout]:
            peer = self.peers.pop(addr)
            self.counters.peers_dropped += 1
            for node in self.nodes:
                if node.controller is peer:
                    node.controller = None
            self.log(f"peer {peer.name} dropped (silent for more than {timeout:g} s)")
        frames0, dropped0, t0 = self._drop_window
        if now - t0 >= 1.0:                     # load and drop rate over the last second
            rc = self.receiver.counters
            d_frames, d_dropped = rc.frames - frames0, rc.dropped - dropped0
            total = d_frames + d_dropped
            self.drop_rate = int(10000 * d_dropped / total) if total else 0
            self.load_permille = int(1000 * self._busy_s / (now - t0))
            self._busy_s = 0.0
            self._drop_window = (rc.frames, rc.dropped, now)
        if self.counters.lag_s - self._lag_reported >= 1.0:
            self._lag_reported = self.counters.lag_s
            speedups = sorted({f"{n.live.speedup:g}" for n in self.nodes})
            self.log(f"real time: the physics cannot keep up with speed-up {', '.join(speedups)}; "
                     f"sim time is {self.counters.lag_s:.1f} s behind")
        for node in self.nodes:
            if node.rec is not None:
                node.rec.poll()
            if node.store is not None:
                mission_tick(node, now)
