"""Shared fixtures: the test tiers, free ports, real ``sitl-run`` processes, other commands, and one
pymavlink UDP client (:class:`MavClient`).

    def test_x(sitl):
        vehicle = sitl("--lockstep")            # a real sitl-run on a free port, temp log dir
        client = vehicle.link()                 # a MavClient that has already heard a HEARTBEAT
        client.send(wire.encode_reset(client.mav, (0, 0, -10), 0.0))
        ack = client.wait("COMMAND_ACK")

Tiers: a test that starts a process or opens an internet socket is an integration test, and is
marked ``integration`` at collection because it uses a fixture made with :func:`integration_fixture`
(here: ``sitl``, ``sitl_module``, ``processes``, ``processes_module``, ``run_fly``, ``free_port``,
``taken_tcp_port``, ``mav_client``, ``link``; a test module may make its own), or because it is
marked so itself. ``make test-fast`` (``-m "not integration"``) leaves those out, and every other
test runs under a guard that fails it if it opens an AF_INET/AF_INET6 socket or starts a process
anyway, so none slips into the fast tier.

Every wait is bounded; every process a test starts is stopped (SIGINT, then SIGKILL) at teardown.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from sitl import wire  # first: sets MAVLINK20 before pymavlink is imported anywhere
from pymavlink.dialects.v20 import common as mavlink2
from sitl.launch import free_udp_port, sitl_command, wait_listening  # noqa: F401  (free_udp_port re-exported for the tests)

BIN = Path(sys.executable).parent          # this venv's console scripts (sitl-run, gcs-watch, log-info, ...)
START_TIMEOUT_S = 20.0          # imports on a busy 2-core machine take a few seconds


# -- test tiers ----------------------------------------------------------------------------------
# `pytest -m "not integration"` (make test-fast) is the edit-test loop: pure functions and in-process
# objects that need no network. A test is an integration test when it starts a process or opens an
# internet socket; which it does is known from the fixtures it uses (their whole closure), so the
# tier follows from the code, and the guard below catches a test that does either without saying so.

def integration_fixture(function=None, **kwargs):
    """``pytest.fixture`` for a fixture that starts processes or opens internet sockets: every test
    that uses it, directly or through other fixtures, is marked ``integration``."""
    def make(f):
        f.integration = True
        return pytest.fixture(f, **kwargs)
    return make(function) if function is not None else make


def pytest_collection_modifyitems(config, items):
    for item in items:
        defs = getattr(item, "_fixtureinfo", None)
        if defs is not None and any(getattr(ds[-1].func, "integration", False)     # [-1]: the one in force
                                    for ds in defs.name2fixturedefs.values()):
            item.add_marker(pytest.mark.integration)


_INTERNET = (socket.AF_INET, socket.AF_INET6)
_SPAWNERS = ("fork", "forkpty", "posix_spawn", "posix_spawnp", "system")   # os.* (subprocess: fork_exec)


@pytest.fixture(autouse=True)
def _no_process_or_socket_outside_the_integration_tier(request, monkeypatch):
    """In a test not marked ``integration``: creating an AF_INET/AF_INET6 socket or starting a process
    (subprocess, multiprocessing, os.fork/posix_spawn/system) fails the test, and nothing is started.
    Threads that were running before the test began (a module fixture's, a library's) are left alone;
    the test's own threads are checked too, and what they tried fails the test once its call returns
    (an exception in a thread alone would only be a warning)."""
    if request.node.get_closest_marker("integration"):
        yield
        return
    import _posixsubprocess
    earlier = set(threading.enumerate()) - {threading.main_thread()}
    tried: list[str] = []
    request.node._tried_in_threads = tried          # read by pytest_runtest_call below

    def refuse(what: str) -> bool:
        if threading.current_thread() in earlier:
            return False
        if threading.current_thread() is not threading.main_thread():
            tried.append(what)
        pytest.fail(f"{request.node.nodeid} {what}: it belongs in the integration tier. Use a fixture made "
                    f"with conftest.integration_fixture (sitl, processes, free_port, mav_client, link, ...) "
                    f"or mark the test integration", pytrace=False)

    socket_init = socket.socket.__init__

    def guarded_socket_init(self, family=-1, type=-1, proto=-1, fileno=None):
        if fileno is None and (socket.AF_INET if family == -1 else family) in _INTERNET:
            refuse(f"opens a socket ({socket.AddressFamily(socket.AF_INET if family == -1 else family).name})")
        socket_init(self, family, type, proto, fileno)

    def guarded(name, original):
        def call(*args, **kwargs):
            refuse(f"starts a process ({name})")
            return original(*args, **kwargs)
        return call

    monkeypatch.setattr(socket.socket, "__init__", guarded_socket_init)
    monkeypatch.setattr(_posixsubprocess, "fork_exec", guarded("fork_exec", _posixsubprocess.fork_exec))
    if getattr(subprocess, "_fork_exec", None) is not None:              # subprocess's own reference to it
        monkeypatch.setattr(subprocess, "_fork_exec", guarded("subprocess", subprocess._fork_exec))
    for name in _SPAWNERS:
        if hasattr(os, name):
            monkeypatch.setattr(os, name, guarded(f"os.{name}", getattr(os, name)))
    yield
    if tried:                                        # tried by a thread after the test's call returned
        pytest.fail(_thread_tried(request.node.nodeid, tried), pytrace=False)


def _thread_tried(nodeid: str, tried: list[str]) -> str:
    return f"{nodeid}: a thread it started {'; '.join(tried)}: it belongs in the integration tier"


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    """Fails the call of a test whose threads opened a socket or started a process (see the guard)."""
    result = yield
    tried = getattr(item, "_tried_in_threads", None)
    if tried:
        message = _thread_tried(item.nodeid, tried)
        tried.clear()
        pytest.fail(message, pytrace=False)
    return result


class MavClient:
    """The tests' MAVLink client: a pymavlink parser on its own UDP socket, talking to one vehicle address
    (the pilot's own client is agent.vehicles.link.Link; this one sends and checks raw frames).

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

    def _datagram(self, timeout: float) -> list | None:
        """Messages of the next datagram (BAD_DATA left out); None if none came within ``timeout`` s."""
        self.sock.settimeout(timeout)
        try:
            data, _ = self.sock.recvfrom(65535)
        except (socket.timeout, BlockingIOError):
            return None
        msgs = wire.parse_datagram(self.mav, data)             # datagrams are parsed one by one
        return [m for m in msgs if m.get_type() != "BAD_DATA"]

    def recv(self, timeout: float = 0.1) -> list:
        """Messages of the next datagram (or the backlog), [] after ``timeout`` seconds."""
        if self._backlog:
            out, self._backlog = self._backlog, []
            return out
        return self._datagram(max(timeout, 1e-4)) or []

    def queued(self) -> list:
        """The backlog and every datagram already received, without waiting."""
        out, self._backlog = self._backlog, []
        while (msgs := self._datagram(0.0)) is not None:
            out += msgs
        return out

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

    def reset(self, start, yaw: float = 0.0, target=None, timeout: float = 2.0):
        """Teleport (MAV_CMD_RESET, DESIGN §3) to ``start`` at rest; the first LOCAL_POSITION_NED after
        its accepted COMMAND_ACK (what was queued before is dropped)."""
        self.drain()
        self.send(wire.encode_reset(self.mav, start, yaw, target))
        self.wait("COMMAND_ACK", timeout, lambda m: m.command == wire.MAV_CMD_RESET and m.result == wire.Result.ACCEPTED)
        return self.wait("LOCAL_POSITION_NED", timeout)

    def step(self, t_ms: int, c_T: float, c_My: float, c_Mx: float, period_ms: int = 20, timeout: float = 2.0):
        """One lockstep command stamped ``t_ms`` (the last state's time); the LOCAL_POSITION_NED of the
        step it caused (``t_ms + period_ms``: the shipped 20 ms control period)."""
        self.send(wire.encode_coefficients(self.mav, t_ms, c_T, c_My, c_Mx))
        return self.wait("LOCAL_POSITION_NED", timeout, lambda m: m.time_boot_ms == t_ms + period_ms)

    def fly(self, start, yaw, target, commands, before_step=None) -> list:
        """:meth:`reset`, then one lockstep :meth:`step` per (c_T, c_My, c_Mx) of ``commands``
        (``before_step(i)`` first, if given); the LOCAL_POSITION_NED replies of the steps."""
        pos, replies = self.reset(start, yaw, target), []
        for i, c in enumerate(commands):
            if before_step is not None:
                before_step(i)
            pos = self.step(pos.time_boot_ms, *c)
            replies.append(pos)
        return replies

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
        self._links: list[MavClient] = []

    def link(self, sysid: int = 255, compid: int = 190, wait: bool = True) -> MavClient:
        """A new client socket; with ``wait``, it has sent a HEARTBEAT and heard the vehicle's."""
        link = MavClient(self.port, sysid=sysid, compid=compid)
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


@integration_fixture
def sitl(tmp_path):
    """Factory: ``sitl(*args, port=None, wait=True)`` starts a real sitl-run (free port, temp log dir).

    With ``wait`` it returns once the vehicle answered a HEARTBEAT (bounded). The port is
    ``port``, else the one in ``args`` (``--port``, ``--instance``), else a free one.
    """
    launcher = SitlLauncher(tmp_path)
    yield launcher
    launcher.stop_all()


@integration_fixture(scope="module")
def sitl_module(tmp_path_factory):
    """Like ``sitl``, shared by the tests of one module (processes stop after the module)."""
    launcher = SitlLauncher(tmp_path_factory.mktemp("sitl"))
    yield launcher
    launcher.stop_all()


def td_error(agent, batch) -> float:
    """Mean squared TD error of ``agent``'s critic on replay rows ``batch`` (obs, act, rew, next_obs, done,
    discount, ...) against the agent's own target networks: y = r + γ^m (1 − done) Q'(s', μ'(s'))
    (eq 2.31, agent.target_q; γ^m per n-step row)."""
    import torch
    obs, act, rew, next_obs, done, discount = (torch.as_tensor(x) for x in batch[:6])
    with torch.no_grad():
        y = rew + discount * (1.0 - done) * agent.target_q(next_obs[None])[0]
        return float(torch.mean((agent.critic(obs, act)[0] - y) ** 2))          # critic 1


@pytest.fixture
def damaged_checkpoints(tmp_path):
    """A small DDPG's checkpoint and what a reader must refuse, naming the file: (good path,
    [truncated, garbage, missing], other — a torch file that is not a DDPG checkpoint)."""
    import dataclasses

    import torch

    from agent.learner.config import DDPGConfig
    from agent.learner.ddpg import DDPG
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


class Processes:
    """Commands a test runs: :meth:`run` waits for one (bounded), :meth:`start` returns a running one;
    whatever is still running at teardown is killed."""

    def __init__(self):
        self.started: list[subprocess.Popen] = []

    def run(self, *argv, timeout: float = 60.0, **kwargs) -> subprocess.CompletedProcess:
        """``argv`` (each item str()-ed) to its end within ``timeout`` s; output captured as text unless
        ``stdout``/``stderr`` say otherwise."""
        if "stdout" not in kwargs and "stderr" not in kwargs:
            kwargs["capture_output"] = True
        kwargs.setdefault("text", True)
        kwargs.setdefault("env", dict(os.environ, PYTHONUNBUFFERED="1"))
        return subprocess.run([str(a) for a in argv], timeout=timeout, **kwargs)

    def module(self, name: str, *args, timeout: float = 240.0, **kwargs) -> subprocess.CompletedProcess:
        """``python -m name args`` (agent.cli.fly, agent.cli.train, ...)."""
        return self.run(sys.executable, "-m", name, *args, timeout=timeout, **kwargs)

    def tool(self, name: str, *args, timeout: float = 60.0, **kwargs) -> subprocess.CompletedProcess:
        """The installed console script ``name`` (log-info, log-replay, gcs-watch, ...)."""
        return self.run(BIN / name, *args, timeout=timeout, **kwargs)

    def start(self, *argv, **kwargs) -> subprocess.Popen:
        kwargs.setdefault("env", dict(os.environ, PYTHONUNBUFFERED="1"))
        proc = subprocess.Popen([str(a) for a in argv], **kwargs)
        self.started.append(proc)
        return proc

    def stop_all(self) -> None:
        for proc in self.started:
            if proc.poll() is None:
                proc.kill()
            proc.wait(10)


@integration_fixture
def processes():
    """:class:`Processes` of one test."""
    p = Processes()
    yield p
    p.stop_all()


@integration_fixture(scope="module")
def processes_module():
    """:class:`Processes` shared by the tests of one module (for module fixtures)."""
    p = Processes()
    yield p
    p.stop_all()


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that is free now (for a live view's WebSocket server)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@integration_fixture(scope="session")
def free_port():
    """``free_port()``: a UDP port on 127.0.0.1 free now; ``free_port("tcp")``: a TCP one."""
    def pick(kind: str = "udp") -> int:
        if kind not in ("udp", "tcp"):
            raise ValueError(f"kind must be 'udp' or 'tcp', got {kind!r}")
        return free_udp_port() if kind == "udp" else free_tcp_port()
    return pick


@integration_fixture
def taken_tcp_port():
    """A TCP port on 127.0.0.1 that a listening socket holds for the test (a busy live-view port)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as blocker:
        blocker.bind(("127.0.0.1", 0))
        blocker.listen()
        yield blocker.getsockname()[1]


@integration_fixture
def mav_client():
    """``mav_client(port, sysid=255, compid=190)``: a :class:`MavClient` to 127.0.0.1:port, closed at teardown."""
    made: list[MavClient] = []

    def make(port: int, sysid: int = 255, compid: int = 190) -> MavClient:
        made.append(MavClient(port, sysid=sysid, compid=compid))
        return made[-1]
    yield make
    for c in made:
        c.close()


@integration_fixture
def run_fly(processes):
    """``run_fly(*args, timeout=240)``: ``agent-fly args`` (python -m agent.cli.fly) run to its end."""
    return lambda *args, timeout=240.0: processes.module("agent.cli.fly", *args, timeout=timeout)


@integration_fixture(scope="module")
def link(sitl_module):
    """The pilot's own link (agent.vehicles.link.Link), connected to a ``sitl-run --lockstep --no-record``
    shared by the module's tests."""
    from agent.vehicles.link import Link
    vehicle = sitl_module("--lockstep", "--no-record")
    lk = Link(vehicle.port, reply_timeout_s=0.3, connect_timeout_s=10)
    lk.connect()
    yield lk
    lk.close()
