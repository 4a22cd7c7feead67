"""Benchmark of the live view's cost: lockstep steps/s with a Foxglove viewer attached vs none.

    python bench/bench_live.py [--seconds 0.5] [--repeats 15] [--record]

Four real vehicles side by side, each driven in turn by the lockstep pilot loop of
bench/bench_sitl.py (one command out, the new state in):

* ``sitl-run --lockstep --no-record`` (no live view at all);
* ``... --foxglove 0`` with no viewer;
* ``... --foxglove 0`` with a viewer subscribed to every topic that reads everything
  (tests/foxglove_client.py, a real WebSocket client speaking the Foxglove protocol, in its
  own process);
* ``... --foxglove 0`` with a stalled viewer: connected, subscribed to every topic, never
  reading (4 KiB receive buffer).

A lockstep vehicle that is not driven does nothing (no steps, no live traffic), so the four are
timed in turn, ``--repeats`` rounds of ``--seconds`` each (a new flight per run: the trail,
/vehicle/path, grows during the run). The machine is shared and its load drifts, so the ratios
are paired: each round's rate over the same round's rate without a viewer, and the median over
the rounds is printed. Beside the wall-clock rate, the vehicle process's CPU time per step (all
its threads, the SDK's server threads included, from /proc) is measured: the steadier figure on
a loaded machine, and what the step rate becomes where the CPU is the limit (pessimistic where
the server threads have a core of their own). ``--record``: all four record as well.
"""
from __future__ import annotations

import argparse
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_sitl import Client
from sitl.cli import free_udp_port

REPO = Path(__file__).resolve().parents[1]
VIEWER = REPO / "tests" / "foxglove_client.py"


def start_vehicle(args: list[str], err_path: Path) -> tuple[subprocess.Popen, Client]:
    port = free_udp_port()
    with open(err_path, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "sitl.cli", "--lockstep", "--port", str(port), *args],
                                cwd=REPO, stdout=subprocess.DEVNULL, stderr=err)
    c = Client(port)
    c.wait_vehicle()
    return proc, c


def cpu_s(proc: subprocess.Popen) -> float:
    """User + system CPU time of a process, all threads (/proc/PID/stat fields 14, 15)."""
    fields = Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def timed(client: Client, proc: subprocess.Popen, seconds: float) -> tuple[float, float]:
    """(steps/s, vehicle CPU µs per step) of one run: a new flight (reset, untimed), then steps."""
    t0 = client.reset()
    c0 = cpu_s(proc)
    rate, t_ms = client.steps_per_s(t0, seconds)
    return rate, (cpu_s(proc) - c0) * 1e6 / ((t_ms - t0) / 20)


def live_url(err_path: Path) -> str:
    m = re.search(r"live view on (ws://[\d.]+:\d+)", err_path.read_text())
    if not m:
        raise RuntimeError(f"no live view: {err_path.read_text()}")
    return m.group(1)


class Viewer:
    """A viewer process subscribed to every topic (``stall``: never reads); :meth:`stop` returns its message count."""

    def __init__(self, url: str, stall: bool):
        self.proc = subprocess.Popen([sys.executable, str(VIEWER), url] + (["--stall"] if stall else []),
                                     cwd=REPO, stdout=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()          # "subscribed N" once its subscriptions are sent
        if not line.startswith("subscribed"):
            self.proc.kill()
            raise RuntimeError(f"viewer did not subscribe: {line!r}")
        time.sleep(0.3)                             # the server has taken the subscriptions

    def stop(self) -> int:
        self.proc.terminate()
        out, _ = self.proc.communicate(timeout=10)
        return int(out.split()[-1]) if out.strip() else 0


CASES = [("plain", "sitl-run --lockstep (no live view)"), ("none", "--foxglove, no viewer"),
         ("viewer", "--foxglove, a viewer subscribed to every topic, reading"),
         ("stalled", "--foxglove, a stalled viewer (subscribed, never reads)")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=0.5, help="length of one timed run (s)")
    ap.add_argument("--repeats", type=int, default=15, help="rounds (each times every case once)")
    ap.add_argument("--record", action="store_true", help="the vehicles record (default: --no-record)")
    a = ap.parse_args()

    rates: dict[str, list[float]] = {k: [] for k, _ in CASES}
    cpus: dict[str, list[float]] = {k: [] for k, _ in CASES}
    received = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        common = ["--log-dir", str(tmp)] if a.record else ["--no-record"]
        vehicles, viewers = {}, {}
        try:
            for key, _ in CASES:
                vehicles[key] = start_vehicle(common + ([] if key == "plain" else ["--foxglove", "0"]),
                                              tmp / f"{key}.err")
            for key in ("viewer", "stalled"):
                viewers[key] = Viewer(live_url(tmp / f"{key}.err"), stall=key == "stalled")
            for key, (proc, client) in vehicles.items():
                timed(client, proc, 2 * a.seconds)                    # warm-up
            for r in range(a.repeats):
                for i in range(len(CASES)):                           # a rotated order each round
                    key = CASES[(i + r) % len(CASES)][0]
                    proc, client = vehicles[key]
                    rate, cpu = timed(client, proc, a.seconds)
                    rates[key].append(rate)
                    cpus[key].append(cpu)
            received = viewers.pop("viewer").stop() / ((a.repeats + 2) * a.seconds)   # while its vehicle was driven
        finally:
            for v in viewers.values():
                v.stop()
            for proc, _ in vehicles.values():
                proc.terminate()
                proc.wait(10)

    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")),
               platform.processor())
    print(f"live-view bench: {cpu}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}; "
          f"{platform.python_implementation()} {platform.python_version()}; {a.repeats} rounds x {a.seconds:g} s "
          f"per case; recording {'on' if a.record else 'off'}; 1 step = 20 ms of sim time")
    print()
    print("| vehicle | steps/s median (best) | ratio to no viewer (median of rounds) | vehicle CPU µs/step "
          "median | ratio by CPU |")
    print("|---|---:|---:|---:|---:|")
    cpu_none = statistics.median(cpus["none"])
    for key, name in CASES:
        paired = statistics.median(x / y for x, y in zip(rates[key], rates["none"]))
        c = statistics.median(cpus[key])
        print(f"| {name} | {statistics.median(rates[key]):,.0f} ({max(rates[key]):,.0f}) | {paired:.3f} "
              f"| {c:.1f} | {cpu_none / c:.3f} |")
    print()
    print(f"the reading viewer received {received:.0f} messages/s of driving (8 topics)")


if __name__ == "__main__":
    main()
