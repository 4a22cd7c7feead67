"""Benchmark of the vehicle: physics in process vs lockstep steps over the MAVLink link.

    python bench/bench_sitl.py [--seconds 3]

Prints one table (steps/s; one step = one control period of 20 ms of sim time):

* in-process physics: ``Vehicle.set_command`` + ``step_control`` + ``snapshot``, what the
  endpoint does per lockstep step, without any link;
* link floor: a bare pymavlink echo server on loopback answering each command with three
  pre-packed frames: what this client and the kernel cost with no vehicle at all;
* lockstep over UDP against a real ``sitl-run --lockstep``, driven by a pymavlink client
  (plain socket, ``MAVLink.parse_buffer``, ``sitl.wire`` encoders: as agent/link.py does):
  replies batched into one datagram (the default) or as three datagrams, recording off, and
  batched with recording on (the overhead ratio of the MCAP recorder).

Each figure is the best of ``--repeats`` runs of ``--seconds`` each (the machine is shared, so
the best run is the least disturbed one). The client and the vehicle are two processes.
"""
from __future__ import annotations

import argparse
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sitl import wire
from sitl.cli import free_udp_port
from sitl.settings import load_sim_settings
from sitl.vehicle import Vehicle, load_vehicle_params

REPO = Path(__file__).resolve().parents[1]
STATE = {wire.message_id(n) for n in ("LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION")}
LPN = wire.message_id("LOCAL_POSITION_NED")
STATUSTEXT = wire.message_id("STATUSTEXT")
# Moment coefficients step by step: +, -, -, + gives rates +a, 0, -a, 0 (mean zero), so the
# vehicle rocks a little around level and stays in the air for any number of steps.
PATTERN = (0.001, -0.001, -0.001, 0.001)


def bench_physics(seconds: float) -> float:
    v = Vehicle(load_vehicle_params(), load_sim_settings().physics)
    v.reset((0.0, 0.0, -50.0), 0.0)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for i in range(200):
            c = PATTERN[i & 3]
            v.set_command(0.0, c, -c)
            v.step_control()
            v.snapshot()
        n += 200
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

    def _recv(self) -> list:
        data, _ = self.sock.recvfrom(65535)
        return self.mav.parse_buffer(data) or []

    def steps_per_s(self, t_ms: int, seconds: float) -> tuple[float, int]:
        """Step for ``seconds``; a lost datagram is covered by resending the same command (a retry
        with the same stamp never double-steps). Returns (steps/s, last stamp)."""
        n, t0 = 0, time.perf_counter()
        sendto, addr, mav = self.sock.sendto, self.addr, self.mav
        self.sock.settimeout(1.0)
        while time.perf_counter() - t0 < seconds:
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
            n += 1
        return n / (time.perf_counter() - t0), t_ms


RETRIES = [0]                                     # commands resent after a lost datagram, all runs


def bench_link(args: list[str], seconds: float, repeats: int) -> float:
    """Lockstep steps/s against a real ``sitl-run --lockstep ARGS`` in its own process."""
    port = free_udp_port()
    proc = subprocess.Popen([sys.executable, "-m", "sitl.cli", "--lockstep", "--port", str(port), *args], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        c = Client(port)
        c.wait_vehicle()
        t = c.reset()
        _, t = c.steps_per_s(t, 0.5)              # warm-up
        best = 0.0
        for _ in range(repeats):
            rate, t = c.steps_per_s(t, seconds)
            best = max(best, rate)
        RETRIES[0] += c.retries
        return best
    finally:
        proc.terminate()
        proc.wait(10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="length of one timed run (s)")
    ap.add_argument("--repeats", type=int, default=2, help="runs per figure; the best is shown")
    ap.add_argument("--echo-server", type=int, metavar="PORT", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.echo_server is not None:
        echo_server(a.echo_server)
        return

    with tempfile.TemporaryDirectory() as tmp:
        unbatched = Path(tmp) / "unbatched.yaml"
        unbatched.write_text("sim:\n  batch_datagrams: false\n")
        physics = max(bench_physics(a.seconds) for _ in range(a.repeats))
        floor = bench_echo(a.seconds, a.repeats)
        batched = bench_link(["--no-record"], a.seconds, a.repeats)
        three = bench_link(["--no-record", "--config", str(unbatched)], a.seconds, a.repeats)
        recorded = bench_link(["--log-dir", tmp], a.seconds, a.repeats)

    rows = [
        ("in-process physics (set_command + step_control + snapshot)", physics, "1.00 (reference)"),
        ("link floor: pymavlink echo server, 3 frames in 1 datagram", floor, f"{floor / physics:.2f} of physics"),
        ("lockstep over UDP, replies in 1 datagram, recording off", batched, f"{batched / physics:.2f} of physics"),
        ("lockstep over UDP, replies in 3 datagrams, recording off", three, f"{three / batched:.2f} of 1 datagram"),
        ("lockstep over UDP, replies in 1 datagram, recording on", recorded, f"{recorded / batched:.2f} of recording off"),
    ]
    print(f"sitl bench: {platform.python_implementation()} {platform.python_version()}, {os.cpu_count()} CPUs, "
          f"load {os.getloadavg()[0]:.1f}; best of {a.repeats} x {a.seconds:g} s; 1 step = 20 ms of sim time; "
          f"{RETRIES[0]} commands resent after a lost datagram")
    print()
    print("| measurement | steps/s | ratio |")
    print("|---|---:|---|")
    for name, rate, ratio in rows:
        print(f"| {name} | {rate:,.0f} | {ratio} |")


def bench_echo(seconds: float, repeats: int) -> float:
    """The link floor: the same client against :func:`echo_server` in its own process."""
    port = free_udp_port()
    proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--echo-server", str(port)], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        c = Client(port)
        c.wait_vehicle()
        _, t = c.steps_per_s(0, 0.5)
        return max(c.steps_per_s(t, seconds)[0] for _ in range(repeats))
    finally:
        proc.terminate()
        proc.wait(10)


if __name__ == "__main__":
    main()
