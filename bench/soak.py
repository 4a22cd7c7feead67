"""Soak: a real lockstep vehicle at full speed for a bounded time, a ground station attached, recording
on and a flood of bad datagrams; memory and step rate must stay flat and nothing may be lost (issue 5).

    python bench/soak.py                                   # 600 s, flood 200 datagrams/s, temp log dir
    nice -n 10 python bench/soak.py --duration 120 --log-dir logs/soak --json soak.json
    python bench/soak.py --judge soak.json --max-rate-drift 0.3   # that run's samples, judged again

Everything runs on 127.0.0.1; every process is started here and stopped here (SIGINT, then SIGKILL):

* ``sitl-run --lockstep`` on a free port (or ``--port``), recording into ``--log-dir``;
* the pilot, in this process: :class:`agent.vehicles.link.Link` (the training hot path, ``sitl.wire``
  encoders) stepping as fast as the vehicle answers. It flies a PD hover (gains from the vehicle's
  parameters read over the link) plus seeded uniform noise, and resets to a seeded start on a
  10 m sphere around the target every ``--episode-steps`` steps, like training episodes;
* ``gcs-watch --udp PORT --plain``: a ground station attached before the first reset, until the end;
* a flood peer (``--flood-rate`` datagrams/s in 20 bursts a second, seeded; 0 = off): garbage,
  truncated and bit-flipped MAVLink 2, MAVLink 1, unknown message ids, NaN commands, commands for
  another system. It never catches up on lost time, so the rate is a bound.

Every ``--sample-every`` seconds it prints one row: RSS of the vehicle, watcher and pilot
(/proc/PID/status VmRSS), pilot steps/s, the vehicle's CPU time per step (/proc/PID/stat), the
watcher's received MAVLink frames/s, the recording's size, the load average. At the end the flood stops, the pilot takes one more step (so the vehicle has read every flood
datagram), the vehicle gets SIGINT and the recording is read back with ``sitl.recorder.reader``.

Checks (exit status 1 if any fails): the recording is finished (every rotated part finished and
indexed on its own, each flight split by a rotation named in both files) and, read as one set, holds one
/vehicle/state per step and per reset, one /mavlink/in message per datagram the vehicle received and
one /mavlink/out per datagram it sent, every flight, and ends at the pilot's last sim time; the
vehicle counted every flood datagram by its cause; the watcher saw every flight start; RSS growth
between the first and last third of the samples < ``--max-rss-growth-mb``; step rate, vehicle CPU
per step and watcher rate drift between them < ``--max-rate-drift`` (the step rate's own limit:
``--max-step-rate-drift``). On a shared machine the rates follow the other jobs' load, the step rate
most (docs/reliability.md), so judge rate drift on a quiet one.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import random
import re
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

from sitl import wire  # noqa: F401  (sets MAVLINK20 before pymavlink is imported anywhere)
from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2

from agent.vehicles.link import Link, VehicleDisarmed
from sitl.launch import free_udp_port
from sitl.recorder.reader import LogSet, join_split_flights, run_files, run_name_of

REPO = Path(__file__).resolve().parents[1]
START_TIMEOUT_S = 30.0            # imports on a busy 2-core machine take seconds
STOP_TIMEOUT_S = 30.0             # finishing a large recording (summary, indexes) included
WATCH_SNAPSHOTS = 10              # gcs-watch --plain snapshots per sample period (at most 1 s apart)

# The pilot's episodes (training-like): start on a sphere of radius SPHERE_M around TARGET_NED (eq 3.1).
TARGET_NED = (0.0, 0.0, -30.0)    # m, NED: 30 m above home, so no start is near the ground
SPHERE_M = 10.0
# PD hover: roll/pitch as a 2nd-order loop of natural frequency OMEGA_N and damping ZETA, vertical
# speed with time constant TAU_W; NOISE is the uniform exploration noise on each coefficient.
OMEGA_N_RAD_S = 5.0
ZETA = 0.7
TAU_W_S = 0.5
NOISE = 0.05

# The flood: one cycle of datagram kinds, repeated; each is counted by the vehicle under one cause.
FLOOD_CYCLE = ("garbage", "truncated", "corrupt", "mavlink1", "unknown_id",
               "garbage", "truncated", "corrupt", "nan_command", "other_target")
FLOOD_BURSTS_PER_S = 20
FLOOD_SYSID = 201
OTHER_SYSID = 7                   # commands addressed to a vehicle that is not ours (sysid 1)

_SUMMARY = re.compile(
    r"(?P<steps>\d+) lockstep steps, (?P<flights>\d+) flights; rx (?P<rx>\d+) datagrams (?P<frames>\d+) frames, "
    r"dropped (?P<dropped>\d+) \(malformed (?P<malformed>\d+), mavlink1 (?P<mavlink1>\d+), unknown id "
    r"(?P<unknown_id>\d+), bad signature (?P<bad_signature>\d+)\); rejected (?P<rejected>\d+), unsigned refused "
    r"(?P<unsigned>\d+), other target (?P<other_target>\d+), stale stamps (?P<stale>\d+), while disarmed "
    r"(?P<disarmed>\d+);.* tx (?P<tx>\d+) datagrams, (?P<tx_errors>\d+) errors")


# ---------------------------------------------------------------------------------------------
# Samples and the verdict

@dataclass(frozen=True)
class Sample:
    """One row of the table: time since the start of sampling and what was measured over the window."""
    t_s: float
    vehicle_rss_mb: float
    watcher_rss_mb: float
    pilot_rss_mb: float
    steps_per_s: float
    vehicle_cpu_us_per_step: float    # the vehicle's CPU time per step: flat under the other jobs' load too
    watcher_msgs_per_s: float
    recording_mb: float
    load: float                       # 1-minute load average of the machine


class Check(NamedTuple):
    name: str
    ok: bool
    detail: str


def thirds(values: list[float]) -> tuple[float, float]:
    """Means of the first and of the last third of ``values`` (at least one value each)."""
    k = max(1, len(values) // 3)
    return sum(values[:k]) / k, sum(values[-k:]) / k


def flatness_checks(samples: list[Sample], max_rss_growth_mb: float, max_rate_drift: float,
                    max_step_rate_drift: float | None = None) -> list[Check]:
    """RSS growth (MB) and relative rate drift between the first and the last third of the samples;
    the step rate's drift limit is ``max_step_rate_drift`` if given (it follows the host's load most)."""
    if len(samples) < 3:
        return [Check("flatness", False, f"{len(samples)} samples; at least 3 are needed")]
    out = []
    for name, field in (("vehicle RSS", "vehicle_rss_mb"), ("watcher RSS", "watcher_rss_mb"),
                        ("pilot RSS", "pilot_rss_mb")):
        first, last = thirds([getattr(s, field) for s in samples])
        out.append(Check(f"{name} flat", last - first < max_rss_growth_mb,
                         f"{first:.1f} -> {last:.1f} MB ({last - first:+.2f} MB, limit {max_rss_growth_mb:g})"))
    step_limit = max_rate_drift if max_step_rate_drift is None else max_step_rate_drift
    for name, field, limit in (("step rate", "steps_per_s", step_limit),
                               ("vehicle CPU per step", "vehicle_cpu_us_per_step", max_rate_drift),
                               ("watcher rate", "watcher_msgs_per_s", max_rate_drift)):
        values = [getattr(s, field) for s in samples]
        first, last = thirds(values)
        drift = abs(last - first) / first if first > 0 else math.inf
        out.append(Check(f"{name} flat", drift < limit and min(values) > 0,
                         f"{first:,.1f} -> {last:,.1f} ({100 * drift:.1f} %, limit {100 * limit:g} %), "
                         f"min {min(values):,.1f}"))
    return out


# ---------------------------------------------------------------------------------------------
# The flood peer (a process of its own: ``--flood-peer PORT``)

class Flood:
    """Seeded bad datagrams, one kind at a time in FLOOD_CYCLE order; ``sent`` counts them by kind."""

    def __init__(self, seed: int):
        self.rng = random.Random(seed)
        self.mav = mavlink2.MAVLink(None, FLOOD_SYSID, 1)
        self.mav1 = mavlink1.MAVLink(None, FLOOD_SYSID, 1)
        self.sent = dict.fromkeys(FLOOD_CYCLE, 0)
        self.i = 0

    def next(self) -> tuple[str, bytes]:
        kind = FLOOD_CYCLE[self.i % len(FLOOD_CYCLE)]
        self.i += 1
        rng, mav = self.rng, self.mav
        if kind == "garbage":                        # first byte never a MAVLink magic (0xFD, 0xFE)
            data = bytes([rng.randrange(0, 0xFD)]) + rng.randbytes(rng.randrange(0, 60))
        elif kind == "truncated":
            good = wire.encode_coefficients(mav, 0, 0.0, 0.0, 0.0)
            data = good[:rng.randrange(1, len(good) - 1)]
        elif kind == "corrupt":                      # one bit flipped in the payload or the CRC
            f = bytearray(wire.encode_arm(mav, False))
            f[rng.randrange(10, len(f))] ^= 1 << rng.randrange(8)
            data = bytes(f)
        elif kind == "mavlink1":                     # a MAVLink 1 disarm: must do nothing
            data = self.mav1.command_long_encode(1, 1, wire.CMD_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0).pack(self.mav1)
        elif kind == "unknown_id":
            f = bytearray(mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav))
            f[7:10] = rng.randrange(50000, 60000).to_bytes(3, "little")
            data = bytes(f)
        elif kind == "nan_command":
            data = wire.encode_coefficients(mav, 0, math.nan, 0.0, 0.0)
        else:                                        # other_target: a valid command for sysid 7
            data = wire.encode_coefficients(mav, 0, 0.0, 0.0, 0.0, target=(OTHER_SYSID, 1))
        return kind, data


def flood_peer(port: int, rate: float, seed: int, duration_s: float) -> None:
    """Send ``rate`` datagrams/s to the vehicle until SIGINT/SIGTERM or ``duration_s``; print the
    counts (JSON) on stdout. The vehicle's answers (it is a peer once a valid frame arrived) are read
    and discarded."""
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))    # a flag, so a count is never cut in half
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setblocking(False)
    flood, addr = Flood(seed), ("127.0.0.1", port)
    burst = max(1, round(rate / FLOOD_BURSTS_PER_S))
    period = burst / rate
    received = 0
    print("flooding", flush=True)
    now = time.monotonic()
    end, next_burst = now + duration_s, now
    while not stop and now < end:
        for _ in range(burst):
            kind, data = flood.next()
            try:
                sock.sendto(data, addr)
                flood.sent[kind] += 1
            except OSError:
                pass
        while True:
            try:
                sock.recv(65535)
                received += 1
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                break
        next_burst = max(next_burst + period, time.monotonic())   # late: no catching up, the rate stays a bound
        time.sleep(max(0.0, next_burst - time.monotonic()))
        now = time.monotonic()
    print(json.dumps({"sent": flood.sent, "received": received}), flush=True)
    sock.close()


# ---------------------------------------------------------------------------------------------
# The pilot

def clip(c: float) -> float:
    """A coefficient into its range [-1, 1]."""
    return max(-1.0, min(1.0, c))


class Pilot:
    """Lockstep episodes at full speed over :class:`agent.vehicles.link.Link`, deterministic from ``seed``."""

    def __init__(self, port: int, seed: int, episode_steps: int):
        self.link = Link(port, connect_timeout_s=START_TIMEOUT_S, log=lambda text: None)
        info = self.link.connect()
        self.rng = random.Random(seed)
        self.episode_steps = episode_steps
        # hover coefficient: eq 3.34 solved for T = m g
        self.c_hover = 2.0 * (info.mass_kg * info.g_mps2 - info.T_min_N) / (info.T_max_N - info.T_min_N) - 1.0
        alpha = min(info.Mx_max_Nm / info.Ixx_kgm2, info.My_max_Nm / info.Iyy_kgm2)   # rad/s^2 per unit coefficient
        self.k_angle = OMEGA_N_RAD_S ** 2 / alpha                  # 1/rad
        self.k_rate = 2.0 * ZETA * OMEGA_N_RAD_S / alpha           # s/rad
        self.k_w = 2.0 * info.mass_kg / ((info.T_max_N - info.T_min_N) * TAU_W_S)   # s/m
        self.steps = self.resets = self.crashes = 0
        self.state = None
        self._left = 0

    def reset(self) -> None:
        r = self.rng
        u = [r.gauss(0.0, 1.0) for _ in range(3)]
        n = math.sqrt(sum(c * c for c in u)) or 1.0
        start = tuple(t + SPHERE_M * c / n for t, c in zip(TARGET_NED, u))
        self.state = self.link.reset(start, r.uniform(-math.pi, math.pi), TARGET_NED)
        self.resets += 1
        self._left = self.episode_steps

    def step(self) -> None:
        if self._left <= 0:
            self.reset()
        s, r = self.state, self.rng
        c_T = clip(self.c_hover + self.k_w * s.z_dot + r.uniform(-NOISE, NOISE))        # z_dot > 0: sinking
        c_My = clip(-(self.k_angle * s.theta + self.k_rate * s.Q) + r.uniform(-NOISE, NOISE))
        c_Mx = clip(-(self.k_angle * s.phi + self.k_rate * s.P) + r.uniform(-NOISE, NOISE))
        try:
            self.state = self.link.step(c_T, c_My, c_Mx)
        except VehicleDisarmed:                  # a crash: that command did not step; a new episode
            self.crashes += 1
            self._left = 0
            return
        self.steps += 1
        self._left -= 1

    def run_until(self, deadline: float) -> None:
        while time.monotonic() < deadline:
            self.step()


# ---------------------------------------------------------------------------------------------
# Processes and measurements

def rss_mb(pid: int | str) -> float:
    """Resident set size (MB) from /proc/PID/status VmRSS."""
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for pid {pid}")


def cpu_s(pid: int) -> float:
    """User + system CPU time (s) of a process, from /proc/PID/stat (fields 14 and 15)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()       # after the command name: field 3 onwards
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def console(script: str, module: str) -> list[str]:
    """The venv's console script (sitl-run, gcs-watch), else ``python -m module``."""
    path = Path(sys.executable).with_name(script)
    return [str(path)] if path.exists() else [sys.executable, "-m", module]


class WatcherOutput:
    """Follows the snapshot blocks gcs-watch --plain writes to its output file."""

    def __init__(self, path: Path):
        self.path = path
        self._offset = 0
        self._partial = ""
        self.blocks = 0              # snapshots printed (one "packets:" line each)
        self.frames = 0              # MAVLink frames received, from the last snapshot
        self.lines: dict[str, str] = {}   # the last line starting with each key below

    def poll(self) -> None:
        with open(self.path) as f:
            f.seek(self._offset)
            text = f.read()
            self._offset = f.tell()
        *lines, self._partial = (self._partial + text).split("\n")
        for line in lines:
            s = line.strip()
            if s.startswith("packets:"):
                self.blocks += 1
                self.frames = int(s.split()[1])
            for key in ("gcs-watch", "vehicle sequence gaps:", "flights since watching:"):
                if s.startswith(key):
                    self.lines[key] = s

    def linked(self) -> bool:
        return "link: OK" in self.lines.get("gcs-watch", "")

    def flights_started(self) -> int | None:
        m = re.search(r"(\d+) started", self.lines.get("flights since watching:", ""))
        return int(m.group(1)) if m else None


class Processes:
    """The child processes of this soak; :meth:`stop_all` ends every one still running."""

    def __init__(self):
        self.started: list[subprocess.Popen] = []

    def start(self, cmd: list[str], **kw) -> subprocess.Popen:
        p = subprocess.Popen(cmd, cwd=REPO, env=dict(os.environ, PYTHONUNBUFFERED="1"), **kw)
        self.started.append(p)
        return p

    @staticmethod
    def stop(p: subprocess.Popen, timeout: float = 10.0) -> int:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        return p.returncode

    def stop_all(self) -> None:
        for p in reversed(self.started):
            self.stop(p, 5.0)


def wait_until(cond, timeout: float, what: str, proc: subprocess.Popen | None = None) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"{what}: the process exited with status {proc.returncode}")
        if time.monotonic() > end:
            raise RuntimeError(f"{what}: not within {timeout:g} s")
        time.sleep(0.05)


def first_line(proc: subprocess.Popen, timeout: float) -> str:
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    if not ready:
        raise RuntimeError(f"no output from {proc.args} within {timeout:g} s")
    return proc.stdout.readline().strip()


# ---------------------------------------------------------------------------------------------
# The soak

def soak(a: argparse.Namespace, work: Path, out=sys.stdout) -> dict:
    """Run the soak described in the module docstring; returns everything measured (JSON-ready)."""
    log_dir = Path(a.log_dir) if a.log_dir else work / "logs"
    port = a.port or free_udp_port()
    n_samples = max(1, round(a.duration / a.sample_every))
    procs = Processes()
    err_path, watch_path = work / "sitl.err", work / "watch.out"
    bound_s = a.warmup + a.duration + 120            # the helpers end on their own after this
    interval = min(1.0, a.sample_every / WATCH_SNAPSHOTS)
    try:
        with open(err_path, "w") as err:
            vehicle = procs.start(console("sitl-run", "sitl.cli") + ["--lockstep", "--port", str(port),
                                                                      "--log-dir", str(log_dir)],
                                  stdout=subprocess.DEVNULL, stderr=err)
        pilot = Pilot(port, a.seed, a.episode_steps)          # waits for the vehicle (bounded)
        with open(watch_path, "w") as wout:
            watcher = procs.start(console("gcs-watch", "gcs_tools.watch") + [
                "--udp", str(port), "--plain", "--interval", str(interval), "--duration", str(bound_s)],
                stdout=wout, stderr=subprocess.STDOUT)
        flood = None
        if a.flood_rate > 0:
            flood = procs.start([sys.executable, str(Path(__file__).resolve()), "--flood-peer", str(port),
                                 "--flood-rate", str(a.flood_rate), "--seed", str(a.seed), "--duration", str(bound_s)],
                                stdout=subprocess.PIPE, text=True)
        watch = WatcherOutput(watch_path)
        wait_until(lambda: (watch.poll(), watch.linked())[1], START_TIMEOUT_S, "gcs-watch hearing the vehicle", watcher)
        if flood is not None and first_line(flood, START_TIMEOUT_S) != "flooding":
            raise RuntimeError("the flood peer did not start")

        print(f"soak: {a.duration:g} s at full lockstep speed after {a.warmup:g} s of warm-up, a sample every "
              f"{a.sample_every:g} s; flood {a.flood_rate:g} datagrams/s; episodes of {a.episode_steps} steps; "
              f"recording into {log_dir}; {platform.python_implementation()} {platform.python_version()}, "
              f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}, nice {os.nice(0)}", file=out)
        print("", file=out)
        print("| t (s) | vehicle RSS (MB) | watcher RSS (MB) | pilot RSS (MB) | steps/s | vehicle CPU (µs/step) "
              "| watcher msg/s | recording (MB) | load |", file=out)
        print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|", file=out, flush=True)

        pilot.run_until(time.monotonic() + a.warmup)
        watch.poll()
        t0 = last_t = time.monotonic()
        last_steps, last_blocks, last_frames, last_cpu = pilot.steps, watch.blocks, watch.frames, cpu_s(vehicle.pid)
        samples: list[Sample] = []
        for i in range(1, n_samples + 1):
            pilot.run_until(t0 + i * a.sample_every)
            now = time.monotonic()
            watch.poll()
            blocks, steps, cpu = watch.blocks - last_blocks, pilot.steps - last_steps, cpu_s(vehicle.pid)
            recorded = sum(_size(f) for f in log_dir.glob("*.mcap*"))
            s = Sample(t_s=now - t0, vehicle_rss_mb=rss_mb(vehicle.pid), watcher_rss_mb=rss_mb(watcher.pid),
                       pilot_rss_mb=rss_mb("self"), steps_per_s=steps / (now - last_t),
                       vehicle_cpu_us_per_step=1e6 * (cpu - last_cpu) / steps if steps else math.inf,
                       watcher_msgs_per_s=(watch.frames - last_frames) / (blocks * interval) if blocks else 0.0,
                       recording_mb=recorded / 1e6, load=os.getloadavg()[0])
            samples.append(s)
            print(f"| {s.t_s:.0f} | {s.vehicle_rss_mb:.1f} | {s.watcher_rss_mb:.1f} | {s.pilot_rss_mb:.1f} | "
                  f"{s.steps_per_s:,.0f} | {s.vehicle_cpu_us_per_step:.0f} | {s.watcher_msgs_per_s:,.0f} | "
                  f"{s.recording_mb:.1f} | {s.load:.1f} |", file=out, flush=True)
            last_t, last_steps, last_blocks, last_frames, last_cpu = now, pilot.steps, watch.blocks, watch.frames, cpu
        wall_s = time.monotonic() - t0

        flood_counts = None
        if flood is not None:
            procs.stop(flood)
            flood_counts = json.loads(flood.stdout.read().strip().splitlines()[-1])
        pilot.step()                 # its reply comes after every flood datagram queued before it
        final_ms = pilot.state.t_ms
        pilot.link.close()
        vehicle_rc = procs.stop(vehicle, STOP_TIMEOUT_S)
        time.sleep(2 * interval)                 # the watcher prints the shutdown announcements
        procs.stop(watcher)
        watch.poll()
    finally:
        procs.stop_all()

    summary = _SUMMARY.search(err_path.read_text())
    counts = {k: int(v) for k, v in summary.groupdict().items()} if summary else {}
    result = {"port": port, "duration_s": a.duration, "wall_s": wall_s, "flood_rate": a.flood_rate,
              "samples": [asdict(s) for s in samples], "vehicle": counts, "vehicle_rc": vehicle_rc,
              "pilot": {"steps": pilot.steps, "resets": pilot.resets, "crashes": pilot.crashes,
                        "retried": pilot.link.retried, "final_ms": final_ms},
              "flood": flood_counts, "watcher": dict(watch.lines)}
    checks = read_back(log_dir, result)
    if flood_counts is not None and counts:
        sent = flood_counts["sent"]
        expect = {"malformed": sent["garbage"] + sent["truncated"] + sent["corrupt"], "mavlink1": sent["mavlink1"],
                  "unknown_id": sent["unknown_id"], "rejected": sent["nan_command"],
                  "other_target": sent["other_target"]}
        got = {k: counts[k] for k in expect}
        checks.append(Check("flood counted by cause", got == expect,
                            f"{sum(sent.values()):,} sent; vehicle counted {got}, expected {expect}"))
    seen = watch.flights_started()
    started = counts.get("flights", pilot.resets)
    checks.append(Check("watcher saw every flight start", seen == started,
                        f"{seen} of {started}; {watch.lines.get('vehicle sequence gaps:', 'no sequence gaps')}"))
    checks += flatness_checks(samples, a.max_rss_growth_mb, a.max_rate_drift, a.max_step_rate_drift)
    result["checks"] = [c._asdict() for c in checks]
    result["passed"] = all(c.ok for c in checks)
    return result


def _size(path: Path) -> int:
    """Size of a file that may just have been renamed (.part -> .mcap at a rotation): 0 then."""
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return 0


def read_back(log_dir: Path, r: dict) -> list[Check]:
    """The recording against what the pilot sent and the vehicle counted."""
    p, v = r["pilot"], r["vehicle"]
    checks = [Check("vehicle stopped on SIGINT", r["vehicle_rc"] == 0 and bool(v),
                    f"exit status {r['vehicle_rc']}, {'summary line found' if v else 'no summary line'}")]
    files, parts = sorted(log_dir.glob("*.mcap")), sorted(log_dir.glob("*.mcap.part"))
    runs = {run_name_of(f)[0] for f in files}
    if not files or len(runs) != 1 or parts or run_files(files[0]) != files:
        checks.append(Check("recording finished", False, f"{len(files)} .mcap files of {len(runs)} runs and "
                                                         f"{len(parts)} .mcap.part files"))
        return checks
    t = time.monotonic()
    log = LogSet(files)                          # the rotated parts, in order
    per_file = [f.flights() for f in log.files]  # each part's own view (read once: the parts are large)
    flights = join_split_flights(per_file)
    n = log.message_counts
    size = sum(f.stat().st_size for f in files)
    r["recording"] = {"files": [str(f) for f in files], "bytes": size, "message_counts": n,
                      "read_s": time.monotonic() - t}
    end_ms = (log.end_ns - (log.wall_start_ns or 0)) / 1e6
    outcomes = [f.outcome for f in flights]
    extra = len(flights) - p["resets"]
    resent = sum(1 for f in flights if f.outcome == "reset" and f.end_t_s == f.start_t_s)
    split = sum(1 for fls in per_file for fl in fls if fl.outcome == "split")
    continued = sum(1 for fls in per_file for fl in fls if fl.continued)
    checks += [
        Check("recording finished", all(f.indexed and not f.truncated for f in log.files),
              f"{len(files)} files (rotated), {size / 1e6:.1f} MB, each indexed and finished: "
              f"{all(f.indexed and not f.truncated for f in log.files)}"),
        Check("split flights say so in both files", split == continued and all(
              [fl.flight for fl in a if fl.outcome == "split"] ==
              [fl.flight for fl in b if fl.continued] for a, b in zip(per_file, per_file[1:])),
              f"{split} split events, {continued} continued starts across {len(files) - 1} rotations"),
        Check("every step recorded", n.get("/vehicle/state") == p["steps"] + v.get("flights", -1)
              and v.get("steps") == p["steps"],
              f"{n.get('/vehicle/state'):,} states = {p['steps']:,} steps + {v.get('flights')} flight starts; "
              f"vehicle counted {v.get('steps', 0):,} steps"),
        # A reset whose answer came after the pilot's reply timeout is sent again and starts one more
        # flight (DESIGN: every accepted reset begins a flight); such a flight ends at once, 0 s long.
        Check("every flight recorded", len(flights) == v.get("flights") and 0 <= extra <= resent
              and outcomes.count("reset") == len(flights) - 1 - p["crashes"] and outcomes[-1:] == ["shutdown"],
              f"{len(flights)} flights ({outcomes.count('reset')} reset, {outcomes.count('crash')} crash, "
              f"last {outcomes[-1] if outcomes else '-'}) = vehicle's {v.get('flights')}; pilot reset "
              f"{p['resets']}, {extra} more by resets sent again after a timeout ({resent} flights of 0 s)"),
        Check("every datagram recorded", n.get("/mavlink/in") == v.get("rx") and n.get("/mavlink/out") == v.get("tx"),
              f"/mavlink/in {n.get('/mavlink/in'):,} of {v.get('rx', 0):,} received, /mavlink/out "
              f"{n.get('/mavlink/out'):,} of {v.get('tx', 0):,} sent ({v.get('tx_errors', 0)} send errors)"),
        Check("recording ends at the last step", round(end_ms) == p["final_ms"],
              f"last log time = sim {end_ms / 1000:.2f} s, pilot's last state {p['final_ms'] / 1000:.2f} s"),
    ]
    return checks


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=600.0, help="seconds of sampling (default 600)")
    ap.add_argument("--sample-every", type=float, default=10.0, help="seconds between samples (default 10)")
    ap.add_argument("--warmup", type=float, default=10.0, help="seconds flown before sampling starts (default 10)")
    ap.add_argument("--flood-rate", type=float, default=200.0,
                    help="flood datagrams per second (default 200; 0 = no flood)")
    ap.add_argument("--port", type=int, help="vehicle UDP port (default: a free one)")
    ap.add_argument("--log-dir", help="keep the recording there (default: a temp dir, deleted)")
    ap.add_argument("--episode-steps", type=int, default=500, help="steps between resets (default 500 = 10 s sim)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--max-rss-growth-mb", type=float, default=10.0, help="RSS growth limit, first to last third")
    ap.add_argument("--max-rate-drift", type=float, default=0.15, help="relative rate drift limit (default 0.15)")
    ap.add_argument("--max-step-rate-drift", type=float, metavar="DRIFT",
                    help="the step rate's own drift limit (default: --max-rate-drift)")
    ap.add_argument("--json", metavar="FILE", help="also write every figure and check as JSON")
    ap.add_argument("--judge", metavar="FILE", help="no soak: judge the samples of an earlier run's --json FILE "
                                                    "again with these limits (exit status 1 if a check fails)")
    ap.add_argument("--flood-peer", type=int, metavar="PORT", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.flood_peer is not None:
        flood_peer(a.flood_peer, a.flood_rate, a.seed, a.duration)
        return 0
    if a.judge is not None:
        try:
            samples = [Sample(**s) for s in json.loads(Path(a.judge).read_text())["samples"]]
        except (OSError, ValueError, KeyError, TypeError) as e:
            ap.error(f"--judge {a.judge}: not a soak's --json output ({type(e).__name__}: {e})")
        checks = [c._asdict() for c in flatness_checks(samples, a.max_rss_growth_mb, a.max_rate_drift,
                                                       a.max_step_rate_drift)]
        return print_verdict(checks)
    if a.duration <= 0 or a.sample_every <= 0 or a.warmup < 0 or a.flood_rate < 0 or a.episode_steps < 1:
        ap.error("--duration and --sample-every must be > 0, --warmup and --flood-rate >= 0, --episode-steps >= 1")
    with tempfile.TemporaryDirectory(prefix="soak-") as tmp:
        r = soak(a, Path(tmp))
    p, v = r["pilot"], r["vehicle"]
    print()
    print(f"pilot: {p['steps']:,} steps in {r['wall_s']:.0f} s of sampling (+ warm-up), {p['resets']} resets, "
          f"{p['crashes']} crashes, {p['retried']} commands resent after a reply timeout; vehicle: "
          f"{v.get('stale', 0)} stale stamps, {v.get('dropped', 0):,} datagrams dropped, {v.get('rejected', 0):,} "
          f"commands rejected, {v.get('other_target', 0):,} for another system")
    if "recording" in r:
        rec = r["recording"]
        print(f"recording: {rec['bytes'] / 1e6:.1f} MB, read back in {rec['read_s']:.1f} s; "
              + ", ".join(f"{t} {c:,}" for t, c in sorted(rec["message_counts"].items())))
    print()
    if a.json:
        Path(a.json).write_text(json.dumps(r, indent=1) + "\n")
    return print_verdict(r["checks"])


def print_verdict(checks: list[dict]) -> int:
    """One line per check, then the verdict; the exit status (1 if a check failed)."""
    for c in checks:
        print(f"{'PASS' if c['ok'] else 'FAIL'}  {c['name']}: {c['detail']}")
    passed = all(c["ok"] for c in checks)
    print(f"\nverdict: {'PASS' if passed else 'FAIL'}")
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
