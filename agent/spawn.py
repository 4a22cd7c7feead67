"""Vehicles the pilot starts itself (`agent-fly --spawn N`, `agent-train --spawn N`, each Ray worker).

    with SpawnedVehicles(2, log_dir="logs") as vehicles:     # 2 × sitl-run --lockstep, free loopback ports
        fleet = Fleet.connect(vehicles.addresses, task, revive=vehicles.restart)
        ...
    print(vehicles.report())        # where their recordings went

Each vehicle is ``sitl-run --lockstep --instance i --port P --bind 127.0.0.1`` (sitl.launch's
command: this environment's ``sitl-run``), P a free UDP port chosen here; its stderr goes to
``LOG_DIR/sitl-spawned-i<i>-p<P>.log`` (P: two pilots may share a log directory), where it
names its recording; :meth:`SpawnedVehicles.recordings` reads the names there.
:meth:`SpawnedVehicles.stop` (also at exit) sends SIGINT, so each finishes its MCAP recording,
and kills one that does not end within ``stop_timeout_s``.
Only the processes started here are signalled.
"""
from __future__ import annotations

import atexit
import ctypes
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from sitl.launch import free_udp_port, sitl_command


def _end_with_parent() -> None:
    """In the child, before exec (Linux): SIGTERM it when the pilot dies, even by SIGKILL (a Ray
    worker killed by Ray), so no vehicle outlives the process that started it."""
    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)     # PR_SET_PDEATHSIG = 1


class SpawnedVehicles:
    """``n`` sitl-run --lockstep processes on free loopback ports (module docstring)."""

    def __init__(self, n: int, log_dir: str | Path = "logs", record: bool = True, stop_timeout_s: float = 10.0,
                 ports: list[int] | None = None):
        if n < 1:
            raise ValueError(f"--spawn: must be >= 1, got {n}")
        if ports is not None and len(ports) != n:
            raise ValueError(f"{n} vehicles, {len(ports)} ports")
        self.n, self.log_dir, self.record = n, Path(log_dir), record
        self.stop_timeout_s = stop_timeout_s
        self.ports: list[int] = list(ports or [])      # none given: free ones, chosen at start()
        self.procs: list[subprocess.Popen | None] = [None] * n
        self._stopped = False

    @property
    def addresses(self) -> list[str]:
        return [f"127.0.0.1:{p}" for p in self.ports]

    def start(self) -> "SpawnedVehicles":
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.ports = self.ports or [free_udp_port() for _ in range(self.n)]
        for i in range(self.n):
            self._start(i)
        atexit.register(self.stop)
        return self

    def _start(self, i: int) -> None:
        cmd = sitl_command() + ["--lockstep", "--instance", str(i), "--port", str(self.ports[i]),
                                "--bind", "127.0.0.1", "--log-dir", str(self.log_dir)]
        if not self.record:
            cmd.append("--no-record")
        with open(self.stderr_path(i), "a") as err:
            self.procs[i] = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                                             env=dict(os.environ, PYTHONUNBUFFERED="1"),
                                             preexec_fn=_end_with_parent if sys.platform == "linux" else None)

    def stderr_path(self, i: int) -> Path:
        return self.log_dir / f"sitl-spawned-i{i}-p{self.ports[i]}.log"

    def restart(self, i: int) -> bool:
        """Start vehicle ``i`` again on its port if its process has ended (Fleet's ``revive``); True if it did."""
        proc = self.procs[i]
        if proc is None or proc.poll() is None:
            return False
        self._start(i)
        return True

    def stderr_tail(self, i: int, lines: int = 3) -> str:
        path = self.stderr_path(i)
        return " | ".join(path.read_text().strip().splitlines()[-lines:]) if path.exists() else ""

    def stop(self) -> None:
        """SIGINT each process started here (each finishes its recording), then wait; SIGKILL one
        that does not end within ``stop_timeout_s``. Idempotent."""
        if self._stopped:
            return
        self._stopped = True
        running = [p for p in self.procs if p is not None and p.poll() is None]
        for p in running:
            p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + self.stop_timeout_s
        for p in running:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)

    def recordings(self) -> list[Path]:
        """The MCAP recordings these vehicles wrote: each names its file on stderr ("recording into
        DIR/NAME.mcap", once per start, a restart included); NAME.mcap and its rotated parts NAME.pNNNN.mcap."""
        if not self.record:
            return []
        found = []
        for i in range(self.n):
            path = self.stderr_path(i)
            text = path.read_text(errors="replace") if path.exists() else ""
            for named in re.findall(r"recording into (\S+?\.mcap)(?:,|$)", text, flags=re.M):
                base = Path(named).with_suffix("")
                part = re.compile(re.escape(base.name) + r"(\.p\d{4})?\.mcap")
                found += [p for p in base.parent.glob(f"{base.name}*.mcap") if part.fullmatch(p.name)]
        return sorted(set(found))

    def report(self) -> str:
        """One line: what was stopped and where the recordings went."""
        recs = self.recordings()
        where = (f"recordings: {', '.join(map(str, recs))}" if recs else
                 "not recorded" if not self.record else f"no recording found in {self.log_dir}")
        return f"stopped {self.n} spawned vehicle{'s' if self.n != 1 else ''}; {where}"

    def __enter__(self) -> "SpawnedVehicles":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
