"""Benchmark of the vehicle: physics in process vs lockstep steps over the MAVLink link.

    python bench/bench_sitl.py [--steps 200] [--rounds 120]

Prints one table (steps/s; one step = one control period of 20 ms of sim time):

* in-process physics: ``Vehicle.set_command`` + ``step_control`` + ``snapshot``, what the
  endpoint does per lockstep step, without any link;
* link floor: a bare pymavlink echo server on loopback answering each command with three
  pre-packed frames: what this client and the kernel cost with no vehicle at all;
* lockstep over UDP against a real ``sitl-run --lockstep``, driven by a pymavlink client
  (plain socket, ``MAVLink.parse_buffer``, ``sitl.wire`` encoders: as agent/vehicles/link.py does):
  replies batched into one datagram (the default) or as three datagrams, recording off, and
  batched with recording on (the overhead ratio of the MCAP recorder), and the physics of
  2 sub-steps of 10 ms (the default until December 2026) for comparison.

All servers run at once and are timed in ``--rounds`` interleaved rounds, a burst of ``--steps``
lockstep steps each (200 steps: some 40 ms), the order reversed every other round (echo, off, on,
... then ..., on, off, echo), so a change of the host's load, which on a shared machine moves the
rate by 2x from one second to the next, hits every server alike. The vehicles fly 30 s flights
(a reset every 1,500 steps). Each figure is the median over the rounds (best beside it); each
ratio is the median of the ratios of the same round (10th-90th percentiles beside it). The client
and the vehicle are two processes. Last lines: the default physics' position error at 2 s against
RK4 at 20x finer steps, and the cost of one reply's frames.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sitl import wire
from sitl.launch import free_udp_port
from sitl.settings import load_sim_settings
from sitl.vehicle import Vehicle, load_vehicle_params
from machine import cpu_model   # bench/machine.py

REPO = Path(__file__).resolve().parents[1]
STATE = {wire.message_id(n) for n in ("LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION")}
LPN = wire.message_id("LOCAL_POSITION_NED")
STATUSTEXT = wire.message_id("STATUSTEXT")
# Moment coefficients step by step: +, -, -, + gives rates +a, 0, -a, 0 (mean zero), so the
# vehicle rocks a little around level and stays in the air for any number of steps.
PATTERN = (0.001, -0.001, -0.001, 0.001)
FLIGHT_STEPS = 1500          # a flight of 30 s of sim time (DESIGN §5's time limit), then a reset


def bench_physics(seconds: float) -> float:
    v = Vehicle(load_vehicle_params(), load_sim_settings().physics)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        if n % FLIGHT_STEPS == 0:                 # 30 s flights, as over the link (a long one may land)
            v.reset((0.0, 0.0, -50.0), 0.0)
        for i in range(100):
            c = PATTERN[i & 3]
            v.set_command(0.0, c, -c)
            v.step_control()
            v.snapshot()
        n += 100
    return n / (time.perf_counter() - t0)


def echo_server(port: int) -> None:
    """Answer every datagram with three pre-packed state frames (the link floor)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    mav = wire.mavlink2.MAVLink(None, 1, 1)
    enc = wire.Encoder(1)
    state = type("S", (), dict(x=0.0, y=0.0, z=-10.0, x_dot=0.0, y_dot=0.0, z_dot=0.0, theta=0.0, phi=0.0,
                               psi=0.0, P=0.0, Q=0.0, R=0.0))
    while True:
        data, addr = sock.recvfrom(65535)
        msgs = mav.parse_buffer(data) or []
        t = (getattr(msgs[0], "time_boot_ms", 0) + 20) * 1000 if msgs else 0
        sock.sendto(enc.local_position(t, state) + enc.attitude(t, state) + enc.attitude_quaternion(t, state), addr)


class Client:
    """The lockstep pilot's hot loop: one command out, datagrams in until the new state is complete."""

    def __init__(self, port: int):
        self.addr = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(5.0)
        self.mav = wire.mavlink2.MAVLink(None, 255, 191)
        self.retries = 0

    def wait_vehicle(self, timeout: float = 20.0) -> None:
        hb = self.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(self.mav)
        end = time.monotonic() + timeout
        self.sock.settimeout(0.2)
        while time.monotonic() < end:
            self.sock.sendto(hb, self.addr)
            try:
                self.sock.recvfrom(65535)
                self.sock.settimeout(5.0)
                return
            except socket.timeout:
                pass
        raise RuntimeError("no answer from the vehicle")

    def reset(self) -> int:
        self.sock.sendto(wire.encode_reset(self.mav, (0.0, 0.0, -50.0), 0.0), self.addr)
        while True:
            for m in self._recv():
                if m.get_msgId() == LPN:
                    return m.time_boot_ms

    def drain(self) -> None:
        """Drop what queued up while this client was not looking (streams)."""
        self.sock.setblocking(False)
        try:
            while True:
                self.sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            pass
        finally:
            self.sock.setblocking(True)

    def _recv(self) -> list:
        data, _ = self.sock.recvfrom(65535)
        return self.mav.parse_buffer(data) or []

    def steps_per_s(self, t_ms: int, steps: int) -> tuple[float, int]:
        """Fly ``steps`` lockstep steps; a lost datagram is covered by resending the same command (a
        retry with the same stamp never double-steps). Returns (steps/s, last stamp)."""
        sendto, addr, mav = self.sock.sendto, self.addr, self.mav
        self.sock.settimeout(1.0)
        t0 = time.perf_counter()
        for n in range(steps):
            c = PATTERN[n & 3]
            cmd = wire.encode_coefficients(mav, t_ms, 0.0, c, -c)
            sendto(cmd, addr)
            want = t_ms + 20
            got = set()
            while len(got) != 3:                  # LOCAL_POSITION_NED, ATTITUDE, ATTITUDE_QUATERNION
                try:
                    msgs = self._recv()
                except socket.timeout:
                    self.retries += 1
                    if self.retries > 10:
                        raise RuntimeError(f"no step from {t_ms} ms after 10 retries") from None
                    sendto(cmd, addr)
                    continue
                for m in msgs:
                    mid = m.get_msgId()
                    if mid in STATE and m.time_boot_ms == want:
                        got.add(mid)
                    elif mid == STATUSTEXT and m.severity <= wire.Severity.WARNING:
                        raise RuntimeError(f"vehicle says: {wire.decode_statustext(m)}")
            t_ms = want
        return steps / (time.perf_counter() - t0), t_ms


RETRIES = [0]                                     # commands resent after a lost datagram, all runs


class Server:
    """A process answering lockstep commands on a free port (a real sitl-run, or the echo server)."""

    def __init__(self, name: str, argv: list[str], stamp_from_reset: bool):
        self.name = name
        port = free_udp_port()
        self.proc = subprocess.Popen([sys.executable, *argv, str(port)], cwd=REPO,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.client = Client(port)
        self.client.wait_vehicle()
        self.stamp_from_reset = stamp_from_reset
        self.t = 0
        self.flown = FLIGHT_STEPS                 # steps of the current flight (a reset is due)
        self.rates: list[float] = []

    def run(self, steps: int) -> float:
        self.client.drain()
        if self.stamp_from_reset and self.flown >= FLIGHT_STEPS:   # a new flight every 30 s of sim time
            self.t, self.flown = self.client.reset(), 0
        rate, self.t = self.client.steps_per_s(self.t, steps)
        self.flown += steps
        self.rates.append(rate)
        return rate

    def stop(self) -> None:
        RETRIES[0] += self.client.retries
        self.proc.terminate()
        self.proc.wait(10)


def reply_encoding_us(n: int = 20000) -> tuple[float, float]:
    """µs to build one lockstep reply (3 frames): wire.Encoder (Framer) vs pymavlink's encode + pack."""
    state = Vehicle(load_vehicle_params(), load_sim_settings().physics).snapshot()
    enc, mav = wire.Encoder(1), wire.mavlink2.MAVLink(None, 1, 1)
    from sitl.frames import Euler, quaternion_from_euler as quat
    t0 = time.perf_counter()
    for i in range(n):
        t = i * 20_000
        enc.local_position(t, state) + enc.attitude(t, state) + enc.attitude_quaternion(t, state)
    ours = (time.perf_counter() - t0) / n * 1e6
    s = state
    t0 = time.perf_counter()
    for i in range(n):
        ms = i * 20
        (mav.local_position_ned_encode(ms, s.x, s.y, s.z, s.x_dot, s.y_dot, s.z_dot).pack(mav)
         + mav.attitude_encode(ms, s.phi, s.theta, s.psi, s.P, s.Q, s.R).pack(mav)
         + mav.attitude_quaternion_encode(ms, *quat(Euler(phi=s.phi, theta=s.theta, psi=s.psi)), s.P, s.Q,
                                          s.R, [0.0] * 4).pack(mav))
    return ours, (time.perf_counter() - t0) / n * 1e6


def accuracy() -> float:
    """Position error (m) at 2 s of the default physics against RK4 at 20x finer steps (bench_physics)."""
    from bench_physics import ACCURACY_S, fly
    from sitl.vehicle import PhysicsSettings
    params, base = load_vehicle_params(), load_sim_settings().physics
    ref, _, _ = fly(params, PhysicsSettings(control_period_ms=base.control_period_ms,
                                            physics_substeps=20 * base.physics_substeps), ACCURACY_S)
    pos, _, _ = fly(params, base, ACCURACY_S)
    return math.dist(pos, ref)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=200, help="lockstep steps of one timed run (a burst)")
    ap.add_argument("--rounds", type=int, default=120, help="rounds; each round times one burst of every server")
    ap.add_argument("--echo-server", type=int, metavar="PORT", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.echo_server is not None:
        echo_server(a.echo_server)
        return
    load0 = os.getloadavg()[0]

    physics = max(bench_physics(0.5) for _ in range(5))
    base = load_sim_settings().physics
    with tempfile.TemporaryDirectory() as tmp:
        unbatched = Path(tmp) / "unbatched.yaml"
        unbatched.write_text("sim:\n  batch_datagrams: false\n")
        two = Path(tmp) / "two.yaml"
        two.write_text("sim:\n  physics:\n    physics_substeps: 2\n")
        sitl = ["-m", "sitl.cli", "--lockstep"]
        servers = []
        try:
            servers.append(Server("echo", [str(Path(__file__).resolve()), "--echo-server"], False))
            servers.append(Server("off", [*sitl, "--no-record", "--port"], True))
            servers.append(Server("on", [*sitl, "--log-dir", tmp, "--port"], True))
            servers.append(Server("three", [*sitl, "--no-record", "--config", str(unbatched), "--port"], True))
            servers.append(Server("two", [*sitl, "--no-record", "--config", str(two), "--port"], True))
            for srv in servers:
                srv.run(500)                      # warm-up
                srv.rates.clear()
            for r in range(a.rounds):             # interleaved, every other round reversed: drift hits all alike
                for srv in (servers if r % 2 == 0 else servers[::-1]):
                    srv.run(a.steps)
        finally:
            for srv in servers:
                srv.stop()
    by = {srv.name: srv.rates for srv in servers}
    median = {name: statistics.median(rates) for name, rates in by.items()}
    best = {name: max(rates) for name, rates in by.items()}

    def per_round(num: str, den: str) -> list[float]:
        return sorted(x / y for x, y in zip(by[num], by[den]))

    def paired(num: str, den: str) -> str:
        """The median of the same-round ratios, and their 10th-90th percentiles."""
        r = per_round(num, den)
        return f"**{statistics.median(r):.2f}** ({r[len(r) // 10]:.2f}–{r[len(r) * 9 // 10]:.2f})"

    rows = [
        ("link floor: pymavlink echo server, 3 frames in 1 datagram", "echo", "1.00 (the floor)"),
        ("lockstep over UDP, replies in 1 datagram, recording off", "off", paired("off", "echo") + " of the floor"),
        ("lockstep over UDP, replies in 1 datagram, recording on", "on", paired("on", "off") + " of recording off"),
        ("lockstep over UDP, replies in 3 datagrams, recording off", "three", paired("three", "off") + " of 1 datagram"),
        ("lockstep, 2 sub-steps (10 ms, the default until December 2026), recording off", "two",
         paired("two", "echo") + " of the floor"),
    ]
    print(f"sitl bench: {platform.python_implementation()} {platform.python_version()}, {cpu_model()}, "
          f"{os.cpu_count()} CPUs, load {load0:.1f} -> {os.getloadavg()[0]:.1f}; {a.rounds} interleaved rounds "
          f"x {a.steps} steps per server; 1 step = {base.control_period_ms} ms of sim time, {base.physics_substeps} "
          f"{base.integrator} sub-steps; {RETRIES[0]} commands resent after a lost datagram")
    print()
    print("| measurement | steps/s median (best) | ratio: median of the rounds (range) |")
    print("|---|---:|---|")
    print(f"| in-process physics (set_command + step_control + snapshot) | {physics:,.0f} | reference for the link rows |")
    for name, key, ratio in rows:
        print(f"| {name} | {median[key]:,.0f} ({best[key]:,.0f}) | {ratio} |")
    off_echo = statistics.median(per_round("off", "echo"))
    on_off = statistics.median(per_round("on", "off"))
    print()
    print(f"targets (issue 10): lockstep / floor {off_echo:.2f} (>= 0.8: {'met' if off_echo >= 0.8 else 'MISSED'}), "
          f"recording on / off {on_off:.2f} (>= 0.9: {'met' if on_off >= 0.9 else 'MISSED'})")
    print(f"accuracy: position error at 2 s vs RK4 at 20x finer steps: {accuracy():.1e} m (bound 1e-6 m)")
    ours, theirs = reply_encoding_us()
    print(f"reply encoding (3 frames): wire.Encoder {ours:.1f} µs, pymavlink encode + pack {theirs:.1f} µs "
          f"({theirs / ours:.1f}x)")


if __name__ == "__main__":
    main()
