"""The scripts in examples/ run as a newcomer runs them: each a subprocess against a real
``sitl-run --lockstep`` on a free loopback port, judged by what it prints."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from sitl.launch import free_udp_port, sitl_command, wait_listening

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
START_S = 20.0                       # a vehicle's start on a busy 2-core machine
RUN_S = 60.0                         # an example's whole run, MAVSDK's start included
NUMBER = r"(-?\d+\.\d+)"


@pytest.fixture
def vehicles(tmp_path):
    """Factory: ``vehicles(*args)`` starts a real ``sitl-run --no-record *args`` on a free port and
    returns the port once it listens; every one is stopped at teardown."""
    started = []

    def start(*args: str) -> int:
        for _ in range(5):                               # a free port can be taken before sitl-run binds it
            port = free_udp_port()
            err = tmp_path / f"sitl-{port}.err"
            with open(err, "w") as err_file:
                proc = subprocess.Popen(sitl_command() + ["--no-record", "--port", str(port), *args],
                                        stdout=subprocess.DEVNULL, stderr=err_file)
            started.append(proc)
            state = wait_listening(proc, err.read_text, START_S)
            if state == "listening":
                return port
            assert state == "port taken", f"sitl-run did not start ({state}): {err.read_text()}"
        pytest.fail("no free port for sitl-run in 5 tries")

    yield start
    for proc in started:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


@pytest.fixture
def vehicle(vehicles):
    """The port of a real ``sitl-run --lockstep``."""
    return vehicles("--lockstep")


def example(name: str, *args: str, **popen) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, str(EXAMPLES / name), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, **popen)


def finish(proc: subprocess.Popen) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=RUN_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"{proc.args[1]} did not end within {RUN_S} s:\n{out}\n{err}")
    return proc.returncode, out, err


def test_drive_vehicle_climbs_and_brakes_in_lockstep(vehicle):
    rc, out, err = finish(example("drive_vehicle.py", str(vehicle)))
    assert rc == 0, err
    assert f"vehicle at 127.0.0.1:{vehicle}, lockstep" in out
    reset = re.search(rf"reset accepted: start N {NUMBER} E {NUMBER} D {NUMBER} m, sim time (\d+) ms", out)
    assert reset and [float(x) for x in reset.groups()[:3]] == [0.0, 10.0, -30.0], out
    steps = re.findall(rf"step (\d+): sim time (\d+) ms  position N {NUMBER} E {NUMBER} D {NUMBER} m  "
                       rf"velocity {NUMBER} {NUMBER} {NUMBER} m/s", out)
    assert [int(s[0]) for s in steps] == [25, 50, 75, 100], out
    t0 = int(reset.group(4))
    assert [int(s[1]) - t0 for s in steps] == [500, 1000, 1500, 2000]      # one 20 ms period a command
    n, e, d, vn, ve, vd = (float(x) for x in steps[-1][2:])
    # c_T = +0.2 for 1 s then -0.2 for 1 s: ±(0.2 (T_max - T_min) / 2) / m = ±1.81 m/s², so 1.81 m up, at rest
    assert (n, e) == (0.0, 10.0) and (vn, ve) == (0.0, 0.0)
    assert d == pytest.approx(-30.0 - 1.807, abs=0.01) and vd == pytest.approx(0.0, abs=0.01)
    _, _, _, _, _, vd_mid = (float(x) for x in steps[1][2:])
    assert vd_mid == pytest.approx(-1.807, abs=0.01)                         # climbing at the half-way step


def test_drive_vehicle_refuses_a_real_time_vehicle(vehicles):
    rc, out, err = finish(example("drive_vehicle.py", str(vehicles())))
    assert rc == 2 and "runs in real time" in err and "reset accepted" not in out


def test_drive_vehicle_gives_up_on_silence():
    port = free_udp_port()                                                   # nobody listens there
    rc, out, err = finish(example("drive_vehicle.py", str(port), "--timeout", "1.5"))
    assert rc == 1 and "no answer from 127.0.0.1" in err and "sitl-run --lockstep" in err


def test_watch_mavsdk_sees_the_driven_flight(vehicle):
    watcher = example("watch_mavsdk.py", str(vehicle), "--seconds", "4")
    try:
        assert watcher.stdout.readline().strip() == f"connected: system 1 at 127.0.0.1:{vehicle}"
        rc, out, err = finish(example("drive_vehicle.py", str(vehicle)))
        assert rc == 0, err
        rc, out, err = finish(watcher)
    finally:
        if watcher.poll() is None:
            watcher.kill()
            watcher.wait(5)
    assert rc == 0, err
    samples = re.findall(rf"armed (True|False)  position N {NUMBER} E {NUMBER} D {NUMBER} m  "
                         rf"attitude roll {NUMBER} pitch {NUMBER} yaw {NUMBER} deg", out)
    assert samples and re.search(rf"watched 4 s: {len(samples)} samples", out), out
    armed, n, e, d, roll, pitch, yaw = samples[-1]
    assert armed == "True"                                                   # the reset armed it
    assert (float(n), float(e), float(d)) == pytest.approx((0.0, 10.0, -31.807), abs=0.01)
    assert (float(roll), float(pitch), float(yaw)) == (0.0, 0.0, 0.0)


def test_watch_mavsdk_without_a_vehicle_says_so_and_ends():
    rc, out, err = finish(example("watch_mavsdk.py", str(free_udp_port()), "--seconds", "1"))
    assert rc == 1 and "no autopilot at 127.0.0.1" in err
