"""gcs-watch: a live terminal view of one vehicle, for a person, beside whatever else flies it.

    gcs-watch --udp 14550              # join sitl-run at 127.0.0.1:14550 as one more peer
    gcs-watch --udp 10.0.0.5:14560     # a vehicle on another host / instance 1
    gcs-watch --listen 14551           # wait for a vehicle (or log-replay) that pushes to us

With ``--udp`` the watcher is just another peer of the vehicle's UDP server: it sends only its
own GCS HEARTBEAT (1 Hz, which keeps it from being dropped after 10 s of silence) and never a
control message, so it does not disturb a pilot (agent-train, agent-fly) flying the same vehicle
in lockstep. With ``--listen`` it binds the port and sends nothing at all.

On a terminal the view refreshes in place (ANSI, alternate screen) until Ctrl-C. When stdout is
not a terminal, or with ``--plain``, it prints a snapshot block every ``--interval`` seconds;
``--once`` prints a single snapshot after ``--duration`` seconds and exits (status 0 if the
vehicle was heard, 1 otherwise), for scripts.
"""
from __future__ import annotations

import argparse
import math
import os
import select
import shutil
import signal
import socket
import sys
import time

from sitl import wire
from sitl.launch import parse_address

from gcs_tools.telemetry import Telemetry

GCS_SYSID = 255                    # the usual ground-station id (QGroundControl, MAVProxy)
GCS_COMPID = wire.mavlink2.MAV_COMP_ID_MISSIONPLANNER   # 190
HEARTBEAT_PERIOD_S = 1.0
LINK_TIMEOUT_S = 3.0               # no HEARTBEAT for this long: "NO LINK" (MAVSDK's timeout too)
REFRESH_S = 0.25


# ---------------------------------------------------------------------------------------------
# The view: plain text lines from a Telemetry snapshot

def _f(v: float | None, fmt: str = "8.2f") -> str:
    return "-" if v is None or not math.isfinite(v) else format(v, fmt)


def _bar(c: float, width: int = 9) -> str:
    """A [-1, 1] coefficient as a centred bar: "----|##--"."""
    c = max(-1.0, min(1.0, c))
    mid = width // 2
    pos = mid + int(round(c * mid))
    cells = ["-"] * width
    cells[mid] = "|"
    lo, hi = sorted((mid, pos))
    for i in range(lo, hi + 1):
        if i != mid:
            cells[i] = "#"
    return "".join(cells)


def render(t: Telemetry, now: float, source: str, width: int = 80) -> list[str]:
    """The screen as lines of at most ``width`` characters (no escape codes); fits 80 columns."""
    lines: list[str] = []
    add = lines.append
    hb_age = t.heartbeat_age(now)
    if t.vehicle is None:
        link = "WAITING for a vehicle heartbeat"
    elif hb_age is not None and hb_age <= LINK_TIMEOUT_S:
        link = f"OK  sys {t.vehicle[0]} comp {t.vehicle[1]}"
    else:
        link = f"NO LINK (sys {t.vehicle[0]})"
    add(f"gcs-watch {source}  link: {link}  heartbeat "
        f"{'-' if hb_age is None else f'{hb_age:.1f} s ago'}")
    st = t.status
    armed = "-" if st is None else ("ARMED" if st.armed else "disarmed")
    state = "-" if st is None else wire.enum_name("MAV_STATE", st.system_status)
    speed = t.sim_speed()
    sim = "-" if t.sim_time_ms is None else f"{t.sim_time_ms / 1000:.2f} s"
    add(f"armed: {armed:<8}  state: {state:<9}  sim time: {sim:<11}  sim speed: "
        f"{'-' if speed is None else f'{speed:.2f}x wall'}")
    landed = "-" if t.landed_state is None else wire.enum_name("MAV_LANDED_STATE", t.landed_state)
    mission = "-"
    if t.mission is not None:
        seq, total, mstate = t.mission
        mission = (f"item {seq} of {total} {wire.enum_name('MISSION_STATE', mstate)}"
                   + ("" if t.item_reached is None else f", reached {t.item_reached}"))
    add(f"mode: {t.mode_name() or '-'}  landed: {landed}  mission: {mission}")
    add("")
    p, a = t.position, t.attitude
    if p is not None:
        add(f"position  N {p.x:9.2f}  E {p.y:9.2f}  D {p.z:9.2f} m    altitude {-p.z:8.2f} m")
        add(f"velocity  N {p.x_dot:9.2f}  E {p.y_dot:9.2f}  D {p.z_dot:9.2f} m/s  speed "
            f"{math.hypot(p.x_dot, p.y_dot, p.z_dot):8.2f} m/s")
    else:
        add("position  -")
        add("velocity  -")
    if a is not None:
        d = math.degrees
        add(f"attitude  roll phi {d(a.phi):8.2f}  pitch theta {d(a.theta):8.2f}  yaw psi {d(a.psi):8.2f} deg")
        add(f"rates     P {d(a.P):9.2f}  Q {d(a.Q):9.2f}  R {d(a.R):9.2f} deg/s")
    else:
        add("attitude  -")
        add("rates     -")
    tgt = t.target_ned
    dist = t.distance_to_target()
    add("target    -" if tgt is None else
        f"target    N {tgt[0]:9.2f}  E {tgt[1]:9.2f}  D {tgt[2]:9.2f} m    distance "
        f"{_f(dist, '8.2f')} m")
    if t.coefficients is not None:
        c_T, c_My, c_Mx = t.coefficients
        add(f"applied   c_T {c_T:+.3f} {_bar(c_T)}  c_My {c_My:+.3f} {_bar(c_My)}  "
            f"c_Mx {c_Mx:+.3f} {_bar(c_Mx)}")
    else:
        add("applied   -")
    add("")
    fl = t.flights
    reasons = ", ".join(f"{r} {n}" for r, n in sorted(fl.by_reason.items())) or "-"
    add(f"flights since watching: {fl.started} started, {fl.ended} ended, {fl.reached} reached; "
        f"outcomes: {reasons}")
    if fl.current is not None:
        add(f"  in progress: flight {fl.current}")
    if fl.last_end is not None:
        e = fl.last_end
        add(f"  last ended:  flight {e.flight} {e.reason}, final {e.final_distance_m:.2f} m, "
            f"closest {e.min_distance_m:.2f} m, {'reached' if e.reached else 'not reached'}")
    add("")
    add(f"packets: {t.frames} frames in {t.datagrams} datagrams, {t.bytes / 1024:.1f} KiB")
    loss = t.vehicle_loss()
    if loss is not None:
        add(f"  vehicle sequence gaps: {loss.lost} frames of {loss.received + loss.lost} "
            f"({100 * loss.loss_ratio:.1f} %)")
    names = sorted(t.counts, key=lambda n: -t.counts[n])
    col = [f"  {n:<26} {t.counts[n]:>7} {t.rate(n, now):6.1f}/s" for n in names]
    per_row = max(1, width // 46)
    for i in range(0, len(col), per_row):
        add("".join(c.ljust(46) for c in col[i:i + per_row]).rstrip())
    add("")
    add("messages:")
    for sev, text in t.status_lines:
        add(f"  [{wire.enum_name('MAV_SEVERITY', sev)}] {text}")
    return [ln[:width] for ln in lines]


def _width(out) -> int:
    """Columns of the terminal ``out`` is (follows resizes), else $COLUMNS, else 80."""
    try:
        return os.get_terminal_size(out.fileno()).columns
    except (OSError, ValueError, AttributeError):
        return shutil.get_terminal_size((80, 24)).columns


# ---------------------------------------------------------------------------------------------
# The link

class Link:
    """One UDP socket: a client of the vehicle's server (``--udp``) or a bound listener."""

    def __init__(self, vehicle: tuple[str, int] | None, listen: tuple[str, int] | None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle = vehicle
        if listen is not None:
            self.sock.bind(listen)
        self.sock.setblocking(False)
        self._mav = wire.mavlink2.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self._next_hb = 0.0

    def heartbeat_due(self, now: float) -> None:
        """Send our GCS HEARTBEAT to the vehicle (client mode only), once per second."""
        if self.vehicle is None or now < self._next_hb:
            return
        self._next_hb = now + HEARTBEAT_PERIOD_S
        try:
            self.sock.sendto(wire.encode_heartbeat(self._mav, "gcs"), self.vehicle)
        except OSError:
            pass                                 # vehicle not up yet (ICMP port unreachable)
        self._mav.seq = (self._mav.seq + 1) % 256

    def receive(self, timeout: float) -> list[bytes]:
        out = []
        ready, _, _ = select.select([self.sock], [], [], max(0.0, timeout))
        while ready:
            try:
                data, _ = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:       # ICMP from an earlier send: vehicle not running
                continue
            out.append(data)
        return out

    def close(self) -> None:
        self.sock.close()


class _Screen:
    """Full-screen ANSI output that redraws in place and restores the terminal on exit."""

    def __init__(self, out):
        self.out = out

    def __enter__(self):
        self.out.write("\x1b[?1049h\x1b[?25l")   # alternate screen, hide cursor
        self.out.flush()
        return self

    def draw(self, lines: list[str]) -> None:
        self.out.write("\x1b[H" + "".join(ln + "\x1b[K\n" for ln in lines) + "\x1b[J")
        self.out.flush()

    def __exit__(self, *exc):
        self.out.write("\x1b[?25h\x1b[?1049l")   # show cursor, back to the normal screen
        self.out.flush()
        return False


def run(link: Link, source: str, mode: str, interval: float, duration: float | None, out=sys.stdout) -> int:
    """Receive and display until Ctrl-C (or ``duration`` seconds); returns the exit status."""
    tel = Telemetry()
    start = time.monotonic()
    next_draw = start
    screen = _Screen(out) if mode == "screen" else None
    period = REFRESH_S if mode == "screen" else interval
    try:
        if screen:
            screen.__enter__()
        while True:
            now = time.monotonic()
            if duration is not None and now - start >= duration:
                break
            link.heartbeat_due(now)
            for data in link.receive(min(next_draw - now, HEARTBEAT_PERIOD_S)):
                tel.on_datagram(data, time.monotonic())
            now = time.monotonic()
            if now >= next_draw:
                next_draw = now + period
                if mode == "once":
                    continue
                lines = render(tel, now, source, _width(out))
                if screen:
                    screen.draw(lines)
                else:
                    out.write("\n".join(lines) + "\n\n")
                    out.flush()
    except KeyboardInterrupt:
        pass
    finally:
        if screen:
            screen.__exit__(None, None, None)
    if mode == "once":
        out.write("\n".join(render(tel, time.monotonic(), source, max(80, _width(out)))) + "\n")
        out.flush()
        return 0 if tel.vehicle is not None else 1
    return 0


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="gcs-watch", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument("--udp", metavar="PORT|HOST:PORT",
                       help="the vehicle's UDP server (sitl-run binds 127.0.0.1:14550 + 10*instance)")
    where.add_argument("--listen", metavar="PORT|HOST:PORT",
                       help="bind this port and wait for a vehicle or log-replay that sends to it")
    ap.add_argument("--plain", action="store_true", help="print snapshot blocks instead of a live screen")
    ap.add_argument("--interval", type=float, default=1.0, help="seconds between plain snapshots (default 1)")
    ap.add_argument("--once", action="store_true", help="print one snapshot after --duration seconds and exit")
    ap.add_argument("--duration", type=float, default=None,
                    help="stop after this many seconds (default: until Ctrl-C; 3 s with --once)")
    args = ap.parse_args(argv)
    try:
        if args.udp:
            vehicle, listen = parse_address(args.udp), None
            source = f"udp {vehicle[0]}:{vehicle[1]}"
        else:
            vehicle, listen = None, parse_address(args.listen, default_host="0.0.0.0")
            source = f"listening on {listen[0]}:{listen[1]}"
        link = Link(vehicle, listen)
    except (ValueError, OSError) as e:
        print(f"gcs-watch: {e}", file=sys.stderr)
        return 2
    if args.once:
        mode, duration = "once", args.duration if args.duration is not None else 3.0
    else:
        mode = "screen" if sys.stdout.isatty() and not args.plain else "plain"
        duration = args.duration
    # SIGTERM and SIGINT (also when a shell started us in the background with SIGINT ignored)
    # leave like Ctrl-C: restore the terminal, close the socket
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        return run(link, source, mode, args.interval, duration)
    finally:
        link.close()


if __name__ == "__main__":
    sys.exit(main())
