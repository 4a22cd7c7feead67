"""The pilot's MAVLink link to the vehicle: a lean lockstep client over one UDP socket.

Speaks to ``sitl-run`` (DESIGN §3) at ``127.0.0.1:PORT`` or ``HOST:PORT``; every MAVLink field
is encoded and decoded by ``sitl.wire``. This is the training hot path, so :meth:`Link.step` does
the least it can: one datagram out, read datagrams until the reply stamped with the new sim time
is complete, nothing else.

Lockstep protocol (DESIGN §3 "Clock"): a command stamped with the current sim time
(``time_boot_ms`` of the last state) advances exactly one control period and the vehicle answers
with LOCAL_POSITION_NED + ATTITUDE stamped with the new time; a command with any other stamp
does not step and the current state comes back. Streams sent meanwhile (stamped with the old
time, the paused state) are skipped.

Robustness (why each rule is safe):

* a lost command or reply: the same command, with the SAME stamp, is sent again after
  ``reply_timeout_s``. If the vehicle had stepped, the retry is stale for it and it only sends
  the current state again, so a retry never double-steps;
* a vehicle that stops answering (all retries used): :class:`LinkLost` with a clear message;
  :meth:`Link.reconnect` then waits for the vehicle's heartbeat again (bounded);
* a vehicle restarted under us (its sim time went back, its boot id changed, or it came back
  disarmed at home): :class:`VehicleRestarted`, so training discards the episode and goes on.
"""
from __future__ import annotations

import math
import socket
import sys
import time
from dataclasses import dataclass
from typing import NamedTuple

from agent.errors import CommandDenied, LinkError, LinkLost, VehicleDisarmed, VehicleRestarted  # noqa: F401 (the link's API)
from sitl import wire
from sitl.frames import Euler
from sitl.launch import parse_address

GCS_SYSID = 255                 # our own MAVLink identity (the usual ground-station system id)
GCS_COMPID = 191                # MAV_COMP_ID_ONBOARD_COMPUTER: a companion pilot, not a person

# Parameters the pilot reads over the link (docs/architecture.md "MAVLink parameters").
VEHICLE_PARAMS = ("VEH_MASS", "VEH_G", "VEH_ARM_L", "VEH_IXX", "VEH_IYY", "VEH_IZZ", "VEH_T_MIN",
                  "VEH_T_MAX", "VEH_MX_MAX", "VEH_MY_MAX", "VEH_VX_MAX", "VEH_VY_MAX", "VEH_VZ_MAX")
SIM_PARAMS = ("SIM_CTRL_MS", "SIM_LOCKSTEP", "SIM_COEF_MODE")

_ID_HEARTBEAT = wire.message_id("HEARTBEAT")
_ID_LOCAL_POSITION = wire.message_id("LOCAL_POSITION_NED")
_ID_ATTITUDE = wire.message_id("ATTITUDE")
_ID_COMMAND_ACK = wire.message_id("COMMAND_ACK")
_ID_PARAM_VALUE = wire.message_id("PARAM_VALUE")
_ID_STATUSTEXT = wire.message_id("STATUSTEXT")
_NOTED = frozenset((_ID_HEARTBEAT, _ID_STATUSTEXT))   # what Link._note reads besides the state, in a step's replies


@dataclass(frozen=True)
class VehicleInfo:
    """What the pilot knows of the vehicle, read over the link as MAVLink parameters (SI units).

    The one description of the vehicle on the pilot's side (the env, the PD pilot, T_min).
    ``k`` is the thrust-to-weight ratio T_max/(m g) the time-optimal bound uses (agent/tmin.py).
    """
    mass_kg: float                 # VEH_MASS
    g_mps2: float                  # VEH_G
    T_min_N: float                 # VEH_T_MIN, thrust at c_T = −1 (eq 3.34)
    T_max_N: float                 # VEH_T_MAX, thrust at c_T = +1
    Mx_max_Nm: float               # VEH_MX_MAX, rolling moment at c_Mx = ±1 (eq 3.35)
    My_max_Nm: float               # VEH_MY_MAX, pitching moment at c_My = ±1 (eq 3.36)
    Ixx_kgm2: float                # VEH_IXX
    Iyy_kgm2: float                # VEH_IYY
    Izz_kgm2: float = math.nan     # VEH_IZZ
    arm_length_m: float = math.nan  # VEH_ARM_L
    v_max_x_mps: float = math.inf  # VEH_VX_MAX, speed limits (none if not read)
    v_max_y_mps: float = math.inf  # VEH_VY_MAX
    v_max_z_mps: float = math.inf  # VEH_VZ_MAX
    control_period_s: float = math.nan   # SIM_CTRL_MS / 1000
    lockstep: bool = False         # SIM_LOCKSTEP
    sysid: int = 1                 # the vehicle's MAVLink identity
    compid: int = wire.MAV_COMP_ID_AUTOPILOT1

    REQUIRED = {"mass_kg": "VEH_MASS", "g_mps2": "VEH_G", "T_min_N": "VEH_T_MIN", "T_max_N": "VEH_T_MAX",
                "Mx_max_Nm": "VEH_MX_MAX", "My_max_Nm": "VEH_MY_MAX", "Ixx_kgm2": "VEH_IXX", "Iyy_kgm2": "VEH_IYY"}
    OPTIONAL = {"Izz_kgm2": "VEH_IZZ", "arm_length_m": "VEH_ARM_L", "v_max_x_mps": "VEH_VX_MAX",
                "v_max_y_mps": "VEH_VY_MAX", "v_max_z_mps": "VEH_VZ_MAX"}

    @classmethod
    def from_params(cls, params: dict, sysid: int = 1, compid: int = wire.MAV_COMP_ID_AUTOPILOT1) -> "VehicleInfo":
        """From MAVLink parameter values by name (``{"VEH_MASS": 1.5, ...}``); KeyError names a missing one."""
        values = {}
        for field_name, name in cls.REQUIRED.items():
            if name not in params:
                raise KeyError(f"vehicle parameter {name} not received")
            values[field_name] = float(params[name])
        values.update({f: float(params[n]) for f, n in cls.OPTIONAL.items() if n in params})
        if "SIM_CTRL_MS" in params:
            values["control_period_s"] = params["SIM_CTRL_MS"] / 1000.0
        return cls(**values, lockstep=params.get("SIM_LOCKSTEP") == 1.0, sysid=sysid, compid=compid)

    @property
    def k(self) -> float:
        return self.T_max_N / (self.mass_kg * self.g_mps2)

    thrust_to_weight = k

    @property
    def v_max_mps(self) -> tuple[float, float, float]:
        """(VEH_VX_MAX, VEH_VY_MAX, VEH_VZ_MAX), m/s."""
        return (self.v_max_x_mps, self.v_max_y_mps, self.v_max_z_mps)


class State(NamedTuple):
    """One lockstep state of the vehicle: NED position (m) and velocity (m/s), Euler angles θ
    pitch, φ roll, ψ yaw (rad), body rates P, Q, R (rad/s), sim time; field names as
    ``sitl.vehicle.VehicleState``."""
    t_ms: int
    x: float
    y: float
    z: float
    x_dot: float
    y_dot: float
    z_dot: float
    theta: float
    phi: float
    psi: float
    P: float
    Q: float
    R: float

    @property
    def t_s(self) -> float:
        return self.t_ms / 1000.0

    @property
    def position(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.z)

    @property
    def velocity(self) -> tuple[float, float, float]:
        return (self.x_dot, self.y_dot, self.z_dot)

    @property
    def euler(self) -> Euler:
        """The attitude as the one Euler named tuple of every package (roll φ, pitch θ, yaw ψ)."""
        return Euler(phi=self.phi, theta=self.theta, psi=self.psi)


class Link:
    """Lockstep MAVLink client of one vehicle.

    ``reply_timeout_s``: wait for one reply before sending the request again; ``retries``: how
    many times; ``connect_timeout_s``: wait for the first heartbeat. ``log`` receives one-line
    messages for the user (default: stderr).
    """

    def __init__(self, address: str | int, reply_timeout_s: float = 0.25, retries: int = 8,
                 connect_timeout_s: float = 10.0, log=None):
        self.host, self.port = parse_address(address)
        self.address = f"{self.host}:{self.port}"
        self.reply_timeout_s = reply_timeout_s
        self.retries = retries
        self.connect_timeout_s = connect_timeout_s
        self._log = log or (lambda text: print(f"agent: {text}", file=sys.stderr, flush=True))
        self._mav = wire.mavlink2.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self._mav.robust_parsing = True
        self._sock: socket.socket | None = None
        self._backlog: list = []                 # messages after the one _wait_for returned, same datagram
        self.info: VehicleInfo | None = None
        self.params: dict[str, float] = {}       # the parameter values read at connect, by name
        self.target = (1, wire.MAV_COMP_ID_AUTOPILOT1)
        self.state: State | None = None          # the last lockstep state
        self.armed: bool | None = None           # from the last HEARTBEAT
        self.system_status: int | None = None
        self.flight: int | None = None           # number of the current flight (flight-start announcement)
        self.flight_end: wire.FlightEvent | None = None   # its end announcement (crash, disarm, ...)
        self.statustexts: list[str] = []         # recent STATUSTEXT texts (bounded)
        self.retried = 0                         # commands sent again after a timeout (counter)
        self._pending: _PendingStep | None = None   # the step in flight (send_step .. poll_step)

    # -- connection ----------------------------------------------------------------------------
    def connect(self) -> VehicleInfo:
        """Open the socket, find the vehicle by its heartbeat, read its parameters; bounded."""
        self.close()
        infos = socket.getaddrinfo(self.host, self.port, type=socket.SOCK_DGRAM)
        family, _, _, _, sockaddr = infos[0]
        sock = socket.socket(family, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        sock.connect(sockaddr)            # one peer: the kernel filters, ICMP errors surface
        self._sock = sock
        deadline = time.monotonic() + self.connect_timeout_s
        heartbeat = None
        while heartbeat is None:
            if time.monotonic() >= deadline:
                raise LinkLost(f"no heartbeat from a vehicle at {self.address} within "
                               f"{self.connect_timeout_s:g} s (is `sitl-run --lockstep --port {self.port}` running?)")
            self._send_heartbeat()
            heartbeat = self._wait_for(lambda m: m.get_msgId() == _ID_HEARTBEAT and m.get_srcComponent() ==
                                       wire.MAV_COMP_ID_AUTOPILOT1, min(0.5, deadline - time.monotonic()))
        self.target = (heartbeat.get_srcSystem(), heartbeat.get_srcComponent())
        self.params = values = self.read_params(VEHICLE_PARAMS + SIM_PARAMS)
        if values["SIM_COEF_MODE"] != 1.0:
            raise LinkError(f"vehicle at {self.address} does not interpret commands as coefficients "
                            f"(SIM_COEF_MODE = {values['SIM_COEF_MODE']:g}); set it to 1")
        self.info = VehicleInfo.from_params(values, sysid=self.target[0], compid=self.target[1])
        return self.info

    def reconnect(self, wait_s: float = 60.0) -> VehicleInfo:
        """After :class:`LinkLost`: wait (bounded by ``wait_s``) for the vehicle to answer again."""
        self._log(f"vehicle at {self.address} is not answering; waiting up to {wait_s:g} s for it ...")
        deadline = time.monotonic() + wait_s
        while True:
            try:
                saved, self.connect_timeout_s = self.connect_timeout_s, max(0.5, min(5.0, deadline - time.monotonic()))
                try:
                    info = self.connect()
                finally:
                    self.connect_timeout_s = saved
                self._log(f"vehicle at {self.address} is back (sysid {info.sysid})")
                self.state = None                # the next reset tells where it is
                return info
            except LinkLost:
                if time.monotonic() >= deadline:
                    raise LinkLost(f"vehicle at {self.address} did not come back within {wait_s:g} s") from None

    def close(self) -> None:
        self._backlog = []
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> "Link":
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def read_params(self, names) -> dict[str, float]:
        """PARAM_REQUEST_READ each name (all at once, missing ones again), bounded by the retries."""
        values: dict[str, float] = {}
        for _ in range(self.retries + 1):
            missing = [n for n in names if n not in values]
            if not missing:
                break
            for n in missing:
                self._send(wire.encode_param_read(self._mav, n, self.target))
            deadline = time.monotonic() + self.reply_timeout_s * 2
            while any(n not in values for n in missing) and time.monotonic() < deadline:
                m = self._wait_for(lambda m: m.get_msgId() == _ID_PARAM_VALUE, deadline - time.monotonic())
                if m is not None:
                    p = wire.decode_param_value(m)
                    values[p.name] = p.value
        missing = [n for n in names if n not in values]
        if missing:
            raise LinkLost(f"vehicle at {self.address} did not answer parameter reads: {', '.join(missing)}")
        return values

    # -- episode control -----------------------------------------------------------------------
    def reset(self, start_ned, yaw: float, target_ned=None) -> State:
        """MAV_CMD_USER_1: teleport to ``start_ned`` (m, NED) with ``yaw`` (rad), armed, at rest.

        Waits for COMMAND_ACK ACCEPTED, then the new state; CommandDenied if refused.
        """
        previous = self.state
        start = tuple(start_ned)
        target = None if target_ned is None else tuple(target_ned)
        state = self._command_then_state(lambda: wire.encode_reset(self._mav, start, yaw, target, self.target),
                                         wire.MAV_CMD_RESET, f"the reset to {start}")
        if previous is not None and state.t_ms < previous.t_ms:
            self.state = None                    # the next reset starts afresh on the new vehicle
            raise VehicleRestarted(f"vehicle at {self.address} restarted: its sim time went back "
                                   f"from {previous.t_ms} ms to {state.t_ms} ms")
        self.flight_end = None
        self.state = state
        return state

    def reset_motion(self, vel_ned, phi: float, theta: float, P: float, Q: float) -> State:
        """MAV_CMD_USER_2, after :meth:`reset` and before the first :meth:`step`: start the flight in
        motion with NED velocity ``vel_ned`` (m/s), roll ``phi`` and pitch ``theta`` (rad) and body
        rates ``P``, ``Q`` (rad/s, FRD); yaw and R stay as the reset set them (DESIGN "Reset in motion").

        Waits for COMMAND_ACK ACCEPTED, then the state at the same sim time showing the motion;
        CommandDenied if refused (a step already ran, or a value out of range). Sending it again
        after a lost answer is safe: the same motion is set again.
        """
        vel = tuple(vel_ned)
        self.state = self._command_then_state(
            lambda: wire.encode_reset_motion(self._mav, vel, phi, theta, P, Q, self.target), wire.MAV_CMD_RESET_MOTION,
            f"the reset motion (velocity {vel}, roll {phi:g}, pitch {theta:g}, rates {P:g}, {Q:g})")
        return self.state

    def _command_then_state(self, encode, command: int, what: str) -> State:
        """Send a state-setting COMMAND_LONG until its ACK comes (bounded by the retries); then the
        state that follows it (same datagram: the new state at once, any stamp). CommandDenied if it
        is refused, LinkLost if the vehicle does not answer."""
        for _ in range(self.retries + 1):
            self._send(encode())
            ack = self._wait_for(lambda m: m.get_msgId() == _ID_COMMAND_ACK and m.command == command,
                                 self.reply_timeout_s)
            if ack is None:
                continue
            result = wire.decode_command_ack(ack).result
            if result != wire.Result.ACCEPTED:
                name = result.name if isinstance(result, wire.Result) else str(result)
                raise CommandDenied(f"vehicle refused {what}: {name}"
                                    + (f" ({self.statustexts[-1]})" if self.statustexts else ""))
            state = self._await_state(-1, self.reply_timeout_s)
            if state is not None:
                return state
        raise LinkLost(f"vehicle at {self.address} did not answer {what} "
                       f"({self.retries + 1} tries, {self.reply_timeout_s:g} s each)")

    def step(self, c_T: float, c_My: float, c_Mx: float) -> State:
        """Send the coefficients (each in [-1, 1]) stamped with the current sim time; return the
        state one control period later. Retries with the same stamp; never double-steps."""
        self.send_step(c_T, c_My, c_Mx)
        while True:
            state = self.poll_step(self.reply_timeout_s)
            if state is not None:
                return state

    # -- the step in two halves (agent/fleet.py flies N vehicles at once with them) ---------------
    def send_step(self, c_T: float, c_My: float, c_Mx: float) -> None:
        """The first half of :meth:`step`: send the command; :meth:`poll_step` then gets the reply."""
        stamp = self.state.t_ms
        data = wire.encode_coefficients(self._mav, stamp, c_T, c_My, c_Mx, self.target)
        self._pending = _PendingStep(stamp, data, time.monotonic() + self.reply_timeout_s)
        self._send(data)

    def poll_step(self, timeout_s: float = 0.0) -> State | None:
        """The second half of :meth:`step`: the new state if its reply is complete, else None; waits
        at most ``timeout_s`` for a datagram (0: does not wait). Once ``reply_timeout_s`` has passed
        the same command (same stamp) is sent again; after ``retries`` of them :class:`LinkLost`
        (:class:`VehicleDisarmed` if the vehicle said it disarmed)."""
        p = self._pending
        wait = max(0.0, min(timeout_s, p.deadline - time.monotonic()))
        for _ in range(64):                       # bounded: a burst of datagrams, then the clock
            msgs = self._recv(wait, state=True)
            if msgs is None:
                break
            wait = 0.0
            state = p.feed(self, msgs)
            if state is not None:
                self.state, self._pending = state, None
                return state
        if time.monotonic() < p.deadline:
            return None
        if self.armed is False and self.flight_end is not None:
            # disarmed (crash or disarm): the vehicle answers with the unchanged state; say so
            raise VehicleDisarmed(f"vehicle at {self.address} is disarmed ({self.flight_end.reason}); reset it first")
        if p.attempts >= self.retries:
            raise LinkLost(f"vehicle at {self.address} stopped answering lockstep commands "
                           f"({self.retries + 1} tries, {self.reply_timeout_s:g} s each)")
        p.attempts += 1
        self.retried += 1
        p.deadline = time.monotonic() + self.reply_timeout_s
        self._send(p.data)
        return None

    @property
    def step_deadline(self) -> float:
        """time.monotonic() at which the pending step's command is due to be sent again."""
        return self._pending.deadline

    def fileno(self) -> int:
        """The socket's descriptor (for select)."""
        return self._sock.fileno()

    # -- receive -------------------------------------------------------------------------------
    def _send(self, data: bytes) -> None:
        try:
            self._sock.send(data)
        except OSError:          # ECONNREFUSED from an earlier ICMP: nobody listens (yet); retry covers it
            pass

    def _send_heartbeat(self) -> None:
        # A companion computer's heartbeat makes us a peer of the vehicle (DESIGN §3 "serves every peer").
        self._send(wire.encode_heartbeat(self._mav, "companion"))

    def _recv(self, timeout_s: float, state: bool = False):
        """Messages of one datagram (possibly none); None on timeout. ``state``: the lockstep reply's
        LOCAL_POSITION_NED and ATTITUDE come as wire.LocalPosition / wire.Attitude (wire.parse_reply),
        and of the other frames only those :meth:`_note` reads are decoded."""
        if self._backlog:
            msgs, self._backlog = self._backlog, []
            return msgs
        sock = self._sock
        sock.settimeout(timeout_s if timeout_s > 0 else 0.0)      # 0: non-blocking
        try:
            data = sock.recv(65535)
        except (socket.timeout, BlockingIOError):
            return None
        except ConnectionRefusedError:   # ICMP port unreachable: the vehicle is gone for now
            if timeout_s > 0:
                time.sleep(min(timeout_s, 0.05))
            return []
        return wire.parse_reply(self._mav, data, _NOTED) if state else wire.parse_datagram(self._mav, data)

    def _note(self, m) -> None:
        """Book-keeping for messages that are not what we wait for (heartbeat, STATUSTEXT)."""
        mid = m.get_msgId()
        if mid == _ID_HEARTBEAT and m.get_srcComponent() == wire.MAV_COMP_ID_AUTOPILOT1:
            status = wire.decode_heartbeat(m)
            self.armed, self.system_status = status.armed, status.system_status
        elif mid == _ID_STATUSTEXT:
            text = wire.decode_statustext(m)
            self.statustexts = self.statustexts[-19:] + [text]
            ev = wire.parse_flight_event(text)
            if ev is None:
                return
            if ev.kind == "start":
                self.flight, self.flight_end = ev.flight, None
            elif self.flight is None or ev.flight == self.flight:
                self.flight_end = ev

    def _wait_for(self, predicate, timeout_s: float):
        """The first message matching ``predicate`` within ``timeout_s``, or None."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            msgs = self._recv(remaining)
            if msgs is None:
                return None
            for i, m in enumerate(msgs):
                if m.get_msgId() < 0:               # BAD_DATA
                    continue
                self._note(m)
                if predicate(m):
                    self._backlog = msgs[i + 1:]    # e.g. the state batched after a reset's ACK
                    return m

    def _await_state(self, stamp: int, timeout_s: float) -> State | None:
        """The state stamped later than ``stamp`` (ms) (:class:`_PendingStep`); None on timeout."""
        deadline = time.monotonic() + timeout_s
        reply = _PendingStep(stamp, b"", deadline)
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            msgs = self._recv(remaining, state=True)
            if msgs is None:
                return None
            state = reply.feed(self, msgs)
            if state is not None:
                return state


class _PendingStep:
    """A lockstep request in flight: its stamp, its datagram (sent again on timeout), when that is
    due, and the reply assembled so far: LOCAL_POSITION_NED and ATTITUDE stamped later than it."""
    __slots__ = ("stamp", "data", "deadline", "attempts", "pos", "att")

    def __init__(self, stamp: int, data: bytes, deadline: float):
        self.stamp, self.data, self.deadline, self.attempts = stamp, data, deadline, 0
        self.pos = self.att = None

    def feed(self, link: Link, msgs) -> State | None:
        """Take one datagram's messages; the state once both halves of the same stamp are in.
        VehicleRestarted if the vehicle's time went back."""
        stamp = self.stamp
        for m in msgs:
            kind = type(m)
            if kind is wire.LocalPosition or kind is wire.Attitude:   # wire.parse_reply's fast path
                mid = _ID_LOCAL_POSITION if kind is wire.LocalPosition else _ID_ATTITUDE
            else:
                mid = m.get_msgId()
            if mid == _ID_LOCAL_POSITION:
                p = m if kind is wire.LocalPosition else wire.decode_local_position(m)
                if p.t_ms > stamp:
                    self.pos = p
                elif p.t_ms < stamp:
                    link.state = None
                    raise VehicleRestarted(f"vehicle at {link.address} restarted: its sim time went back "
                                           f"from {stamp} ms to {p.t_ms} ms")
            elif mid == _ID_ATTITUDE:
                a = m if kind is wire.Attitude else wire.decode_attitude(m)
                if a.t_ms > stamp:
                    self.att = a
            elif mid >= 0:
                link._note(m)
            pos, att = self.pos, self.att
            if pos is not None and att is not None and pos.t_ms == att.t_ms:
                return State(pos.t_ms, pos.x, pos.y, pos.z, pos.x_dot, pos.y_dot, pos.z_dot,
                             att.theta, att.phi, att.psi, att.P, att.Q, att.R)
        return None
