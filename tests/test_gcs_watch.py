"""gcs-watch against a real sitl-run: the live screen under a pseudo-terminal while a pymavlink pilot
flies the vehicle in lockstep, without disturbing it; Ctrl-C restores the terminal; --once for scripts.
"""
from __future__ import annotations

import fcntl
import math
import os
import re
import select
import signal
import struct
import subprocess
import termios
import time

import pytest

from conftest import BIN
from sitl import wire

START, TARGET = (3.0, 4.0, -10.0), (0.0, 0.0, -12.0)
STEPS = 40


class Pty:
    """gcs-watch on a pseudo-terminal of 140 x 50; ``screen()`` is the latest complete redraw."""

    def __init__(self, *args: str):
        self.master, slave = os.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 50, 140, 0, 0))
        self.proc = subprocess.Popen([str(BIN / "gcs-watch"), *args], stdin=slave, stdout=slave, stderr=slave,
                                     start_new_session=True)
        os.close(slave)
        self.out = b""

    def read(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            ready, _, _ = select.select([self.master], [], [], min(left, 0.05))
            if ready:
                try:
                    self.out += os.read(self.master, 65536)
                except OSError:            # the child closed the terminal
                    return

    def screen(self) -> str:
        frames = self.out.decode(errors="replace").split("\x1b[H")
        complete = [f for f in frames[:-1] if f] or frames[-1:]
        return re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", complete[-1])

    def wait_for(self, pattern: str, timeout: float) -> re.Match:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.read(0.2)
            m = re.search(pattern, self.screen())
            if m:
                return m
        raise AssertionError(f"screen never showed {pattern!r}:\n{self.screen()}")

    def close(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)           # what Ctrl-C sends
        try:
            rc = self.proc.wait(5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait(5)
        self.read(0.2)
        os.close(self.master)
        return rc


def hover(client, start, target, steps) -> None:
    """From ``start`` toward ``target``, ``steps`` lockstep hover commands (each steps exactly one period)."""
    client.fly(start, 0.0, target, [(0.0, 0.0, 0.0)] * steps)


def test_live_screen_follows_the_flight_without_disturbing_the_pilot(sitl):
    vehicle = sitl("--lockstep")
    pilot = vehicle.link(sysid=250)
    watch = Pty("--udp", str(vehicle.port))
    try:
        watch.wait_for(r"link: OK  sys 1 comp 1", 20.0)
        hover(pilot, START, TARGET, STEPS)
        # hover: the vehicle stays where it was put (cleared command = hover thrust), on the screen too
        watch.wait_for(r"position  N\s+3\.00\s+E\s+4\.00\s+D\s+-10\.00 m\s+altitude\s+10\.00 m", 5.0)
        screen = watch.wait_for(r"1 started", 5.0).string
        assert re.search(r"target\s+N\s+0\.00\s+E\s+0\.00\s+D\s+-12\.00 m\s+distance\s+"
                         + f"{math.dist(START, TARGET):.2f}", screen), screen
        assert "ARMED" in screen and "sim speed" in screen and "LOCAL_POSITION_NED" in screen
        # a second flight ends the first: its outcome is counted from the vehicle's STATUSTEXT
        hover(pilot, (0.0, 0.0, -10.0), TARGET, STEPS)
        screen = watch.wait_for(r"2 started, 1 ended", 5.0).string
        assert "outcomes: reset 1" in screen
        assert watch.proc.poll() is None
    finally:
        rc = watch.close()
    assert rc == 0
    assert b"\x1b[?1049l" in watch.out and b"\x1b[?25h" in watch.out      # terminal given back
    assert vehicle.stop() == 0
    # the watcher was a peer of its own (GCS ids 255/190), and the vehicle rejected nothing
    err = vehicle.stderr()
    assert "rejected 0" in err and re.search(r"peer 127\.0\.0\.1:\d+ joined \(sysid 255, compid 190\)", err), err


def test_once_prints_a_snapshot_for_scripts(sitl, processes):
    vehicle = sitl()
    r = processes.tool("gcs-watch", "--udp", f"127.0.0.1:{vehicle.port}", "--once", "--duration", 1.5, timeout=30)
    assert r.returncode == 0, r.stderr
    assert "link: OK" in r.stdout and "armed: disarmed" in r.stdout and "\x1b[" not in r.stdout
    assert re.search(r"HEARTBEAT\s+\d+\s+[\d.]+/s", r.stdout)


def test_once_without_a_vehicle_says_so(processes, free_port):
    r = processes.tool("gcs-watch", "--listen", f"127.0.0.1:{free_port()}", "--once", "--duration", 0.5, timeout=30)
    assert r.returncode == 1 and "WAITING for a vehicle heartbeat" in r.stdout


def test_telemetry_counts_sequence_gaps_and_measures_sim_speed():
    import types
    from gcs_tools.telemetry import Telemetry

    enc = wire.Encoder(1)
    s = types.SimpleNamespace(x=1.0, y=2.0, z=-3.0, x_dot=0.0, y_dot=0.0, z_dot=0.0, theta=0.0, phi=0.0, psi=0.0,
                              P=0.0, Q=0.0, R=0.0)
    tel = Telemetry()
    tel.on_datagram(enc.heartbeat(True, 0, wire.SystemStatus.ACTIVE), now=0.0)
    for k in range(1, 41):                      # 20 Hz of wall clock, sim running 3x faster
        frame = enc.local_position(k * 150_000, s)
        if k % 10 != 0:                         # every 10th frame lost on the way
            tel.on_datagram(frame, now=k * 0.05)
    assert tel.vehicle == (1, 1) and tel.status.armed
    loss = tel.vehicle_loss()
    assert (loss.received, loss.lost) == (1 + 36, 3)       # the 40th was never followed by another
    assert tel.sim_speed() == pytest.approx(3.0)
    assert tel.position.x == 1.0 and tel.sim_time_ms == 39 * 150
    assert tel.rate("LOCAL_POSITION_NED", now=2.0) == pytest.approx(36 / 2.0)


def test_the_screen_shows_a_px4_vehicles_mode_landed_state_and_mission():
    from gcs_tools.telemetry import Telemetry
    from gcs_tools.watch import render

    enc = wire.Encoder(1)
    tel = Telemetry()
    tel.on_datagram(enc.heartbeat(True, 0x04040000, wire.SystemStatus.ACTIVE, wire.AUTOPILOT_PX4)
                    + enc.extended_sys_state(False, wire.LandedState.IN_AIR)
                    + enc.mission_current(1, 3, wire.MissionState.ACTIVE, True) + enc.mission_item_reached(0), now=0.0)
    screen = render(tel, 0.5, "udp 127.0.0.1:14550")
    line = next(ln for ln in screen if ln.startswith("mode:"))
    assert line == "mode: AUTO.MISSION  landed: IN_AIR  mission: item 1 of 3 ACTIVE, reached 0"
    assert all(len(ln) <= 80 for ln in screen)
    generic = Telemetry()
    generic.on_datagram(enc.heartbeat(False, 0, wire.SystemStatus.STANDBY), now=0.0)
    assert next(ln for ln in render(generic, 0.1, "x") if ln.startswith("mode:")) == \
        "mode: custom 0  landed: -  mission: -"
