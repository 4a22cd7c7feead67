"""What a ground station knows about the vehicle, built from the MAVLink it receives.

:class:`Telemetry` is fed raw UDP datagrams (any number of MAVLink 2 frames each) with their
wall-clock receive time and keeps, in SI units (via `sitl.wire` decoders):

* link: the vehicle's ids, heartbeat age, armed flag and MAV_STATE;
* sim time and sim speed: the vehicle's ``time_boot_ms`` (sim time) against the wall clock over a
  sliding window, so a lockstep vehicle that is paused shows 0.00x and a sped-up one 10x;
* state: position/velocity (LOCAL_POSITION_NED, m, m/s, NED), attitude (ATTITUDE, rad), target
  (POSITION_TARGET_LOCAL_NED) and applied coefficients (ACTUATOR_CONTROL_TARGET);
* flights: the vehicle's STATUSTEXT flight announcements (`sitl.wire.parse_flight_event`) counted
  by outcome, and the last few other STATUSTEXT lines;
* autopilot (a px4-identity vehicle): the flight mode by name (HEARTBEAT), the landed state
  (EXTENDED_SYS_STATE), the mission's current item, count and state (MISSION_CURRENT) and the last
  item reached (MISSION_ITEM_REACHED);
* packets: frames received per message type with rates, and loss per sender from gaps in the
  MAVLink sequence numbers.

No socket and no terminal here: `gcs_tools.watch` owns those, tests feed datagrams directly.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

from sitl import wire
from sitl.px4 import mode_of_custom

RATE_WINDOW_S = 5.0        # message rates: frames received in the last 5 s of wall clock
SPEED_WINDOW_S = 3.0       # sim speed: sim-time advance over the last 3 s of wall clock
STATUS_LINES = 6           # STATUSTEXT lines kept for display


@dataclass
class SeqCounter:
    """Loss from MAVLink sequence numbers for one sender (sysid, compid).

    Every frame of a sender carries seq + 1 (mod 256) of its previous frame; a jump of k means
    k - 1 frames lost (or, for a vehicle that numbers all its links with one counter, sent to
    another peer). A jump of 0 (duplicate) or a reordering is not counted as loss.
    """
    received: int = 0
    lost: int = 0
    last_seq: int | None = None

    def add(self, seq: int) -> None:
        self.received += 1
        if self.last_seq is not None:
            gap = (seq - self.last_seq - 1) % 256
            if gap < 128:                      # larger jumps are duplicates or reordering
                self.lost += gap
        self.last_seq = seq

    @property
    def loss_ratio(self) -> float:
        total = self.received + self.lost
        return self.lost / total if total else 0.0


@dataclass
class FlightTally:
    """Flight announcements seen since watching began."""
    started: int = 0
    ended: int = 0
    reached: int = 0
    by_reason: collections.Counter = field(default_factory=collections.Counter)
    current: int | None = None                 # flight in progress (started, not ended)
    last_end: wire.FlightEvent | None = None

    def add(self, ev: wire.FlightEvent) -> None:
        if ev.kind == "start":
            self.started += 1
            self.current = ev.flight
            return
        self.ended += 1
        self.reached += int(ev.reached)
        self.by_reason[ev.reason] += 1
        self.last_end = ev
        if self.current == ev.flight:
            self.current = None


class Telemetry:
    """The ground station's picture of one vehicle (the first autopilot heartbeat it hears)."""

    def __init__(self) -> None:
        self._mav = mavlink2.MAVLink(None)
        self._mav.robust_parsing = True        # skip garbage instead of raising
        self.vehicle: tuple[int, int] | None = None   # (sysid, compid) of the vehicle
        self.first_rx: float | None = None
        self.last_rx: float | None = None
        self.last_heartbeat: float | None = None
        self.status: wire.VehicleStatus | None = None
        self.position: wire.LocalPosition | None = None
        self.attitude: wire.Attitude | None = None
        self.target_ned: tuple[float, float, float] | None = None
        self.coefficients: tuple[float, float, float] | None = None   # (c_T, c_My, c_Mx)
        self.landed_state: int | None = None                         # MAV_LANDED_STATE
        self.mission: tuple[int, int, int] | None = None             # (current seq, total, MISSION_STATE)
        self.item_reached: int | None = None
        self.sim_time_ms: int | None = None
        self._sim_samples: collections.deque[tuple[float, int]] = collections.deque()
        self.flights = FlightTally()
        self.status_lines: collections.deque[tuple[int, str]] = collections.deque(maxlen=STATUS_LINES)
        self.datagrams = 0
        self.bytes = 0
        self.frames = 0
        self.counts: collections.Counter = collections.Counter()      # frames per message type
        self._recent: dict[str, collections.deque[float]] = {}        # receive times per type
        self.seq: dict[tuple[int, int], SeqCounter] = {}

    # -- input ---------------------------------------------------------------------------------
    def on_datagram(self, data: bytes, now: float) -> None:
        """Decode every frame of one datagram received at wall time ``now`` (s, monotonic)."""
        self.datagrams += 1
        self.bytes += len(data)
        if self.first_rx is None:
            self.first_rx = now
        self.last_rx = now
        try:
            msgs = self._mav.parse_buffer(data) or []
        except mavlink2.MAVError:
            msgs = []
        for m in msgs:
            self.on_message(m, now)

    def on_message(self, m, now: float) -> None:
        name = m.get_type()
        if name == "BAD_DATA":
            return
        self.frames += 1
        self.counts[name] += 1
        recent = self._recent.setdefault(name, collections.deque())
        recent.append(now)
        while recent and recent[0] < now - RATE_WINDOW_S:
            recent.popleft()
        src = (m.get_srcSystem(), m.get_srcComponent())
        self.seq.setdefault(src, SeqCounter()).add(m.get_seq())

        if self.vehicle is None and name == "HEARTBEAT" and m.type != mavlink2.MAV_TYPE_GCS \
                and m.autopilot != mavlink2.MAV_AUTOPILOT_INVALID:
            self.vehicle = src
        if src != self.vehicle:
            return                              # other peers' traffic is counted, not shown
        if name == "HEARTBEAT":
            self.last_heartbeat = now
            self.status = wire.decode_heartbeat(m)
        elif name == "LOCAL_POSITION_NED":
            self.position = wire.decode_local_position(m)
            self._sim_time(self.position.t_ms, now)
        elif name == "ATTITUDE":
            self.attitude = wire.decode_attitude(m)
            self._sim_time(self.attitude.t_ms, now)
        elif name == "POSITION_TARGET_LOCAL_NED":
            self.target_ned = wire.decode_position_target(m)
        elif name == "ACTUATOR_CONTROL_TARGET":
            self.coefficients = wire.decode_applied_coefficients(m)
        elif name == "EXTENDED_SYS_STATE":
            self.landed_state = m.landed_state
        elif name == "MISSION_CURRENT":
            self.mission = (m.seq, m.total, m.mission_state)
        elif name == "MISSION_ITEM_REACHED":
            self.item_reached = m.seq
        elif name == "STATUSTEXT":
            text = wire.decode_statustext(m)
            ev = wire.parse_flight_event(text)
            if ev is not None:
                self.flights.add(ev)
            self.status_lines.append((m.severity, text))

    def _sim_time(self, t_ms: int, now: float) -> None:
        if self.sim_time_ms is not None and t_ms < self.sim_time_ms:
            return                              # a stale (reordered) sample: sim time never goes back
        self.sim_time_ms = t_ms
        self._sim_samples.append((now, t_ms))
        while len(self._sim_samples) > 2 and self._sim_samples[0][0] < now - SPEED_WINDOW_S:
            self._sim_samples.popleft()

    # -- derived values ------------------------------------------------------------------------
    def mode_name(self) -> str | None:
        """The flight mode: PX4's name for a PX4 autopilot, else the custom mode's number."""
        st = self.status
        if st is None:
            return None
        if st.autopilot == mavlink2.MAV_AUTOPILOT_PX4:
            mode = mode_of_custom(st.custom_mode)
            return mode.px4_name if mode is not None else f"0x{st.custom_mode:08x}"
        return f"custom {st.custom_mode}"

    def heartbeat_age(self, now: float) -> float | None:
        return None if self.last_heartbeat is None else now - self.last_heartbeat

    def sim_speed(self) -> float | None:
        """Sim seconds per wall second over the last SPEED_WINDOW_S (None until two samples)."""
        if len(self._sim_samples) < 2:
            return None
        (w0, s0), (w1, s1) = self._sim_samples[0], self._sim_samples[-1]
        if w1 - w0 < 0.2:
            return None
        return (s1 - s0) / 1000.0 / (w1 - w0)

    def distance_to_target(self) -> float | None:
        if self.position is None or self.target_ned is None:
            return None
        p, t = self.position, self.target_ned
        return math.dist((p.x, p.y, p.z), t)

    def rate(self, name: str, now: float) -> float:
        """Frames per second of message ``name`` over the last RATE_WINDOW_S of wall clock."""
        recent = self._recent.get(name)
        if not recent or self.first_rx is None:
            return 0.0
        n = sum(1 for t in recent if t >= now - RATE_WINDOW_S)
        span = min(RATE_WINDOW_S, max(now - self.first_rx, 1e-3))
        return n / span

    def vehicle_loss(self) -> SeqCounter | None:
        return self.seq.get(self.vehicle) if self.vehicle is not None else None
