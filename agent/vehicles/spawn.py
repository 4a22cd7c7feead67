"""Vehicles the pilot starts itself (`agent-fly --spawn N`, `agent-train --spawn N`, each Ray worker).

    with SpawnedVehicles(16, log_dir="logs") as vehicles:    # one sitl-run --lockstep --vehicles 16
        fleet = Fleet.connect(vehicles.addresses, task, n=vehicles.n, revive=vehicles.restart)
        ...
    print(vehicles.report())        # where their recordings went

By default the N vehicles are one ``sitl-run --lockstep --vehicles N --port P --bind 127.0.0.1``
(sitl.launch's command: this environment's ``sitl-run``): N MAVLink systems (sysids 1..N) on one
free loopback port P chosen here, stepped together (DESIGN §3). ``per_process=True`` starts one
``sitl-run --lockstep --instance i --port P_i`` per vehicle instead, each on its own free port
(the layout of N machines, or of a comparison). ``--config FILE`` goes to each process when given
(``--spawn-config``: e.g. the vehicle a policy was trained on).

:meth:`SpawnedVehicles.start` returns once each process says it is listening (a port taken
between choosing and binding it, by another process's socket, is chosen again), or raises
:class:`SpawnError` with the process's last words. Its stderr goes to
``LOG_DIR/sitl-spawned-i<k>-p<P>.log`` (k: the process, P: its port: two pilots may share a log
directory), where it names its recordings (one per vehicle); :meth:`SpawnedVehicles.recordings`
reads the names there. :meth:`SpawnedVehicles.restart` starts a process that ended again, with all
its vehicles (``Fleet``'s ``revive``). :meth:`SpawnedVehicles.stop` (also at exit) sends SIGINT,
so each finishes its MCAP recordings, and kills one that does not end within ``stop_timeout_s``.
Only the processes started here are signalled.

With ``per_process`` and N > 1 on Linux the processes are forks of one ``python -m sitl.forks``
(sitl/forks.py: the vehicle's modules imported once, not N times beside the pilot's own start);
each is still one process with its own port, log and recording, signalled and restarted one by
one as above.
"""
from __future__ import annotations

import atexit
import json
import os
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

from agent.vehicles.errors import LinkError
from sitl.launch import end_with_parent, free_udp_port, sitl_command, wait_listening


class SpawnError(LinkError):
    """A spawned vehicle ended, or did not say it was listening, before it was ready (a LinkError:
    the pilot has no vehicle to talk to)."""


class _ForkServer:
    """``python -m sitl.forks`` (sitl/forks.py): :meth:`fork` asks it for a vehicle, answered at once
    by a :class:`_Forked` whose pid is read when first needed (the server may still be importing)."""

    def __init__(self, stderr_path: Path, env: dict):
        with open(stderr_path, "a") as err:          # its own words (an import error) go to vehicle 0's log
            self.proc = subprocess.Popen([sys.executable, "-m", "sitl.forks"], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, stderr=err, env=env, bufsize=0,
                                         preexec_fn=end_with_parent if sys.platform == "linux" else None)
        self._pending: list[_Forked] = []             # asked for, pid not read yet (replies come in order)
        self.exits: dict[int, int] = {}               # pid -> exit status, as the server reaped them
        self._buf = b""

    def fork(self, argv: list[str], stderr_path: Path) -> "_Forked":
        forked = _Forked(self)
        try:
            self.proc.stdin.write((json.dumps({"argv": argv, "stderr": str(stderr_path)}) + "\n").encode())
        except OSError:                               # the server has ended: never forked
            forked._pid = -1
            return forked
        self._pending.append(forked)
        return forked

    def read(self, timeout_s: float) -> bool:
        """Read what the server has said within ``timeout_s`` (pids, exits); False if it has ended."""
        ready, _, _ = select.select([self.proc.stdout], [], [], max(0.0, timeout_s))
        if not ready:
            return True
        chunk = os.read(self.proc.stdout.fileno(), 65536)
        if not chunk:
            for forked in self._pending:              # never forked: the server ended first
                forked._pid = -1
            self._pending.clear()
            return False
        self._buf += chunk
        *lines, self._buf = self._buf.split(b"\n")
        for line in lines:
            said = json.loads(line)
            if "exited" in said:
                self.exits[said["exited"]] = said["status"]
            elif self._pending:
                forked = self._pending.pop(0)
                forked._pid = said.get("pid", -1)      # {"error": ...}: a request it could not read
        return True

    def close(self, timeout_s: float = 5.0) -> None:
        """End the server (its stdin closed) once its vehicles are stopped; SIGKILL if it lingers."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
        self.proc.stdout.close()


class _Forked:
    """A vehicle forked by :class:`_ForkServer`, with the part of ``subprocess.Popen`` the spawner
    uses (pid, poll, wait, send_signal, kill, returncode). Not a child of the pilot: its end is seen
    through a pidfd, its exit status is the one the server reports (-1 if it never reported it)."""

    def __init__(self, server: _ForkServer):
        self._server = server
        self._pid: int | None = None                  # None until the server's reply is read
        self.returncode: int | None = None
        self._pidfd: int | None = None

    @property
    def pid(self) -> int:
        """The vehicle's pid (waits, bounded, for the server's reply); -1 if it was never forked."""
        if self._pid is None:
            self._resolve()
        return self._pid

    def _resolve(self, timeout_s: float = 30.0) -> None:
        """Read the pid (bounded) and open its pidfd; a vehicle never forked has pid -1, returncode -1."""
        deadline = time.monotonic() + timeout_s
        while self._pid is None:
            alive = self._server.read(min(0.1, max(0.0, deadline - time.monotonic())))
            if self._pid is None and (not alive or time.monotonic() > deadline):
                self._pid = -1
        if self._pid == -1:
            self.returncode = -1
        elif self._pidfd is None and self.returncode is None:
            try:
                self._pidfd = os.pidfd_open(self._pid)
            except ProcessLookupError:                # ended (and reaped) already
                self._ended()

    def _ended(self) -> None:
        deadline = time.monotonic() + 0.5             # the server reports the exit right after it
        while self._pid not in self._server.exits and time.monotonic() < deadline:
            if not self._server.read(0.05):
                break
        self.returncode = self._server.exits.get(self._pid, -1)
        if self._pidfd is not None:
            os.close(self._pidfd)
            self._pidfd = None

    def poll(self) -> int | None:
        if self.returncode is None:
            self._resolve()
        if self.returncode is None and select.select([self._pidfd], [], [], 0)[0]:
            self._ended()
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                raise subprocess.TimeoutExpired(f"vehicle pid {self.pid}", timeout)
            select.select([self._pidfd], [], [], 0.1 if left is None else min(0.1, left))
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            try:
                signal.pidfd_send_signal(self._pidfd, sig)   # by pidfd: never a recycled pid
            except ProcessLookupError:                   # it ended since poll(), as Popen.send_signal allows
                pass

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class SpawnedVehicles:
    """``n`` lockstep vehicles in one sitl-run, or one sitl-run each (``per_process``), on free
    loopback ports (module docstring). ``ports``: the ports to use instead (one per process)."""

    def __init__(self, n: int, log_dir: str | Path = "logs", record: bool = True, stop_timeout_s: float = 10.0,
                 ports: list[int] | None = None, ready_timeout_s: float = 30.0, config: str | Path | None = None,
                 per_process: bool = False):
        if n < 1:
            raise ValueError(f"--spawn: must be >= 1, got {n}")
        self.n, self.per_process = n, per_process
        self.processes = n if per_process else 1
        if ports is not None and len(ports) != self.processes:
            raise ValueError(f"{self.processes} processes, {len(ports)} ports")
        self.log_dir, self.record = Path(log_dir), record
        self.config = None if config is None else Path(config)     # sitl-run --config FILE for each process
        self.stop_timeout_s, self.ready_timeout_s = stop_timeout_s, ready_timeout_s
        self._choose_ports = ports is None
        self.ports: list[int] = list(ports or [])      # one per process; none given: free ones, chosen at start()
        self.procs: list[subprocess.Popen | None] = [None] * self.processes
        self._log_offsets = [0] * self.processes       # where each one's latest start begins in its stderr log
        self._forks: _ForkServer | None = None         # per process, N > 1 on Linux: the processes are its forks
        self._stopped = False

    @property
    def addresses(self) -> list[str]:
        """Where the vehicles listen: one address per process."""
        return [f"127.0.0.1:{p}" for p in self.ports]

    def process_of(self, i: int) -> int:
        """The process that runs vehicle ``i``."""
        return i if self.per_process else 0

    def start(self) -> "SpawnedVehicles":
        """Start the vehicles and wait (bounded) until each process is listening; SpawnError if one cannot start."""
        return self.launch().wait_ready()

    def launch(self) -> "SpawnedVehicles":
        """Start the processes and return at once (the caller does other work, then :meth:`wait_ready`)."""
        try:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise SpawnError(f"cannot keep the spawned vehicles' logs in {self.log_dir}: {e.strerror or e}") from None
        if self._choose_ports:
            self.ports = self._free_ports(self.processes)
        atexit.register(self.stop)
        if self.processes > 1 and sys.platform == "linux":
            self._forks = _ForkServer(self.stderr_path(0), self._env())
        for k in range(self.processes):
            self._start(k)
        return self

    def wait_ready(self) -> "SpawnedVehicles":
        """Wait (bounded) until each launched process is listening; one whose free port was taken
        before it bound it starts again on another; SpawnError if one cannot start."""
        for k in range(self.processes):
            tries = 5 if self._choose_ports else 1
            while not self._wait_ready(k):            # its port was taken before it bound it
                tries -= 1
                if tries == 0:
                    self._fail(k, "ended")
                self.ports[k] = self._free_ports(1, taken=self.ports)[0]
                self._start(k)
        return self

    @staticmethod
    def _free_ports(n: int, taken=()) -> list[int]:
        ports: list[int] = []
        while len(ports) < n:                 # the kernel may hand out a just-released port again
            port = free_udp_port()
            if port not in ports and port not in taken:
                ports.append(port)
        return ports

    def _wait_ready(self, k: int) -> bool:
        """Wait until process ``k`` is listening (True) or ends because its port was taken (False);
        SpawnError if it ends otherwise or says nothing within ``ready_timeout_s``."""
        said = wait_listening(self.procs[k], lambda: self._latest_log(k), self.ready_timeout_s)
        if said == "ended":
            self._fail(k, "ended")
        if said == "silent":
            self._fail(k, f"did not say it was listening within {self.ready_timeout_s:g} s")
        return said == "listening"

    def _fail(self, k: int, what: str) -> None:
        self.stop()
        who = f"spawned vehicle {k}" if self.per_process else f"spawned sitl-run --vehicles {self.n}"
        raise SpawnError(f"{who} (port {self.ports[k]}) {what}: {self.stderr_tail(k) or 'no output'}")

    def _latest_log(self, k: int) -> str:
        try:
            with open(self.stderr_path(k), "rb") as f:
                f.seek(self._log_offsets[k])
                return f.read().decode(errors="replace")
        except FileNotFoundError:
            return ""

    def _start(self, k: int) -> None:
        who = ["--instance", str(k)] if self.per_process else ["--vehicles", str(self.n)]
        args = ["--lockstep", *who, "--port", str(self.ports[k]), "--bind", "127.0.0.1", "--log-dir", str(self.log_dir)]
        if not self.record:
            args.append("--no-record")
        if self.config is not None:
            args += ["--config", str(self.config)]
        path = self.stderr_path(k)
        self._log_offsets[k] = path.stat().st_size if path.exists() else 0
        if self._forks is not None and self._forks.proc.poll() is None:
            self.procs[k] = self._forks.fork(args, path)
            return
        with open(path, "a") as err:
            self.procs[k] = subprocess.Popen(sitl_command() + args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                             stderr=err, env=self._env(),
                                             preexec_fn=end_with_parent if sys.platform == "linux" else None)

    @staticmethod
    def _env() -> dict:
        return dict(os.environ, PYTHONUNBUFFERED="1")

    def stderr_path(self, k: int) -> Path:
        """Process ``k``'s stderr log."""
        return self.log_dir / f"sitl-spawned-i{k}-p{self.ports[k]}.log"

    def restart(self, i: int) -> bool:
        """Start the process of vehicle ``i`` again on its port if it has ended, with all its
        vehicles (Fleet's ``revive``); True if it did (False: it runs, another vehicle of it revived it)."""
        k = self.process_of(i)
        proc = self.procs[k]
        if proc is None or proc.poll() is None:
            return False
        self._start(k)
        return True

    def describe(self) -> str:
        """What was started, for the user: how many, where."""
        if not self.per_process:
            return f"sitl-run --lockstep --vehicles {self.n} at {self.addresses[0]}"
        return f"{self.n} sitl-run --lockstep at {', '.join(self.addresses)}"

    def stderr_tails(self) -> str:
        """The last words of each process that said any (for an error message)."""
        return "; ".join(f"process {k}: {t}" for k in range(self.processes) if (t := self.stderr_tail(k)))

    def stderr_tail(self, k: int, lines: int = 3) -> str:
        path = self.stderr_path(k)
        return " | ".join(path.read_text().strip().splitlines()[-lines:]) if path.exists() else ""

    def stop(self) -> None:
        """SIGINT each process started here (each finishes its recordings), then wait; SIGKILL one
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
        if self._forks is not None:
            self._forks.close()

    def recordings(self) -> list[Path]:
        """The MCAP recordings these vehicles wrote: each process names its first on stderr
        ("recording into DIR/NAME.mcap", "... and K more" for the other vehicles of a process:
        NAME's -s<SYSID> part counts up), once per start, a restart included; each with its rotated
        parts NAME.pNNNN.mcap."""
        if not self.record:
            return []
        found = []
        for k in range(self.processes):
            path = self.stderr_path(k)
            text = path.read_text(errors="replace") if path.exists() else ""
            for named, more in re.findall(r"recording into (\S+?\.mcap)(?: and (\d+) more)?(?:,|$)", text, flags=re.M):
                base = Path(named).with_suffix("")
                stem = re.sub(r"-s\d{3}$", "", base.name) if more else base.name
                sysid = r"-s\d{3}" if more else ""
                part = re.compile(re.escape(stem) + sysid + r"(\.p\d{4})?\.mcap")
                found += [p for p in base.parent.glob(f"{stem}*.mcap") if part.fullmatch(p.name)]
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
