"""How other processes reach a vehicle: its UDP address, a free port for a new one, the command
that starts one, when a started one is listening (:func:`wait_listening`), and how a console
script ends fast (:func:`exit_without_teardown`). Shared by the vehicle's CLI, the pilot, the
ground tools, the benches and the tests; it imports nothing of the vehicle itself (DESIGN §1)."""
from __future__ import annotations

import atexit
import ctypes
import os
import shutil
import signal
import socket
import sys
import threading
import time
from pathlib import Path


def parse_address(address: str | int, default_host: str | None = "127.0.0.1") -> tuple[str, int]:
    """``PORT`` or ``HOST:PORT`` (as given to --udp, --listen, --out) -> (host, port).

    ``default_host`` None: the host is required. ValueError with a readable message otherwise.
    """
    text = str(address).strip()
    host, _, port = text.rpartition(":")
    expected = "PORT or HOST:PORT" if default_host is not None else "HOST:PORT"
    try:
        port_n = int(port)
    except ValueError:
        raise ValueError(f"expected {expected}, got {text!r}") from None
    if not 0 < port_n < 65536:
        raise ValueError(f"port must be in 1..65535, got {port_n}")
    if not host:
        if default_host is None:
            raise ValueError(f"expected {expected}, got {text!r}")
        host = default_host
    return host, port_n


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free now (for starting a vehicle on a port nobody uses)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def sitl_command() -> list[str]:
    """The command that starts a vehicle: this venv's ``sitl-run``, else one on PATH, else ``python -m sitl.cli``."""
    script = Path(sys.executable).with_name("sitl-run")
    if script.exists():
        return [str(script)]
    found = shutil.which("sitl-run")
    return [found] if found else [sys.executable, "-m", "sitl.cli"]


LISTENING = "sitl-run: udp "         # the start of sitl-run's stderr line once its socket is bound (sitl.cli)
PORT_TAKEN = "cannot bind udp"        # in its stderr error when the port is taken
FOXGLOVE_PORT = 8765                  # Foxglove's own default for a WebSocket connection: the live views'


def wait_listening(proc, stderr_text, timeout_s: float) -> str:
    """Wait (bounded) for a started ``sitl-run``: "listening", "port taken" (it ended unable to
    bind), "ended" (otherwise) or "silent" (neither within ``timeout_s``). ``stderr_text()``: what
    it has written to stderr so far."""
    deadline = time.monotonic() + timeout_s
    while True:
        ended = proc.poll() is not None
        text = stderr_text()                  # read after poll: all it wrote before it ended
        if LISTENING in text:
            return "listening"
        if ended:
            return "port taken" if PORT_TAKEN in text else "ended"
        if time.monotonic() >= deadline:
            return "silent"
        time.sleep(0.01)


def end_with_parent() -> None:
    """In a child process (Linux): SIGTERM it when the process that started it dies, even by
    SIGKILL (PR_SET_PDEATHSIG), so no vehicle outlives its pilot (agent/vehicles/spawn.py, before exec) or
    its fork server (sitl/forks.py, after fork)."""
    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)     # PR_SET_PDEATHSIG = 1


def exit_without_teardown(status: int, handlers_s: float | None = None) -> None:
    """End a console script (sitl-run, agent-fly) with ``status`` once its main() has closed what it
    opened, without the interpreter's teardown of its modules (0.1 s for sitl-run, ~0.5 s with
    torch loaded): the atexit handlers run and the streams are flushed first, as at a normal exit.
    ``handlers_s``: give the atexit handlers at most this long (sitl-run: a library's handler,
    foxglove-sdk's runtime shutdown, must not keep a vehicle that has closed its recording alive)."""
    if handlers_s is None:
        atexit._run_exitfuncs()
    else:
        handlers = threading.Thread(target=atexit._run_exitfuncs, name="atexit", daemon=True)
        handlers.start()
        handlers.join(handlers_s)
        if handlers.is_alive():
            print(f"{Path(sys.argv[0]).name}: warning: exit handlers still running after {handlers_s:g} s; "
                  "exiting without them", file=sys.stderr)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
