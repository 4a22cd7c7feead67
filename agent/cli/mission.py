"""``agent-fly --mission``: the learned pilot flies the mission uploaded to the vehicle (by
QGroundControl, MAVSDK, pymavlink or ``--mission FILE``), leg by leg, under the coefficients.

    agent-fly --udp 14550 --mission [--start N,E,D] [--json out.json]   # the mission on the vehicle
    agent-fly --spawn 1 --mission plan.plan                             # a QGC .plan / WPL file, uploaded first

1. **Download** (MAVLink mission protocol, pilot side; the wire format is sitl.wire's):
   MISSION_REQUEST_LIST → MISSION_COUNT, MISSION_REQUEST_INT → MISSION_ITEM_INT for each item,
   MISSION_ACK; every wait bounded, a lost request sent again. No mission, a refusal
   (a MISSION_ACK with an error) or silence: :class:`MissionError`. ``--mission FILE`` uploads
   the file's items first (MISSION_COUNT → MISSION_REQUEST_INT → MISSION_ITEM_INT → MISSION_ACK)
   and then downloads what the vehicle stored: what is flown is what the vehicle holds.
2. **Waypoints** (:func:`waypoints_of`): NAV_WAYPOINT, NAV_LOITER_TIME and NAV_TAKEOFF items are
   flown to their point, mapped to NED as the vehicle maps them (sitl/modes.py ``_item_ned``):
   north and east from the vehicle's geodetic origin (read from its HOME_POSITION), altitude
   relative to home (relative and terrain frames) or AMSL; latitude = longitude = 0 is "where the
   leg starts". Not flown, and said so: hold times and acceptance radii (the pilot passes each
   waypoint by its own rule, below, and flies on), DO_CHANGE_SPEED and NAV_DELAY; a NAV_LAND or
   NAV_RETURN_TO_LAUNCH ends the flown part (the policy's task has its target in the air: ground
   contact is a crash). A mission with nothing to fly is a MissionError.
3. **Start**: the vehicle is reset once, at rest and level, at ``--start N,E,D``, else above home
   at the takeoff height: a first NAV_TAKEOFF item's (then that item is the start, not a leg), or
   MIS_TAKEOFF_ALT. The takeoff itself, a vertical climb from the ground, is not the policy's task.
4. **Legs**: each waypoint is a task of its own from wherever and in whatever motion the last leg
   left the vehicle (no reset between legs): the policy observes the waypoint as its target, the
   position relative to it (agent/mdp/observation.py), as in training. A leg longer than the training
   radius (task.radius_m) gets sub-goals on the straight line from the previous waypoint, evenly
   spaced, none farther than radius_m from the one before; a sub-goal is passed within
   ``--pass-radius`` (default 1 m), the waypoint within the task's terminal distance (0.5 m).
   Each target (sub-goal or waypoint) gets the task's time limit; the task's divergence rule is off
   (a leg begins in motion, often away from its waypoint). A crash or a timeout ends the mission.
5. **Per leg**: time (sim time from the leg's start to the waypoint's pass), distance, sub-goals,
   T_min (agent/mdp/tmin.py) from the leg's starting point *at rest* — the leg starts in motion, so
   T/T_min compares with a bound that has no head start (or handicap) — and the result.
6. **The onboard controller** on the same mission (sitl/onboard.py, run as ``python -m
   sitl.onboard``: the vehicle's MISSION mode and cascade on the same dynamics, in process, so
   every reach time is exact and reproducible): the same waypoints with their hold times and
   acceptance radii, from the same start at rest, with the PX4 parameters read from the vehicle.
   Its legs end at its MISSION_ITEM_REACHED (within NAV_ACC_RAD horizontally and NAV_MC_ALT_RAD
   vertically; the last one stopped there): a looser pass than the pilot's, so the table gives its
   closest approach to each waypoint too.
"""
from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from agent.vehicles.errors import LinkError
from agent.vehicles.link import Link
from agent.cli.options import PASS_RADIUS_M
from sitl import wire
from sitl.frames import R_EARTH_M, geodetic_to_ned

M = wire.mavlink2
NAV_WAYPOINT, NAV_LOITER_TIME, NAV_TAKEOFF = M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_TAKEOFF
NAV_LAND, NAV_RTL, NAV_DELAY = M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_DELAY
DO_CHANGE_SPEED = M.MAV_CMD_DO_CHANGE_SPEED
FLOWN = {NAV_WAYPOINT: "waypoint", NAV_LOITER_TIME: "loiter", NAV_TAKEOFF: "takeoff"}
ENDS = {NAV_LAND: "land", NAV_RTL: "return to launch"}
PASSED_OVER = {NAV_DELAY: "delay", DO_CHANGE_SPEED: "change speed"}
AMSL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT)
_HOME_POSITION = wire.message_id("HOME_POSITION")
REPLY_S, TRIES = 0.5, 6      # mission protocol: wait this long for an answer, ask this many times
# the PX4 parameters a waypoint mission flies by (docs/autopilot.md): the onboard comparison flies with the vehicle's
MISSION_PARAMS = ("MPC_XY_CRUISE", "MPC_Z_V_AUTO_UP", "MPC_Z_V_AUTO_DN", "NAV_ACC_RAD", "NAV_MC_ALT_RAD")


class MissionError(RuntimeError):
    """A mission that cannot be flown, in one line; ``status`` is agent-fly's exit status."""

    def __init__(self, text: str, status: int = 1):
        super().__init__(text)
        self.status = status


# -- the mission protocol, pilot side -------------------------------------------------------------

def _listen(link: Link) -> None:
    """Have the link's port decode the mission replies and HOME_POSITION (it skips them otherwise)."""
    link.udp.keep = link.udp.keep | wire.MISSION_REPLY_IDS | {_HOME_POSITION}


def _ask(link: Link, encode, wanted, what: str):
    """Send ``encode()`` until a mission reply that ``wanted`` accepts comes (REPLY_S, TRIES times);
    a MISSION_ACK with an error is the vehicle's refusal."""
    for _ in range(TRIES):
        link.udp.send(encode())
        deadline = time.monotonic() + REPLY_S
        while (left := deadline - time.monotonic()) > 0:
            m = link.wait_for(lambda m: m.get_msgId() in wire.MISSION_REPLY_IDS, left)
            if m is None:
                break
            r = wire.decode_mission_reply(m)
            if getattr(r, "mission_type", 0) != 0:
                continue
            if wanted(r):
                return r
            if isinstance(r, wire.MissionAck) and r.result != wire.MissionResult.ACCEPTED:
                raise MissionError(f"vehicle at {link.name} refused {what}: {_result_name(r.result)}"
                                   + (f" ({link.statustexts[-1]})" if link.statustexts else ""))
    raise MissionError(f"vehicle at {link.name} did not answer {what} ({TRIES} tries, {REPLY_S:g} s each)")


def _result_name(result: int) -> str:
    try:
        return f"MAV_MISSION_{wire.MissionResult(result).name}"
    except ValueError:
        return f"MAV_MISSION_RESULT {result}"


def download(link: Link) -> list:
    """The vehicle's mission list (sitl.wire.MissionItem, x/y in degrees); MissionError if it has none."""
    _listen(link)
    mav, target = link.udp.mav, link.target
    count = _ask(link, lambda: wire.encode_mission_request_list(mav, 0, target),
                 lambda r: isinstance(r, wire.MissionCount), "the mission download (MISSION_REQUEST_LIST)").count
    if count == 0:
        raise MissionError(f"no mission on the vehicle at {link.name}: upload one first (QGroundControl's Plan "
                           f"view, MAVSDK's Mission plugin, pymavlink, or agent-fly --mission FILE)")
    items = []
    for seq in range(count):
        items.append(_ask(link, lambda: wire.encode_mission_request_int(mav, seq, 0, target),
                          lambda r: isinstance(r, wire.MissionItem) and r.seq == seq, f"mission item {seq}"))
    link.udp.send(wire.encode_mission_ack(mav, wire.MissionResult.ACCEPTED, 0, target))
    return items


def upload(link: Link, items: list) -> None:
    """Store ``items`` on the vehicle (replacing its mission); MissionError naming the item it refuses."""
    _listen(link)
    mav, target = link.udp.mav, link.target
    sent = [-1]

    def next_message():                    # the count at first; then the item last asked for (a lost one again)
        return wire.encode_mission_count(mav, len(items), 0, target) if sent[0] < 0 else \
            wire.encode_mission_item(mav, items[sent[0]], target)

    while True:
        what = "the mission upload (MISSION_COUNT)" if sent[0] < 0 else f"mission item {sent[0]}"
        r = _ask(link, next_message, lambda r: isinstance(r, wire.MissionRequest) or
                 (isinstance(r, wire.MissionAck) and r.result == wire.MissionResult.ACCEPTED), what)
        if isinstance(r, wire.MissionAck):
            return
        if not 0 <= r.seq < len(items):
            raise MissionError(f"vehicle at {link.name} asked for mission item {r.seq} of {len(items)}")
        sent[0] = r.seq


def vehicle_home(link: Link) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(the geodetic origin of the vehicle's NED frame (lat, lon deg, alt m AMSL), home's NED point)
    from its HOME_POSITION (asked for with REQUEST_MESSAGE; it also streams it)."""
    _listen(link)
    for _ in range(TRIES):
        link.udp.send(wire.encode_request_message(link.udp.mav, "HOME_POSITION", link.target))
        m = link.wait_for(lambda m: m.get_msgId() == _HOME_POSITION, REPLY_S * 2)
        if m is not None:
            h = wire.decode_home_position(m)
            # HOME_POSITION is home's NED point and its geodetic coordinates, sitl.frames.ned_to_geodetic's
            # flat earth about the origin: undone here
            lat0 = h.lat_deg - math.degrees(h.x / R_EARTH_M)
            lon0 = h.lon_deg - math.degrees(h.y / (R_EARTH_M * math.cos(math.radians(lat0))))
            return (lat0, lon0, h.alt_m + h.z), (h.x, h.y, h.z)
    raise MissionError(f"vehicle at {link.name} sent no HOME_POSITION ({TRIES} tries)")


# -- mission files -----------------------------------------------------------------------------------

def read_plan(path: str | Path) -> list:
    """The mission items of a QGroundControl ``.plan`` (JSON, its SimpleItems) or a ``QGC WPL 110``
    waypoint file (every line an item, in order); MissionError (status 2) naming what is wrong."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise MissionError(f"--mission {path}: {e.strerror}", 2) from None
    try:
        if text.lstrip().startswith("QGC WPL"):
            return _read_wpl(text)
        return _read_qgc_plan(json.loads(text))
    except (ValueError, KeyError, TypeError, IndexError) as e:
        raise MissionError(f"--mission {path}: not a QGC .plan or WPL waypoint file ({type(e).__name__}: {e})",
                           2) from None


def _item(seq, frame, command, params, autocontinue=1) -> "wire.MissionItem":
    p = [math.nan if v is None else float(v) for v in params]
    return wire.MissionItem(seq, int(frame), int(command), int(seq == 0), int(autocontinue), *p, 0)


def _read_qgc_plan(plan: dict) -> list:
    items = []
    for i, it in enumerate(plan["mission"]["items"]):
        if it.get("type") != "SimpleItem":
            raise ValueError(f"item {i} is a {it.get('type')} (only SimpleItems are read; QGC's survey and "
                             f"structure items are not)")
        if len(it["params"]) != 7:
            raise ValueError(f"item {i}: params must be 7 numbers")
        items.append(_item(len(items), it["frame"], it["command"], it["params"], it.get("autoContinue", True)))
    return items


def _read_wpl(text: str) -> list:
    items = []
    for line in text.splitlines()[1:]:
        if not line.strip():
            continue
        f = line.split()
        if len(f) != 12:
            raise ValueError(f"line {len(items) + 2}: 12 fields expected, got {len(f)}")
        items.append(_item(len(items), f[2], f[3], f[4:11], int(f[11])))
    return items


# -- what is flown -----------------------------------------------------------------------------------

@dataclass
class Waypoint:
    seq: int                       # the mission item
    kind: str                      # waypoint, loiter, takeoff
    ned: tuple[float, float, float]


@dataclass
class Plan:
    start: tuple[float, float, float]
    waypoints: list[Waypoint]
    notes: list[str] = field(default_factory=list)
    holds: list[tuple[float, float | None]] = field(default_factory=list)   # per waypoint: hold s, acceptance m


def waypoints_of(items: list, origin, home_ned, start=None, takeoff_alt_m: float = 2.5) -> Plan:
    """What the learned pilot flies of ``items`` (module docstring, 2 and 3); MissionError if nothing."""
    flown, notes, holds = [], [], []
    first = tuple(float(c) for c in start) if start is not None else \
        (float(home_ned[0]), float(home_ned[1]), -float(takeoff_alt_m))
    at = first                              # where the next leg starts (lat = lon = 0 means here)
    start_from_takeoff = start is None and items and items[0].command == NAV_TAKEOFF
    for it in items:
        cmd = it.command
        if cmd in ENDS:
            notes.append(f"item {it.seq} ({ENDS[cmd]}): not flown, the flown part ends there (ground contact "
                         f"ends the policy's task)")
            if it.seq + 1 < len(items):
                notes.append(f"items {it.seq + 1}..{len(items) - 1}: after it, not flown")
            break
        if cmd in PASSED_OVER:
            notes.append(f"item {it.seq} ({PASSED_OVER[cmd]}): not flown (the pilot flies at its own speed, "
                         f"without waiting)")
            continue
        if cmd not in FLOWN or it.frame not in wire.GLOBAL_FRAMES:
            what = f"command {cmd}" if cmd not in FLOWN else f"frame {it.frame}"
            notes.append(f"item {it.seq}: {what} is not flown (unsupported)")
            continue
        if it.x == 0.0 and it.y == 0.0:
            n, e = at[0], at[1]
        else:
            n, e, _ = geodetic_to_ned(origin, it.x, it.y, origin[2])
        d = origin[2] - it.z if it.frame in AMSL_FRAMES else -it.z
        point = (n, e, min(d, 0.0))
        if start_from_takeoff and it.seq == 0:
            at = first = point
            notes.append(f"item 0 (takeoff): the start, {_ned(point)} (the climb from the ground is not flown)")
            continue
        hold = it.param1 if math.isfinite(it.param1) and cmd != NAV_TAKEOFF else 0.0
        radius = it.param2 if cmd == NAV_WAYPOINT and math.isfinite(it.param2) and it.param2 > 0 else None
        if hold > 0 or radius is not None:
            notes.append(f"item {it.seq}: hold {hold:g} s, acceptance {radius} m: the onboard controller's; the "
                         f"pilot passes it and flies on")
        flown.append(Waypoint(it.seq, FLOWN[cmd], point))
        holds.append((hold, radius))
        at = point
    if not flown:
        kinds = sorted({FLOWN.get(i.command) or ENDS.get(i.command) or PASSED_OVER.get(i.command)
                        or f"command {i.command}" for i in items})
        raise MissionError(f"nothing to fly in the vehicle's mission of {len(items)} items ({', '.join(kinds)}): "
                           f"the learned pilot flies NAV_WAYPOINT, NAV_LOITER_TIME and NAV_TAKEOFF items in "
                           f"global frames")
    return Plan(first, flown, notes, holds)


def _ned(p) -> str:
    return "(" + ", ".join(f"{c:.2f}" for c in p) + ")"


def parse_start(text: str) -> tuple[float, float, float]:
    """``--start N,E,D`` (m, NED, D <= 0); MissionError (status 2) if it is not three numbers."""
    try:
        v = tuple(float(c) for c in text.split(","))
    except ValueError:
        v = ()
    if len(v) != 3 or not all(math.isfinite(c) for c in v) or v[2] > 0:
        raise MissionError(f"--start: give N,E,D in metres with D <= 0 (NED: up is -D), got {text!r}", 2)
    return v


def subgoals(a, b, radius_m: float) -> list[tuple[float, float, float]]:
    """The sub-goals of a leg from ``a`` to ``b``: evenly spaced on the line, none farther than
    ``radius_m`` from the one before (the last is ``b`` itself, not included); none if the leg is short."""
    length = math.dist(a, b)
    n = max(1, math.ceil(length / radius_m - 1e-9))
    return [tuple(a[i] + (b[i] - a[i]) * k / n for i in range(3)) for k in range(1, n)]


# -- flying ------------------------------------------------------------------------------------------

@dataclass
class Leg:
    index: int
    seq: int
    target: tuple[float, float, float]
    start: tuple[float, float, float]
    start_speed_mps: float
    distance_m: float                # from the leg's start point to its waypoint
    subgoals: int
    reason: str = "timeout"
    time_s: float = math.nan
    final_distance_m: float = math.nan
    end_speed_mps: float = math.nan
    T_min_s: float = math.nan

    @property
    def success(self) -> bool:
        return self.reason == "success"

    def row(self) -> dict:
        return {"leg": self.index + 1, "item": self.seq, "target_ned": list(self.target), "start_ned": list(self.start),
                "start_speed_mps": round(self.start_speed_mps, 4), "distance_m": round(self.distance_m, 4),
                "subgoals": self.subgoals, "reason": self.reason, "success": self.success,
                "time_s": _num(self.time_s), "final_distance_m": _num(self.final_distance_m),
                "end_speed_mps": _num(self.end_speed_mps), "T_min_s": _num(self.T_min_s),
                "time_over_tmin": _num(self.time_s / self.T_min_s) if self.success else None}


def _num(v: float, digits: int = 4):
    return None if not math.isfinite(v) else round(v, digits)


def fly(stepper, policy, envs, plan: Plan, task, pass_radius_m: float = PASS_RADIUS_M, log=None) -> list[Leg]:
    """Fly ``plan`` on row 0 of ``stepper`` with ``policy(obs_rows, envs)``: reset once at its start,
    then each waypoint (and its sub-goals) as a task of its own (module docstring); the legs flown,
    the last one failed if the mission ended early. LinkError from the link."""
    from agent.mdp.task import REASON_NAMES
    link = stepper.links[0]

    def rules(target, terminal_m):
        return dataclasses.replace(task, target_ned=tuple(target), terminal_distance_m=terminal_m, divergence=False)

    stepper.aim(rules(plan.waypoints[0].ned, task.terminal_distance_m), [])   # the reset's target: the first
    stepper.reset(0, plan.start, 0.0)
    legs, previous = [], plan.start
    for i, w in enumerate(plan.waypoints):
        s = link.state
        goals = subgoals(previous, w.ned, task.radius_m)
        leg = Leg(i, w.seq, w.ned, s.position, math.hypot(*s.velocity), math.dist(s.position, w.ned), len(goals))
        legs.append(leg)
        t0 = s.t_ms
        for k, goal in enumerate(goals + [w.ned]):
            last = k == len(goals)
            stepper.aim(rules(goal, task.terminal_distance_m if last else pass_radius_m), [0])
            reason = None
            while reason is None:
                out = stepper.step([0], policy(stepper.observe([0]), envs))
                if out.failed:
                    raise out.failed[0]
                reason = REASON_NAMES[int(out.reason[0])]
            if reason != "success":
                break
        s = link.state
        leg.reason, leg.time_s = reason, (s.t_ms - t0) / 1000.0
        leg.final_distance_m, leg.end_speed_mps = math.dist(s.position, w.ned), math.hypot(*s.velocity)
        if log is not None:
            log(f"leg {i + 1}: {reason:<8} to item {w.seq} {_ned(w.ned)}  {leg.time_s:6.2f} s  "
                f"distance {leg.distance_m:5.2f} m  sub-goals {len(goals)}")
        if not leg.success:
            break
        previous = w.ned
    info = stepper.infos[0]
    from agent.mdp.tmin import sphere_job, t_min_many
    values = t_min_many([sphere_job(leg.start, leg.target, task.terminal_distance_m, info.k, info.g_mps2,
                                    info.v_max_mps) for leg in legs])
    for leg, v in zip(legs, values):
        leg.T_min_s = v
    return legs


# -- the onboard controller on the same mission ----------------------------------------------------

def onboard(plan: Plan, link: Link, task, config: str | None, time_limit_s: float = 300.0) -> dict:
    """The onboard controller's flight of ``plan`` (module docstring, 6): sitl/onboard.py's JSON,
    with ``note`` set (and no legs) where it cannot stand beside the pilot's: its vehicle differs
    from the one at the link, or it could not be run."""
    try:
        params = link.read_params(MISSION_PARAMS)
    except LinkError:
        return {"note": "the vehicle has no PX4 parameters (sitl-run --identity generic): no onboard controller"}
    spec = {"start_ned": list(plan.start), "config": config, "params": params, "time_limit_s": time_limit_s,
            "within_m": task.terminal_distance_m,
            "waypoints": [{"ned": list(w.ned), "hold_s": h, "radius_m": r} for w, (h, r) in zip(plan.waypoints,
                                                                                               plan.holds)]}
    try:
        proc = subprocess.run([sys.executable, "-m", "sitl.onboard"], input=json.dumps(spec), capture_output=True,
                              text=True, timeout=120)
    except subprocess.TimeoutExpired:
        return {"note": "the onboard comparison took over 120 s"}
    try:
        out = json.loads(proc.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return {"note": f"the onboard comparison did not run (exit status {proc.returncode}: {proc.stderr[-300:]!r})"}
    if "error" in out:
        return {"note": f"the onboard comparison refused the mission: {out['error']}"}
    differ = [f"{n} {link.params[n]:g} there, {out['vehicle'][n]:g} here" for n in link.params
              if n in out["vehicle"] and link.params[n] != out["vehicle"][n]]
    if differ:
        return {"note": "not comparable: the onboard run's vehicle (" + (config or "the shipped vehicle.yaml")
                        + ") is not the one at the link: " + "; ".join(differ)}
    out["config"] = config
    info = link.info                   # its legs' T_min from where each began, at rest, as the pilot's
    from agent.mdp.tmin import sphere_job, t_min_many
    jobs = [sphere_job(b["start_ned"], w.ned, task.terminal_distance_m, info.k, info.g_mps2, info.v_max_mps)
            for b, w in zip(out["legs"], plan.waypoints)]
    t_prev = 0.0
    for b, T in zip(out["legs"], t_min_many(jobs)):
        b["time_s"], b["T_min_s"], t_prev = round(b["t_s"] - t_prev, 6), round(T, 4), b["t_s"]
    return out


# -- the report ---------------------------------------------------------------------------------------

def report(legs: list[Leg], plan: Plan, board: dict, task, pass_radius_m: float) -> str:
    """The per-leg table: the learned pilot's beside the onboard controller's."""
    b_legs = board.get("legs") or []
    lines = [f"Mission: {len(plan.waypoints)} waypoints from {_ned(plan.start)} (reset there once, at rest); "
             f"legs flown on, in motion"]
    lines += [f"  note: {n}" for n in plan.notes]
    lines.append(f"  learned pilot: a waypoint is passed within {task.terminal_distance_m:g} m, a sub-goal within "
                 f"{pass_radius_m:g} m; T_min (agent/mdp/tmin.py) from each leg's start, at rest, for both pilots")
    if b_legs or board.get("end"):
        ap = board["autopilot"]
        lines.append(f"  onboard (MISSION mode, sitl/onboard.py, in process): reached within NAV_ACC_RAD "
                     f"{ap['NAV_ACC_RAD']:g} m, NAV_MC_ALT_RAD {ap['NAV_MC_ALT_RAD']:g} m (the last stopped), "
                     f"MPC_XY_CRUISE {ap['MPC_XY_CRUISE']:g} m/s; flight {board['end']}")
    else:
        lines.append(f"  onboard: {board.get('note')}")
    lines.append("")
    head = (f"{'leg':>3} {'item':>4}  {'to (N, E, D) m':<22} {'dist m':>6} {'sub':>3} | {'learned s':>9} "
            f"{'T_min s':>7} {'T/T_min':>7} {'v end':>5}  {'result':<8} | {'onboard s':>9} {'T_min s':>7} {'T/T_min':>7} "
            f"{'closest m':>9}")
    lines += [head, "-" * len(head)]
    total, b_total = 0.0, 0.0
    for i, w in enumerate(plan.waypoints):
        leg = legs[i] if i < len(legs) else None
        b = b_legs[i] if i < len(b_legs) else None
        if leg is not None:
            ok = leg.success
            total += leg.time_s
            mine = (f"{leg.time_s:9.2f} {leg.T_min_s:7.2f} " + (f"{leg.time_s / leg.T_min_s:7.2f}" if ok else
                    f"{'—':>7}") + f" {leg.end_speed_mps:5.2f}  {leg.reason:<8}")
            dist, sub = f"{leg.distance_m:6.2f}", f"{leg.subgoals:3d}"
        else:
            mine, dist, sub = f"{'not flown':>9} {'':7} {'':7} {'':5}  {'':8}", f"{'':6}", f"{'':3}"
        if b is not None:
            b_total = b["t_s"]
            theirs = f"{b['time_s']:9.2f} {b['T_min_s']:7.2f} {b['time_s'] / b['T_min_s']:7.2f} {b['closest_m']:9.2f}"
        else:
            theirs = f"{'—':>9}" if b_legs or board.get("end") else ""
        lines.append(f"{i + 1:3d} {w.seq:4d}  {_ned(w.ned):<22} {dist} {sub} | {mine} | {theirs}")
    lines.append("-" * len(head))
    done = all(leg.success for leg in legs) and len(legs) == len(plan.waypoints)
    lines.append(f"{'mission':<41} | {total:9.2f} {'':7} {'':7} {'':5}  {'complete' if done else 'failed':<8} | "
                 + (f"{b_total:9.2f}" if b_legs else ""))
    return "\n".join(lines)


def main(args, spawned, load_pilot, policy_facts) -> int:
    """``agent-fly --mission`` (agent/cli/fly.py hands over its parsed options and pilot loader)."""
    from agent.vehicles.fleet import open_fleet
    from agent.learner.checkpoint import CheckpointError
    from agent.cli.fly import FlyError, flying_policy
    from sitl.config import ConfigError

    def say(text):
        print(f"agent-fly: {text}", file=sys.stderr, flush=True)
    try:
        start = parse_start(args.start) if args.start is not None else None
        items = read_plan(args.mission) if args.mission is not True else None
        task, loaded, title, extra = load_pilot(args, None)
    except MissionError as e:
        say(str(e))
        return e.status
    except (ConfigError, CheckpointError) as e:
        say(str(e))
        return 2 if isinstance(e, ConfigError) else 1
    fleet = None
    try:
        fleet, spawned = open_fleet(args, task, spawned=spawned)
        stepper, env = fleet.stepper, fleet.envs[0]
        link = stepper.links[0]
        if items is not None:
            upload(link, items)
            say(f"uploaded {len(items)} items from {args.mission} to the vehicle at {link.name}")
        mission = download(link)
        origin, home = vehicle_home(link)
        takeoff_alt = link.read_params(["MIS_TAKEOFF_ALT"])["MIS_TAKEOFF_ALT"] if start is None and \
            mission[0].command != NAV_TAKEOFF else 2.5
        plan = waypoints_of(mission, origin, home, start, takeoff_alt)
        say(f"the vehicle's mission: {len(mission)} items, {len(plan.waypoints)} waypoints flown")
        policy = flying_policy(args.pilot, env, loaded, extra)
        legs = fly(stepper, policy, fleet.envs, plan, task, args.pass_radius, log=say)
        board = onboard(plan, link, task, args.spawn_config)
    except (MissionError, FlyError) as e:
        say(str(e))
        return e.status
    except LinkError as e:
        say(str(e))
        return 1
    finally:
        if fleet is not None:
            fleet.close()
        if spawned is not None:
            spawned.stop()
            say(spawned.report())
    print(f"Pilot: {title}")
    print(report(legs, plan, board, task, args.pass_radius))
    done = len(legs) == len(plan.waypoints) and all(leg.success for leg in legs)
    if args.json:
        out = {"mission": {"start_ned": list(plan.start), "items": len(mission), "notes": plan.notes,
                           "waypoints": [{"item": w.seq, "kind": w.kind, "ned": list(w.ned)} for w in plan.waypoints]},
               "success": done, "time_s": round(sum(leg.time_s for leg in legs), 4),
               "rules": {"terminal_distance_m": task.terminal_distance_m, "pass_radius_m": args.pass_radius,
                         "radius_m": task.radius_m, "time_limit_s": task.time_limit_s},
               "legs": [leg.row() for leg in legs], "onboard": board, "policy": policy_facts(loaded, task, extra)}
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0 if done else 1
