"""A fork server for vehicles: one interpreter imports sitl-run once, then forks a vehicle per request.

    python -m sitl.forks            # what agent/vehicles/spawn.py starts for --spawn N (N > 1), on Linux

A ``sitl-run`` spends ~0.4 s of CPU importing (pymavlink's dialect, yaml, mcap, the vehicle) before
it binds its port; N spawned vehicles spent N times that beside the pilot's own start on the same
cores. Here the import happens once and each vehicle is a fork of the imported interpreter running
``sitl.cli.main(argv)``: the same program, the same arguments, the same exit. Before its first fork
the server also reads what every vehicle's start reads the same way (``cli.preload``: the shipped
configs) and moves its objects out of the collector's reach (``gc.freeze``: a vehicle's
collections then never touch, and so never copy, the inherited pages).

Protocol, one JSON object per line. Requests on stdin: ``{"argv": [...], "stderr": PATH}`` (the
sitl-run arguments; the file its stderr is appended to). Replies on stdout, in request order:
``{"pid": N}``; and, whenever a vehicle ends, ``{"exited": N, "status": S}`` (S as
``subprocess.Popen.returncode``: negative for a signal). When its stdin ends (the pilot closed
it, or died) the server sends SIGTERM to the vehicles still running, waits for them (SIGKILL after
STOP_TIMEOUT_S) and ends; killed outright, its vehicles get SIGTERM from the kernel (Linux
PR_SET_PDEATHSIG). Either way each finishes its recording and stops, as a ``sitl-run`` started by a
pilot that dies does. SIGINT is ignored here: the pilot stops the vehicles itself, then closes stdin.
"""
from __future__ import annotations

import gc
import json
import os
import signal
import sys
import time
import traceback

from sitl import cli
from sitl.launch import end_with_parent

STOP_TIMEOUT_S = 10.0
_children: set[int] = set()                            # forked, not reaped yet


def _say(obj: dict) -> None:
    os.write(1, (json.dumps(obj) + "\n").encode())     # one write: atomic on a pipe, also from the SIGCHLD handler


def _reap(*_) -> None:
    while True:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        _children.discard(pid)
        _say({"exited": pid, "status": os.waitstatus_to_exitcode(status)})


def _vehicle(argv: list[str], stderr_path: str, server_pid: int) -> None:
    """In the forked child: become ``sitl-run argv`` with stderr appended to ``stderr_path``; never returns."""
    status = 1
    try:
        end_with_parent()
        if os.getppid() != server_pid:                 # the server ended between the fork and the prctl
            os._exit(1)
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGCHLD):
            signal.signal(sig, signal.SIG_DFL)
        devnull = os.open(os.devnull, os.O_RDWR)
        err = os.open(stderr_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        os.dup2(devnull, 0)                            # off the server's request and reply pipes
        os.dup2(devnull, 1)
        os.dup2(err, 2)
        os.close(devnull)
        os.close(err)
        sys.argv = ["sitl-run", *argv]
        status = cli.main(argv)
        cli.exit_without_teardown(status, cli.EXIT_HANDLERS_S)
    except SystemExit as e:                            # argparse's exit for a bad command line
        status = e.code if isinstance(e.code, int) else 2
    except BaseException:                              # noqa: BLE001 - say it, never return into the server
        traceback.print_exc()
    finally:
        sys.stderr.flush()
        os._exit(status)


def serve() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGCHLD, _reap)
    cli.preload()
    gc.freeze()            # what is imported now is never scanned by a vehicle's collector: its pages stay shared
    server_pid = os.getpid()
    for line in sys.stdin:
        try:
            request = json.loads(line)
            argv, stderr_path = [str(a) for a in request["argv"]], str(request["stderr"])
        except (ValueError, KeyError, TypeError) as e:
            _say({"error": f"bad request {line.strip()!r}: {e}"})
            continue
        sys.stderr.flush()                             # nothing of ours is written twice by the child
        pid = os.fork()
        if pid == 0:
            _vehicle(argv, stderr_path, server_pid)
        _children.add(pid)
        _say({"pid": pid})
    _stop_children()


def _stop_children() -> None:
    """SIGTERM the vehicles still running, wait for them (each reported by :func:`_reap`), SIGKILL late ones."""
    for pid in list(_children):
        _signal(pid, signal.SIGTERM)
    deadline = time.monotonic() + STOP_TIMEOUT_S
    while _children and time.monotonic() < deadline:
        time.sleep(0.02)                               # SIGCHLD runs _reap
    for pid in list(_children):
        _signal(pid, signal.SIGKILL)
    while _children:
        time.sleep(0.02)


def _signal(pid: int, sig: int) -> None:
    try:
        os.kill(pid, sig)
    except ProcessLookupError:                         # reaped by _reap since the list was taken
        pass


if __name__ == "__main__":
    serve()
    cli.exit_without_teardown(0, cli.EXIT_HANDLERS_S)    # the pilot waits for this exit: no module teardown
