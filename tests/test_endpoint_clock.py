"""The real-time clock on a fake wall clock (DESIGN §3 "Clock"): speed-up, held commands, the failsafe
after 1 s without commands, the stream rate. The endpoint runs in this process on a real UDP socket;
only its clock is injected, so the results do not depend on the host's load (one real-time test
stays in tests/test_endpoint_realtime.py)."""
from __future__ import annotations

import socket

import pytest

from sitl import wire
from sitl.endpoint import Endpoint
from sitl.launch import free_udp_port
from sitl.settings import load_sim_settings
from sitl.vehicle import load_vehicle_params

PARAMS = load_vehicle_params()


class FakeClock:
    def __init__(self):
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


class Bench:
    """An in-process Endpoint on a fake clock and a client socket talking to it."""

    def __init__(self, **sim):
        self.clock = FakeClock()
        settings = load_sim_settings({"sim": sim} if sim else None)
        self.ep = Endpoint(PARAMS, settings, bind=("127.0.0.1", free_udp_port()), clock=self.clock,
                           log=lambda text: None)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.0)
        self.mav = wire.mavlink2.MAVLink(None, 255, 190)

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.ep.address)
        for _ in range(50):                      # the datagram is on loopback: served within a few turns
            self.ep.serve_once(0.01)
            if self.ep.receiver.counters.datagrams and not self._pending():
                break

    def _pending(self) -> bool:
        return bool(self.ep._poll.poll(0))

    def advance(self, seconds: float, turns: int = 1) -> None:
        """Let ``seconds`` of fake wall clock pass, in ``turns`` equal turns of the loop."""
        for _ in range(turns):
            self.clock.now += seconds / turns
            self.ep.serve_once(0.0)

    def received(self) -> list:
        out = []
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                return out
            out += [m for m in wire.parse_datagram(self.mav, data) if m.get_type() != "BAD_DATA"]

    def texts(self) -> list[str]:
        return [wire.decode_statustext(m) for m in self.received() if m.get_type() == "STATUSTEXT"]

    def close(self) -> None:
        self.sock.close()
        self.ep.close()


@pytest.fixture
def bench():
    made = []

    def make(**sim):
        made.append(Bench(**sim))
        return made[-1]
    yield make
    for b in made:
        b.close()


def test_speedup_scales_sim_time_exactly_and_streams_keep_the_wall_rate(bench):
    b = bench(speedup=4.0)
    b.send(wire.encode_heartbeat(b.mav))
    t0 = b.ep.nodes[0].vehicle.sim_time_us
    b.advance(1.0, turns=100)                     # 1 s of wall clock, in 10 ms turns
    step_us = b.ep.sim.physics.physics_dt_us
    assert b.ep.nodes[0].vehicle.sim_time_us - t0 == pytest.approx(4_000_000, abs=step_us)   # within one physics step
    positions = [m for m in b.received() if m.get_type() == "LOCAL_POSITION_NED"]
    assert 19 <= len(positions) <= 21             # the 20 Hz stream follows the wall clock, not sim time


def test_held_command_then_failsafe_hover_after_exactly_the_timeout(bench):
    b = bench()
    b.send(wire.encode_reset(b.mav, (0.0, 0.0, -10.0), 0.0))
    b.send(wire.encode_coefficients(b.mav, 0, 0.0, 0.01, -0.01))      # pitch up, roll left: held
    b.received()
    b.advance(0.98, turns=49)
    assert b.ep.counters.failsafes == 0 and not b.ep.nodes[0].in_failsafe
    s = b.ep.nodes[0].vehicle.snapshot()
    assert s.theta > 0.01 and s.phi < -0.01                           # the held command acted
    b.advance(0.08, turns=4)                                          # past 1.0 s of sim without a command (checked
                                                                      # before each 20 ms physics step: 1.02 s is the first > 1 s)
    assert b.ep.counters.failsafes == 1 and b.ep.nodes[0].in_failsafe
    assert any(t.startswith("FAILSAFE: no command for 1 s, hover") for t in b.texts())
    b.advance(3.0, turns=150)                                         # the PD levels it and holds the height
    s = b.ep.nodes[0].vehicle.snapshot()
    assert abs(s.theta) < 0.03 and abs(s.phi) < 0.03 and abs(s.z_dot) < 0.5 and -12.0 < s.z < -8.0
    b.send(wire.encode_coefficients(b.mav, 0, 0.0, 0.0, 0.0))         # a valid command takes over again
    assert not b.ep.nodes[0].in_failsafe and "control resumed" in b.texts()


def test_failsafe_t_min_descends(bench):
    b = bench(failsafe_action="t_min", failsafe_timeout_s=0.5, speedup=2.0)
    b.send(wire.encode_reset(b.mav, (0.0, 0.0, -30.0), 0.0))
    b.advance(0.3, turns=15)                                          # 0.6 s of sim: failsafe at 0.5 s
    assert b.ep.nodes[0].in_failsafe
    b.advance(0.3, turns=15)
    s = b.ep.nodes[0].vehicle.snapshot()
    assert s.z_dot > 2.0 and (s.c_T, s.c_My, s.c_Mx) == (-1.0, 0.0, 0.0)


def test_a_stop_from_a_signal_handler_ends_the_wait_at_once():
    """sitl-run stops from its SIGINT handler: an interrupted poll is retried with the rest of its
    timeout (PEP 475), so stop() must wake the loop, not only set a flag."""
    import signal
    import time

    ep = Endpoint(PARAMS, load_sim_settings({"sim": {"lockstep": True}}), bind=("127.0.0.1", free_udp_port()),
                  log=lambda text: None)
    old = signal.signal(signal.SIGALRM, lambda *_: ep.stop())
    try:
        ep._next_timers = float("inf")         # nothing else due: the wait is max_wait_s unless woken
        signal.setitimer(signal.ITIMER_REAL, 0.1)
        t0 = time.monotonic()
        ep.serve_once(max_wait_s=5.0)
        took = time.monotonic() - t0
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        ep.close()
    assert ep.stopping and took < 2.0, took
