"""The pilot's MAVLink link to the vehicles: a lean lockstep client over UDP sockets.

Speaks to ``sitl-run`` (DESIGN §3) at ``127.0.0.1:PORT`` or ``HOST:PORT``; every MAVLink field
is encoded and decoded by ``sitl.wire``. The pieces:

* :class:`UdpPort`: one socket to one port. The vehicles there are told apart by the source
  system id of what they send: one ``sitl-run`` (one vehicle), or the N systems of one
  ``sitl-run --vehicles N`` (DESIGN §3 "Many vehicles in one process");
* :class:`Link`: one vehicle (one sysid on a port): its parameters, resets, lockstep state;
* :class:`agent.vehicles.links.Links` (its own module): N vehicles stepped together, on one port or many,
  found by their HEARTBEATs.

Lockstep protocol (DESIGN §3 "Clock"), per vehicle: a command stamped with its current sim time
(``time_boot_ms`` of its last state) advances exactly one control period and the vehicle answers
with LOCAL_POSITION_NED + ATTITUDE stamped with the new time; a command with any other stamp
does not step and the current state comes back. Streams sent meanwhile (stamped with the old
time, the paused state) are skipped.

Robustness (why each rule is safe), per vehicle:

* a lost command or reply: the same command, with the SAME stamp, is sent again after
  ``reply_timeout_s``. If the vehicle had stepped, the retry is stale for it and it only sends
  the current state again, so a retry never double-steps;
* a vehicle that stops answering (all retries used): :class:`LinkLost` with a clear message;
  :meth:`Link.reconnect` then waits for the vehicle's heartbeat again (bounded);
* a vehicle restarted under us (its sim time went back, its boot id changed, or it came back
  disarmed at home): :class:`VehicleRestarted`, so training discards the episode and goes on.

Over 500 lines on purpose: the port and the vehicle's lockstep state machine (reset, motion,
parameters, the step in flight, restarts) are read together; the stepping of many is agent/vehicles/links.py.
"""
from __future__ import annotations

import collections
import math
import select
import socket
import sys
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

from agent.vehicles.errors import CommandDenied, LinkError, LinkLost, VehicleDisarmed, VehicleRestarted  # noqa: F401 (the link's API)
from sitl import wire
from sitl.frames import Euler
from sitl.launch import parse_address

if TYPE_CHECKING:
    from agent.vehicles.links import Links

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
# the frames decoded besides the lockstep state (wire.parse_replies' keep): the streams a pilot
# does not read (GLOBAL_POSITION_INT, SYS_STATUS, ...) are skipped undecoded
_KEEP = frozenset((_ID_HEARTBEAT, _ID_STATUSTEXT, _ID_COMMAND_ACK, _ID_PARAM_VALUE))
INSTANCE_PORT_STEP = 10         # sitl-run --instance i binds PORT + 10·i (sitl/cli.py)
COMMAND_DATAGRAM_BYTES = 65000  # commands of a round to one port: one datagram (~1270 of them) below UDP's 65507
INBOX = 256                     # messages a vehicle keeps for its waits (acks, parameters, a reset's state)


@dataclass(frozen=True)
class VehicleInfo:
    """What the pilot knows of the vehicle, read over the link as MAVLink parameters (SI units).

    The one description of the vehicle on the pilot's side (the env, the PD pilot, T_min).
    ``k`` is the thrust-to-weight ratio T_max/(m g) the time-optimal bound uses (agent/mdp/tmin.py).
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


class UdpPort:
    """One UDP socket to one address; what comes in is handed to the :class:`Link` of its source
    sysid (the vehicles there are told apart by it). One MAVLink identity (GCS_SYSID/GCS_COMPID,
    one sequence counter) for everything sent on it."""

    def __init__(self, address: str | int):
        self.host, self.port = parse_address(address)
        self.address = f"{self.host}:{self.port}"
        self.mav = wire.mavlink2.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.mav.robust_parsing = True
        self.sock: socket.socket | None = None
        self.links: dict[int, Link] = {}        # sysid -> the Link flying it
        self.heard: dict[int, float] = {}       # sysid -> time.monotonic() of its latest HEARTBEAT
        self.completed: list[Link] = []         # links whose step in flight ended (state or error), not yet taken
        self.keep = _KEEP                       # message ids decoded besides the state (agent/cli/mission.py adds its own)

    def open(self) -> None:
        if self.sock is not None:
            return
        family, _, _, _, sockaddr = socket.getaddrinfo(self.host, self.port, type=socket.SOCK_DGRAM)[0]
        sock = socket.socket(family, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)   # the replies of many vehicles at once
        sock.connect(sockaddr)            # one peer: the kernel filters, ICMP errors surface
        sock.setblocking(False)
        self.sock = sock

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def fileno(self) -> int:
        """The socket's descriptor (for select)."""
        return self.sock.fileno()

    def send(self, data: bytes) -> None:
        try:
            self.sock.send(data)
        except OSError:          # ECONNREFUSED from an earlier ICMP, a full buffer: a lost datagram; retries cover it
            pass

    def send_heartbeat(self) -> None:
        # A companion computer's heartbeat makes us a peer of the vehicles (DESIGN §3 "serves every peer").
        self.send(wire.encode_heartbeat(self.mav, "companion"))

    def pump(self, timeout_s: float) -> bool:
        """Wait at most ``timeout_s`` for datagrams and hand out every message of those waiting;
        False if none came."""
        sock = self.sock
        if timeout_s > 0 and not select.select([sock], [], [], timeout_s)[0]:
            return False
        got = False
        for _ in range(256):                     # bounded: a burst of datagrams, then the caller's clock
            try:
                data = sock.recv(65535)
            except BlockingIOError:
                break
            except ConnectionRefusedError:       # ICMP port unreachable: nobody listens there (yet)
                if timeout_s > 0 and not got:
                    time.sleep(min(timeout_s, 0.05))
                break
            got = True
            self._route(wire.parse_replies(self.mav, data, self.keep))
        return got

    def _route(self, msgs) -> None:
        links, now = self.links, None
        for sysid, m in msgs:
            link = links.get(sysid)
            kind = type(m)
            if kind is wire.LocalPosition or kind is wire.Attitude:   # wire.parse_replies' fast path
                if link is not None:
                    link._take_state(m)
            elif m.get_msgId() == _ID_HEARTBEAT:
                if m.get_srcComponent() == wire.MAV_COMP_ID_AUTOPILOT1:
                    self.heard[sysid] = now = now or time.monotonic()
                    if link is not None:
                        link._note(m)
            elif link is not None:
                link._take(m)


class Link:
    """Lockstep MAVLink client of one vehicle: system ``sysid`` (None: the first one heard) at
    ``address``, on ``udp`` if given (a port shared with other vehicles), else on a socket of its own.

    ``reply_timeout_s``: wait for one reply before sending the request again; ``retries``: how
    many times; ``connect_timeout_s``: wait for the first heartbeat. ``log`` receives one-line
    messages for the user (default: stderr).
    """

    def __init__(self, address: str | int | None = None, reply_timeout_s: float = 0.25, retries: int = 8,
                 connect_timeout_s: float = 10.0, log=None, sysid: int | None = None, udp: UdpPort | None = None):
        self.udp = udp if udp is not None else UdpPort(address)
        self.host, self.port, self.address = self.udp.host, self.udp.port, self.udp.address
        self.sysid = sysid
        self.reply_timeout_s = reply_timeout_s
        self.retries = retries
        self.connect_timeout_s = connect_timeout_s
        self._log = log or (lambda text: print(f"agent: {text}", file=sys.stderr, flush=True))
        self._inbox: collections.deque = collections.deque(maxlen=INBOX)   # what the waits read, in order
        self._want_state = False                 # a reset's state is awaited: keep state frames in the inbox
        self.info: VehicleInfo | None = None
        self.params: dict[str, float] = {}       # the parameter values read at connect, by name
        self.target = (sysid or 1, wire.MAV_COMP_ID_AUTOPILOT1)
        self.state: State | None = None          # the last lockstep state
        self.armed: bool | None = None           # from the last HEARTBEAT
        self.system_status: int | None = None
        self.flight: int | None = None           # number of the current flight (flight-start announcement)
        self.flight_end: wire.FlightEvent | None = None   # its end announcement (crash, disarm, ...)
        self.statustexts: list[str] = []         # recent STATUSTEXT texts (bounded)
        self.retried = 0                         # commands sent again after a timeout (counter)
        self._pending: _PendingStep | None = None   # the step in flight (Links.send_steps .. its end)
        self._error: LinkError | None = None     # why the step in flight ended without a state
        self._solo: Links | None = None          # this vehicle alone, for step()

    @property
    def period_ms(self) -> int | None:
        """The vehicle's control period in whole ms (SIM_CTRL_MS), None before it is known."""
        info = self.info
        p = None if info is None else info.control_period_s
        return round(p * 1000) if p is not None and math.isfinite(p) and p > 0 else None

    @property
    def _mav(self):
        return self.udp.mav

    @property
    def name(self) -> str:
        """Where the vehicle is: ADDRESS, plus its sysid when the port has several."""
        return self.address if len(self.udp.links) <= 1 else f"{self.address} sysid {self.target[0]}"

    # -- connection ----------------------------------------------------------------------------
    def connect(self) -> VehicleInfo:
        """Open the socket, find the vehicle by its heartbeat (bounded), read its parameters."""
        udp = self.udp
        udp.open()
        if udp.links.get(self.target[0]) is self:
            del udp.links[self.target[0]]
        since = time.monotonic()
        deadline = since + self.connect_timeout_s
        while (sysid := self._heard_since(since)) is None:
            if time.monotonic() >= deadline:
                who = f"vehicle (sysid {self.sysid})" if self.sysid is not None else "vehicle"
                raise LinkLost(f"no heartbeat from a {who} at {self.address} within "
                               f"{self.connect_timeout_s:g} s (is `sitl-run --lockstep --port {self.port}` running?)")
            udp.send_heartbeat()
            end = min(deadline, time.monotonic() + 0.5)
            while self._heard_since(since) is None and (left := end - time.monotonic()) > 0:
                udp.pump(left)
        return self.attach(sysid)

    def _heard_since(self, since: float) -> int | None:
        """The sysid to fly: ours if its HEARTBEAT came after ``since``, or (none chosen) the lowest
        of those heard since that no other Link on this port flies."""
        heard, taken = self.udp.heard, self.udp.links
        if self.sysid is not None:
            return self.sysid if heard.get(self.sysid, -1.0) >= since else None
        free = [s for s, t in heard.items() if t >= since and s not in taken]
        return min(free) if free else None

    def attach(self, sysid: int) -> VehicleInfo:
        """Fly system ``sysid`` of this port (heard already, :meth:`Links.discover`): read its parameters."""
        self.udp.open()
        self.sysid = sysid
        self.target = (sysid, wire.MAV_COMP_ID_AUTOPILOT1)
        self.udp.links[sysid] = self
        self._inbox.clear()
        self.params = values = self.read_params(VEHICLE_PARAMS + SIM_PARAMS)
        if values["SIM_COEF_MODE"] != 1.0:
            raise LinkError(f"vehicle at {self.name} does not interpret commands as coefficients "
                            f"(SIM_COEF_MODE = {values['SIM_COEF_MODE']:g}); set it to 1")
        self.info = VehicleInfo.from_params(values, sysid=self.target[0], compid=self.target[1])
        return self.info

    def reconnect(self, wait_s: float = 60.0) -> VehicleInfo:
        """After :class:`LinkLost`: wait (bounded by ``wait_s``) for the vehicle to answer again."""
        self._log(f"vehicle at {self.name} is not answering; waiting up to {wait_s:g} s for it ...")
        self._pending, self._error = None, None
        deadline = time.monotonic() + wait_s
        while True:
            try:
                saved, self.connect_timeout_s = self.connect_timeout_s, max(0.5, min(5.0, deadline - time.monotonic()))
                try:
                    info = self.connect()
                finally:
                    self.connect_timeout_s = saved
                self._log(f"vehicle at {self.name} is back (sysid {info.sysid})")
                self.state = None                # the next reset tells where it is
                return info
            except LinkLost:
                if time.monotonic() >= deadline:
                    raise LinkLost(f"vehicle at {self.name} did not come back within {wait_s:g} s") from None

    def close(self) -> None:
        """Leave the port; its socket closes with the last vehicle on it."""
        self._inbox.clear()
        udp = self.udp
        if udp.links.get(self.target[0]) is self:
            del udp.links[self.target[0]]
        if not udp.links:
            udp.close()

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
            self._send(b"".join(wire.encode_param_read(self._mav, n, self.target) for n in missing))
            deadline = time.monotonic() + self.reply_timeout_s * 2
            while any(n not in values for n in missing) and time.monotonic() < deadline:
                m = self.wait_for(lambda m: m.get_msgId() == _ID_PARAM_VALUE, deadline - time.monotonic())
                if m is not None:
                    p = wire.decode_param_value(m)
                    values[p.name] = p.value
        missing = [n for n in names if n not in values]
        if missing:
            raise LinkLost(f"vehicle at {self.name} did not answer parameter reads: {', '.join(missing)}")
        return values

    # -- episode control -----------------------------------------------------------------------
    def reset(self, start_ned, yaw: float, target_ned=None) -> State:
        """MAV_CMD_USER_1: teleport to ``start_ned`` (m, NED) with ``yaw`` (rad), armed, at rest.

        Waits for COMMAND_ACK ACCEPTED, then the new state; CommandDenied if refused.
        """
        previous = self.state
        start = tuple(float(c) for c in start_ned)
        target = None if target_ned is None else tuple(float(c) for c in target_ned)
        state = self._command_then_state(lambda: wire.encode_reset(self._mav, start, yaw, target, self.target),
                                         wire.MAV_CMD_RESET, f"the reset to {start}")
        if previous is not None and state.t_ms < previous.t_ms:
            self.state = None                    # the next reset starts afresh on the new vehicle
            raise VehicleRestarted(f"vehicle at {self.name} restarted: its sim time went back "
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
        vel = tuple(float(v) for v in vel_ned)
        self.state = self._command_then_state(
            lambda: wire.encode_reset_motion(self._mav, vel, phi, theta, P, Q, self.target), wire.MAV_CMD_RESET_MOTION,
            f"the reset motion (velocity {vel}, roll {phi:g}, pitch {theta:g}, rates {P:g}, {Q:g})")
        return self.state

    def _command_then_state(self, encode, command: int, what: str) -> State:
        """Send a state-setting COMMAND_LONG until its ACK comes (bounded by the retries); then the
        state that follows it (same datagram: the new state at once, any stamp). CommandDenied if it
        is refused, LinkLost if the vehicle does not answer."""
        self._want_state = True
        try:
            for _ in range(self.retries + 1):
                self._send(encode())
                ack = self.wait_for(lambda m: m.get_msgId() == _ID_COMMAND_ACK and m.command == command,
                                     self.reply_timeout_s)
                if ack is None:
                    continue
                result = wire.decode_command_ack(ack).result
                if result != wire.Result.ACCEPTED:
                    name = result.name if isinstance(result, wire.Result) else str(result)
                    raise CommandDenied(f"vehicle refused {what}: {name}"
                                        + (f" ({self.statustexts[-1]})" if self.statustexts else ""))
                state = self._await_state(self.reply_timeout_s)
                if state is not None:
                    return state
        finally:
            self._want_state = False
        raise LinkLost(f"vehicle at {self.name} did not answer {what} "
                       f"({self.retries + 1} tries, {self.reply_timeout_s:g} s each)")

    def step(self, c_T: float, c_My: float, c_Mx: float) -> State:
        """Send the coefficients (each in [-1, 1]) stamped with the current sim time; return the
        state one control period later. Retries with the same stamp; never double-steps."""
        if self._solo is None:
            from agent.vehicles.links import Links  # (agent/vehicles/links.py builds on this module)
            self._solo = Links([self])
        done, failed = self._solo.step([0], [(c_T, c_My, c_Mx)])
        if failed:
            raise failed[0]
        return done[0]

    # -- receive -------------------------------------------------------------------------------
    def _send(self, data: bytes) -> None:
        self.udp.send(data)

    def _take_state(self, m) -> None:
        """A LOCAL_POSITION_NED or ATTITUDE of this vehicle: to the step in flight, or to a wait."""
        p = self._pending
        if p is not None:
            p.take(self, m)
        elif self._want_state:
            self._inbox.append(m)

    def _take(self, m) -> None:
        """Any other message of this vehicle: noted (STATUSTEXT) or kept for a wait (acks, parameters)."""
        if m.get_msgId() == _ID_STATUSTEXT:
            self._note(m)
        elif m.get_msgId() >= 0:
            self._inbox.append(m)

    def _note(self, m) -> None:
        """Book-keeping for messages that are not what we wait for (heartbeat, STATUSTEXT)."""
        mid = m.get_msgId()
        if mid == _ID_HEARTBEAT:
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

    def _next(self, deadline: float):
        """The next message of this vehicle's inbox, reading the port until ``deadline``; None then."""
        inbox = self._inbox
        while not inbox:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self.udp.pump(left)
        return inbox.popleft()

    def wait_for(self, predicate, timeout_s: float):
        """The first message matching ``predicate`` within ``timeout_s``, or None; the messages of
        this vehicle before it are dropped, those after it stay for the next wait."""
        deadline = time.monotonic() + timeout_s
        while (m := self._next(deadline)) is not None:
            if type(m) is not wire.LocalPosition and type(m) is not wire.Attitude and predicate(m):
                return m
        return None

    def _await_state(self, timeout_s: float) -> State | None:
        """A whole state (both halves of one stamp, any stamp) within ``timeout_s``; None then."""
        deadline = time.monotonic() + timeout_s
        reply = _PendingStep(-1, b"", deadline)
        while (m := self._next(deadline)) is not None:
            if type(m) is wire.LocalPosition or type(m) is wire.Attitude:
                state = reply.assemble(m)
                if state is not None:
                    return state
        return None


class _PendingStep:
    """A lockstep request in flight: its stamp, its datagram (sent again on timeout), when that is
    due, and the reply assembled so far: LOCAL_POSITION_NED and ATTITUDE stamped later than it."""
    __slots__ = ("stamp", "want", "data", "deadline", "attempts", "pos", "att")

    def __init__(self, stamp: int, data: bytes, deadline: float, period_ms: int | None = None):
        self.stamp, self.data, self.deadline, self.attempts = stamp, data, deadline, 0
        # the reply is stamped one control period on (DESIGN §3 "Clock"); a later stamp is not ours
        # (another vehicle's streams on the same address, e.g. after a restart behind a relay)
        self.want = stamp + period_ms if period_ms else None
        self.pos = self.att = None

    def assemble(self, m) -> State | None:
        """Take one LOCAL_POSITION_NED or ATTITUDE stamped one control period after ours (later than
        ours if the period is unknown); the state once both halves of the same stamp are in.
        VehicleRestarted if the vehicle's time went back."""
        t, want = m.t_ms, self.want
        if type(m) is wire.LocalPosition:
            if t > self.stamp and (want is None or t == want):
                self.pos = m
            elif t < self.stamp:
                raise VehicleRestarted(f"its sim time went back from {self.stamp} ms to {t} ms")
        elif t > self.stamp and (want is None or t == want):
            self.att = m
        pos, att = self.pos, self.att
        if pos is not None and att is not None and pos.t_ms == att.t_ms:
            return State(pos.t_ms, pos.x, pos.y, pos.z, pos.x_dot, pos.y_dot, pos.z_dot,
                         att.theta, att.phi, att.psi, att.P, att.Q, att.R)
        return None

    def take(self, link: Link, m) -> None:
        """:meth:`assemble` for ``link``'s step in flight: its end (state or error) goes to the port's ``completed``."""
        try:
            state = self.assemble(m)
        except VehicleRestarted as e:
            link.state, link._pending = None, None
            link._error = VehicleRestarted(f"vehicle at {link.name} restarted: {e}")
            link.udp.completed.append(link)
            return
        if state is not None:
            link.state, link._pending = state, None
            link.udp.completed.append(link)
