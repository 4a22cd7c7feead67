"""Benchmark: many vehicles in one `sitl-run` against one vehicle, same client, same run.

    python bench/bench_vehicles.py [--vehicles 1,16,64] [--rounds 30] [--seconds 0.5] [--record] [--old REV]

For each N one ``sitl-run --lockstep --vehicles N`` (recording off unless ``--record``) is stepped
by a lean client (one UDP socket, ``sitl.wire`` encoders, one datagram of N commands a round, the
replies counted by source system: what agent/vehicles/link.py does for one vehicle). All servers run at once
and are timed in interleaved bursts of ``--seconds`` each, the order reversed every other round, so
a change of the host's load hits every N alike. Per N it prints the vehicle-steps per second over
the link and the vehicle process's CPU per vehicle-step (utime + stime from /proc, over the bursts),
medians over the rounds; and each N's CPU per vehicle-step against N = 1 as a ratio, measured
round by round. The vehicles fly 30 s flights (a reset every 1,500 steps) under a small rocking
command, so they stay in the air.

``--old REV`` runs the vehicles of a git worktree of commit REV (made for the run, removed after)
beside this tree's, in the same interleaved rounds, every vehicle started as ``python -m sitl.cli``
of its tree; it then also prints each N's CPU per vehicle-step of REV over this tree's.
"""
from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sitl import wire
from sitl.launch import free_udp_port, sitl_command, wait_listening
from machine import cpu_model, cpu_s   # bench/machine.py

LPN = wire.message_id("LOCAL_POSITION_NED")
PATTERN = (0.001, -0.001, -0.001, 0.001)     # moment coefficients by step: rocks around level, mean zero
FLIGHT_STEPS = 1500
ROOT = Path(__file__).resolve().parents[1]


class Fleet:
    """One ``sitl-run --lockstep --vehicles n`` and the client stepping all of its vehicles a round at a time."""

    def __init__(self, n: int, record: bool, log_dir: str, extra: list[str] = (), root: Path | None = None):
        self.n = n
        self.port = free_udp_port()
        start = sitl_command() if root is None else [sys.executable, "-m", "sitl.cli"]
        cmd = start + ["--lockstep", "--vehicles", str(n), "--port", str(self.port), "--log-dir", log_dir]
        if not record:
            cmd.append("--no-record")
        cmd += list(extra)
        env = None if root is None else {**os.environ, "PYTHONPATH": str(root)}
        self.err = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=self.err, cwd=root, env=env)
        self.err.seek(0)
        if wait_listening(self.proc, lambda: (self.err.seek(0), self.err.read())[1], 30.0) != "listening":
            raise SystemExit(f"sitl-run --vehicles {n} did not start")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.connect(("127.0.0.1", self.port))
        self.mav = wire.mavlink2.MAVLink(None, 255, 191)
        self.stamps = [0] * n
        self.steps = 0
        self._reset()

    def _recv_all(self, timeout: float) -> list[bytes]:
        self.sock.settimeout(timeout)
        out = []
        try:
            while True:
                out.append(self.sock.recv(65535))
                self.sock.settimeout(0.0)
        except (socket.timeout, BlockingIOError):
            return out

    def _reset(self) -> None:
        self.sock.send(wire.encode_heartbeat(self.mav))
        for i in range(self.n):
            self.sock.send(wire.encode_reset(self.mav, (0.0, 0.0, -50.0), 0.0, target=(i + 1, 1)))
        time.sleep(0.05 + 0.002 * self.n)
        self._recv_all(0.05)
        # every vehicle's sim time, from its answer to a stale stamp
        self.sock.send(b"".join(wire.encode_coefficients(self.mav, 0xFFFFFFFF, 0.0, 0.0, 0.0, target=(i + 1, 1))
                                for i in range(self.n)))
        seen = 0
        end = time.monotonic() + 5.0
        while seen < self.n and time.monotonic() < end:
            for dg in self._recv_all(0.5):
                for m in wire.parse_datagram(self.mav, dg):
                    if m.get_msgId() == LPN:
                        self.stamps[m.get_srcSystem() - 1] = m.time_boot_ms
                        seen += 1
        self._recv_all(0.02)

    def round(self) -> None:
        """One lockstep step of every vehicle: one datagram out, replies until all N are in."""
        c = PATTERN[self.steps % 4]
        mav = self.mav
        self.sock.send(b"".join(wire.encode_coefficients(mav, t, 0.0, c, -c, target=(i + 1, 1))
                                for i, t in enumerate(self.stamps)))
        want = self.n
        stamps = self.stamps
        expect = [t + 20 for t in stamps]           # the reply of a step is stamped one control period on
        sock = self.sock
        sock.settimeout(2.0)
        while want:
            dg = sock.recv(65535)
            i = 0
            while i < len(dg):                      # frames of the packed replies: each vehicle's new position
                plen = dg[i + 1]
                if dg[i + 7] | dg[i + 8] << 8 | dg[i + 9] << 16 == LPN:
                    k = dg[i + 5] - 1
                    t = int.from_bytes(dg[i + 10:i + 14], "little")
                    if t == expect[k] and stamps[k] != t:          # not a stream's copy of the old state
                        stamps[k] = t
                        want -= 1
                i += 12 + plen + (13 if dg[i + 2] & 1 else 0)
        self.steps += 1
        if self.steps % FLIGHT_STEPS == 0:
            self._reset()

    def burst(self, seconds: float) -> tuple[float, float]:
        """(vehicle-steps/s, vehicle CPU µs per vehicle-step) over ``seconds`` of rounds."""
        c0, t0, k = cpu_s(self.proc.pid), time.perf_counter(), 0
        while time.perf_counter() - t0 < seconds:
            self.round()
            k += 1
        wall = time.perf_counter() - t0
        cpu = cpu_s(self.proc.pid) - c0
        return k * self.n / wall, 1e6 * cpu / (k * self.n)

    def close(self) -> None:
        self.proc.send_signal(2)
        self.proc.wait(20)
        self.sock.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vehicles", default="1,16,64", help="comma-separated N (default 1,16,64)")
    ap.add_argument("--rounds", type=int, default=30)
    ap.add_argument("--seconds", type=float, default=0.5, help="one burst per N per round")
    ap.add_argument("--record", action="store_true", help="record (MCAP) as sitl-run does by default")
    ap.add_argument("--sitl-args", default="", help="more sitl-run arguments, e.g. '--identity generic'")
    ap.add_argument("--old", default="", help="also run the vehicles of this git commit, side by side")
    args = ap.parse_args()
    ns = [int(x) for x in args.vehicles.split(",")]
    with tempfile.TemporaryDirectory() as log_dir:
        trees = {"this tree": ROOT if args.old else None}
        if args.old:
            old = Path(log_dir) / "old-tree"
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(old), args.old],
                           check=True, capture_output=True)
            trees[f"old ({args.old})"] = old
        fleets = {}
        try:
            for name, root in trees.items():
                for n in ns:
                    fleets[name, n] = Fleet(n, args.record, log_dir, args.sitl_args.split(), root)
            for f in fleets.values():
                f.burst(0.3)                                         # warm-up
            rates = {k: [] for k in fleets}
            cpus = {k: [] for k in fleets}
            order = list(fleets)
            for r in range(args.rounds):
                for k in (order if r % 2 == 0 else order[::-1]):
                    rate, cpu = fleets[k].burst(args.seconds)
                    rates[k].append(rate)
                    cpus[k].append(cpu)
        finally:
            for f in fleets.values():
                f.close()
            if args.old:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], capture_output=True)
    print(f"CPU: {cpu_model()}, {os.cpu_count()} cores; recording {'on' if args.record else 'off'}; "
          f"sitl-run {args.sitl_args or '(defaults)'}; "
          f"{args.rounds} interleaved rounds of {args.seconds:g} s per N" + (" and tree" if args.old else ""))

    def ratio(base: list, cpu: list) -> str:
        rs = sorted(b / c for b, c in zip(base, cpu))
        return f"{statistics.median(rs):>11.1f}x {rs[len(rs) // 10]:>6.1f}-{rs[(9 * len(rs)) // 10]:.1f}x"

    for name in trees:
        if args.old:
            print(name)
        print(f"{'N':>4} {'vehicle-steps/s':>16} {'CPU us/vehicle-step':>20} {'CPU vs N=1':>12} {'(p10-p90)':>14}")
        base = cpus.get((name, 1))
        for n in ns:
            line = f"{n:>4} {statistics.median(rates[name, n]):>16,.0f} {statistics.median(cpus[name, n]):>20.1f}"
            if base is not None and n != 1:
                line += " " + ratio(base, cpus[name, n])
            print(line)
    if args.old:
        old_name = f"old ({args.old})"
        print(f"CPU per vehicle-step, {old_name} / this tree, round by round:")
        for n in ns:
            print(f"{n:>4} " + ratio(cpus[old_name, n], cpus["this tree", n]))


if __name__ == "__main__":
    main()
