"""Shared fixtures: free UDP ports, real ``sitl-run`` processes and a small pymavlink UDP client.

    def test_x(sitl):
        vehicle = sitl("--lockstep")            # a real sitl-run on a free port, temp log dir
        link = vehicle.link()                   # a pymavlink client socket, already heard a HEARTBEAT
        link.send(wire.encode_reset(link.mav, (0, 0, -10), 0.0))
        ack = link.wait("COMMAND_ACK")

Every wait is bounded; every process a test starts is stopped (SIGINT, then SIGKILL) at teardown.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sitl import wire  # first: sets MAVLINK20 before pymavlink is imported anywhere
from pymavlink.dialects.v20 import common as mavlink2
from sitl.launch import free_udp_port, sitl_command, wait_listening  # noqa: F401  (free_udp_port re-exported for the tests)

START_TIMEOUT_S = 20.0          # imports on a busy 2-core machine take a few seconds


class Link:
    """A pymavlink client on its own UDP socket, talking to one vehicle address.

    ``mav`` is a pymavlink ``MAVLink`` object (sysid 255, compid 190 by default) for the
    ``sitl.wire`` client encoders; received datagrams are parsed frame by frame.
    """

    def __init__(self, port: int, host: str = "127.0.0.1", sysid: int = 255, compid: int = 190):
        self.addr = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.mav = mavlink2.MAVLink(None, sysid, compid)
        self.mav.robust_parsing = True
        self._backlog: list = []

    def close(self) -> None:
        self.sock.close()

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def heartbeat(self) -> None:
        """A GCS HEARTBEAT: makes the vehicle serve this socket."""
        self.send(self.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(self.mav))

    def recv(self, timeout: float = 0.1) -> list:
        """Messages of the next datagram (or the backlog), [] after ``timeout`` seconds."""
        if self._backlog:
            out, self._backlog = self._backlog, []
            return out
        self.sock.settimeout(max(timeout, 1e-4))
        try:
            data, _ = self.sock.recvfrom(65535)
        except (socket.timeout, BlockingIOError):
            return []
        msgs = wire.parse_datagram(self.mav, data)             # datagrams are parsed one by one
        return [m for m in msgs if m.get_type() != "BAD_DATA"]

    def collect(self, seconds: float) -> list:
        """Every message received during ``seconds``."""
        out, end = [], time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            out += self.recv(min(left, 0.1))
        return out

    def wait(self, mtype: str, timeout: float = 2.0, cond=None):
        """The first message of type ``mtype`` (satisfying ``cond``) within ``timeout``; AssertionError if none.

        Messages received before it are dropped; those after it in the same datagram are kept.
        """
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            msgs = self.recv(min(left, 0.1))
            for i, m in enumerate(msgs):
                if m.get_type() == mtype and (cond is None or cond(m)):
                    self._backlog = msgs[i + 1:] + self._backlog
                    return m
        raise AssertionError(f"no {mtype} within {timeout} s")

    def drain(self) -> None:
        """Discard whatever is queued."""
        self._backlog = []
        while self.recv(0.001):
            pass

    def command(self, command: int, *params: float, target=(1, 1), timeout: float = 2.0):
        """COMMAND_LONG ``command`` with params (padded with zeros); returns its COMMAND_ACK."""
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(target[0], target[1], command, 0, *p).pack(self.mav))
        return self.wait("COMMAND_ACK", timeout, lambda m: m.command == command)


class SitlProcess:
    """A running ``sitl-run``: its port, log dir, output files; :meth:`stop` ends it."""

    def __init__(self, proc: subprocess.Popen, port: int, log_dir: Path, out_path: Path, err_path: Path):
        self.proc = proc
        self.port = port
        self.log_dir = log_dir
        self.out_path = out_path
        self.err_path = err_path
        self._links: list[Link] = []

    def link(self, sysid: int = 255, compid: int = 190, wait: bool = True) -> Link:
        """A new client socket; with ``wait``, it has sent a HEARTBEAT and heard the vehicle's."""
        link = Link(self.port, sysid=sysid, compid=compid)
        self._links.append(link)
        if wait:
            end = time.monotonic() + START_TIMEOUT_S
            while True:
                link.heartbeat()
                try:
                    link.wait("HEARTBEAT", 0.25)
                    break
                except AssertionError:
                    if self.proc.poll() is not None or time.monotonic() > end:
                        raise AssertionError(f"sitl-run sent no HEARTBEAT (rc {self.proc.poll()}): {self.stderr()}")
        return link

    def stderr(self) -> str:
        return self.err_path.read_text() if self.err_path.exists() else ""

    def stdout(self) -> str:
        return self.out_path.read_text() if self.out_path.exists() else ""

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Signal the process and wait for it (SIGKILL after ``timeout``); returns the exit status.
        One that had to be killed (or exits non-zero) prints its stderr, every thread's stack in it
        (sitl-run prints them on SIGUSR1 and when its own stop deadline passes), into the test's report."""
        for link in self._links:
            link.close()
        self._links = []
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.send_signal(signal.SIGUSR1)
                time.sleep(1.0)
                self.proc.kill()
                self.proc.wait(5)
        if self.proc.returncode != 0 and sig in (signal.SIGINT, signal.SIGTERM):
            print(f"sitl-run (port {self.port}) exit status {self.proc.returncode}; its stderr:\n"
                  f"{self.stderr()[-6000:]}", file=sys.stderr)
        return self.proc.returncode


class SitlLauncher:
    """Starts ``sitl-run`` processes under ``base_dir`` and stops them all in :meth:`stop_all`."""

    def __init__(self, base_dir: Path):
        self.base_dir = Path(base_dir)
        self.started: list[SitlProcess] = []

    def __call__(self, *args: str, port: int | None = None, wait: bool = True) -> SitlProcess:
        chosen = port is None and "--port" not in args and "--instance" not in args
        for _ in range(5 if chosen else 1):
            p = self._start(args, port if not chosen else free_udp_port())
            if not (chosen and wait) or self._bound(p):
                break                 # else a free port was taken before sitl-run bound it: another one
        if wait:
            p.link().close()
            p._links.pop()
        return p

    def _start(self, args, port: int | None) -> SitlProcess:
        n = len(self.started)
        log_dir = self.base_dir / f"logs{n}"
        cmd = sitl_command() + ["--log-dir", str(log_dir)]
        if "--port" in args:
            port = int(args[args.index("--port") + 1])
        elif "--instance" in args:
            port = 14550 + 10 * int(args[args.index("--instance") + 1])
        else:
            cmd += ["--port", str(port)]
        cmd += list(args)
        out_path, err_path = self.base_dir / f"sitl{n}.out", self.base_dir / f"sitl{n}.err"
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        with open(out_path, "w") as out, open(err_path, "w") as err:
            proc = subprocess.Popen(cmd, stdout=out, stderr=err, env=env)
        p = SitlProcess(proc, port, log_dir, out_path, err_path)
        self.started.append(p)
        return p

    @staticmethod
    def _bound(p: SitlProcess) -> bool:
        """False if ``p`` ended because its port was taken; else True (any other failure: link() reports it)."""
        return wait_listening(p.proc, p.stderr, START_TIMEOUT_S) != "port taken"

    def stop_all(self) -> None:
        for p in self.started:
            p.stop()


@pytest.fixture
def sitl(tmp_path):
    """Factory: ``sitl(*args, port=None, wait=True)`` starts a real sitl-run (free port, temp log dir).

    With ``wait`` it returns once the vehicle answered a HEARTBEAT (bounded). The port is
    ``port``, else the one in ``args`` (``--port``, ``--instance``), else a free one.
    """
    launcher = SitlLauncher(tmp_path)
    yield launcher
    launcher.stop_all()


@pytest.fixture(scope="module")
def sitl_module(tmp_path_factory):
    """Like ``sitl``, shared by the tests of one module (processes stop after the module)."""
    launcher = SitlLauncher(tmp_path_factory.mktemp("sitl"))
    yield launcher
    launcher.stop_all()


# -- test tiers ----------------------------------------------------------------------------------
# `pytest -m "not integration"` (make test-fast) is the edit-test loop: pure functions, in-process
# vehicles and endpoints. Tests that start processes (sitl-run, MAVProxy, MAVSDK, the CLIs, a soak,
# a training run) are marked `integration`; CI runs everything.
_PROCESS_FIXTURES = {"sitl", "sitl_module", "vehicle", "link"}
_INTEGRATION_MODULES = {"test_clients", "test_fly", "test_gcs_logs", "test_gcs_replay", "test_gcs_watch",
                        "test_import_directions", "test_robust_pilot", "test_soak", "test_train", "test_env",
                        "test_ddpg_demos"}


@pytest.fixture
def damaged_checkpoints(tmp_path):
    """A small DDPG's checkpoint and what a reader must refuse, naming the file: (good path,
    [truncated, garbage, missing], other — a torch file that is not a DDPG checkpoint)."""
    import dataclasses

    import torch

    from agent.ddpg import DDPG, DDPGConfig
    small = dataclasses.replace(DDPGConfig(), actor_hidden=(32, 32), critic_hidden=(32, 32), replay_size=2000,
                                batch_size=16)
    good = tmp_path / "good.pt"
    DDPG(5, 2, small, seed=1).save(good)
    data = good.read_bytes()
    truncated, garbage = tmp_path / "truncated.pt", tmp_path / "garbage.pt"
    truncated.write_bytes(data[: len(data) // 2])
    garbage.write_bytes(b"not a checkpoint at all" * 10)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    return good, [truncated, garbage, tmp_path / "missing.pt"], other


def pytest_collection_modifyitems(config, items):
    for item in items:
        module = item.module.__name__.rpartition(".")[2]
        if module in _INTEGRATION_MODULES or _PROCESS_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.integration)
