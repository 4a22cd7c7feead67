"""agent/vehicles/link.py against a real `sitl-run --lockstep`: connect, parameters, reset, lockstep steps."""
from __future__ import annotations

import math
import time

import pytest

from agent.vehicles.link import Link, LinkLost, VehicleDisarmed, parse_address
from sitl.vehicle import load_vehicle_params

DT_MS = 20        # the shipped control period (sim.yaml physics.control_period_ms)


@pytest.fixture(scope="module")
def vehicle(sitl_module):
    return sitl_module("--lockstep", "--no-record")


@pytest.fixture
def link(vehicle):
    lk = Link(vehicle.port, reply_timeout_s=0.2, connect_timeout_s=10)
    lk.connect()
    yield lk
    lk.close()


def test_parse_address():
    assert parse_address(14550) == ("127.0.0.1", 14550)
    assert parse_address("10.0.0.2:14560") == ("10.0.0.2", 14560)
    for bad in ("x", "1:2:x", "0", "70000"):
        with pytest.raises(ValueError):
            parse_address(bad)


def test_connect_reads_the_vehicle_parameters(link):
    info = link.info
    p = load_vehicle_params()
    assert info.sysid == 1 and info.compid == 1 and info.lockstep
    # REAL32 on the wire: float32 rounding of the shipped vehicle.yaml values
    for ours, theirs in ((info.mass_kg, p.mass_kg), (info.T_max_N, p.T_max_N), (info.T_min_N, p.T_min_N),
                         (info.v_max_z_mps, p.v_max_z_mps), (info.Ixx_kgm2, p.Ixx_kgm2)):
        assert ours == pytest.approx(theirs, rel=1e-6)
    assert info.k == pytest.approx(p.T_max_N / (p.mass_kg * p.g_mps2), rel=1e-6)
    assert info.control_period_s == pytest.approx(DT_MS / 1000)


def test_reset_then_each_step_advances_one_control_period(link):
    s0 = link.reset((3.0, -2.0, -15.0), 0.5, (0.0, 0.0, -20.0))
    assert (s0.x, s0.y, s0.z) == pytest.approx((3.0, -2.0, -15.0), abs=1e-5)
    assert s0.psi == pytest.approx(0.5, abs=1e-6) and s0.velocity == (0.0, 0.0, 0.0)
    t = s0.t_ms
    for _ in range(25):
        s = link.step(0.0, 0.0, 0.0)
        assert s.t_ms == t + DT_MS            # exactly one period per command, never two
        t = s.t_ms
    # c_T = 0 is the hover thrust (vehicle.yaml: T_min + T_max = 2 m g): level hover holds still
    assert (s.x, s.y, s.z) == pytest.approx((3.0, -2.0, -15.0), abs=1e-6)


def test_free_fall_at_minimum_thrust_matches_newton(link):
    """c_T = -1 level: a = g - T_min/m downward, until the 3 m/s vertical speed limit."""
    info = link.info
    s0 = link.reset((0.0, 0.0, -50.0), 0.0)
    a = info.g_mps2 - info.T_min_N / info.mass_kg           # m/s², NED down
    n = 10                                                    # 0.2 s: v = 1.8 m/s < 3 m/s limit
    for _ in range(n):
        s = link.step(-1.0, 0.0, 0.0)
    t = n * DT_MS / 1000
    assert s.z_dot == pytest.approx(a * t, rel=1e-4)
    assert s.z - s0.z == pytest.approx(0.5 * a * t * t, rel=1e-4)


def test_streams_between_steps_are_ignored(link):
    """Real-time streams (20 Hz, stamped with the paused time) never pass for a step's reply."""
    s = link.reset((0.0, 0.0, -20.0), 0.0)
    time.sleep(0.3)                       # let several stream ticks of the paused state queue up
    s1 = link.step(0.0, 0.0, 0.0)
    assert s1.t_ms == s.t_ms + DT_MS


def test_reset_denied_is_reported(link):
    from agent.vehicles.link import CommandDenied
    with pytest.raises(CommandDenied):
        link.reset((0.0, 0.0, 5.0), 0.0)          # below the ground


def test_disarmed_vehicle_is_reported_after_a_crash(link):
    link.reset((0.0, 0.0, -1.0), 0.0)
    with pytest.raises(VehicleDisarmed, match="crash"):
        for _ in range(200):                       # falls 1 m at up to 3 m/s (> 2 m/s crash speed)
            link.step(-1.0, 0.0, 0.0)
    assert link.flight_end is not None and link.flight_end.reason == "crash"
    s = link.reset((0.0, 0.0, -10.0), 0.0)          # a reset arms it again
    assert link.step(0.0, 0.0, 0.0).t_ms == s.t_ms + DT_MS


def test_no_vehicle_is_a_bounded_clear_error(free_port):
    lk = Link(free_port(), connect_timeout_s=0.6)
    t0 = time.monotonic()
    with pytest.raises(LinkLost, match="no heartbeat"):
        lk.connect()
    assert time.monotonic() - t0 < 3.0
    lk.close()


def test_lockstep_rate(link):
    """The hot path: well above the 50 Hz real-time rate (not a benchmark: bench/bench_agent.py)."""
    link.reset((0.0, 0.0, -20.0), 0.0)
    n = 300
    t0 = time.perf_counter()
    for _ in range(n):
        link.step(0.0, 0.0, 0.0)
    rate = n / (time.perf_counter() - t0)
    assert rate > 200, f"{rate:.0f} steps/s"
    assert math.isfinite(rate)


# -- many vehicles: one port of several systems, or a port each ------------------------------------------
@pytest.fixture(scope="module")
def three(sitl_module):
    """One `sitl-run --vehicles 3`: systems 1..3 on one port."""
    return sitl_module("--lockstep", "--no-record", "--vehicles", "3")


def test_discover_finds_the_systems_of_one_port_on_one_socket(three):
    from agent.vehicles.links import Links
    t0 = time.monotonic()
    links = Links.discover(three.port, 3)
    try:
        assert time.monotonic() - t0 < 3.0               # all three heard at once: no settling wait
        assert [link.target for link in links] == [(1, 1), (2, 1), (3, 1)]
        assert len(links.ports) == 1 and all(link.info.lockstep for link in links)
    finally:
        links.close()
    two = Links.discover(three.port, 2)                  # fewer than there are: the lowest sysids
    try:
        assert [link.target[0] for link in two] == [1, 2]
    finally:
        two.close()


def test_links_on_one_port_take_a_vehicle_each_and_step_them_apart(three):
    """Link(udp=shared) with no sysid takes the lowest one no other Link there flies; a step of one
    vehicle leaves the others' sim time where it was (each its own lockstep)."""
    from agent.vehicles.link import UdpPort
    from agent.vehicles.links import Links
    udp = UdpPort(three.port)
    a, b = Link(udp=udp), Link(udp=udp)
    a.connect()
    b.connect()
    try:
        assert (a.target[0], b.target[0]) == (1, 2) and a.udp is b.udp
        sa, sb = a.reset((0.0, 0.0, -20.0), 0.0), b.reset((5.0, 0.0, -20.0), 0.0)
        for _ in range(5):
            s = a.step(0.0, 0.0, 0.0)
        assert s.t_ms == sa.t_ms + 5 * DT_MS and b.state.t_ms == sb.t_ms
        done, failed = Links([a, b]).step([0, 1], [(0.1, 0.0, 0.0), (0.0, 0.0, 0.0)])
        assert not failed and done[0].t_ms == sa.t_ms + 6 * DT_MS and done[1].t_ms == sb.t_ms + DT_MS
    finally:
        a.close()
        b.close()
    assert udp.sock is None                              # closed with the last vehicle on it


def test_a_round_of_many_vehicles_is_one_datagram(sitl):
    """The vehicle's own count: 40 rounds of 4 vehicles arrive as about 40 datagrams, 4 commands each."""
    import re
    from agent.vehicles.links import Links
    vehicle = sitl("--lockstep", "--no-record", "--vehicles", "4")
    links = Links.discover(vehicle.port, 4)
    try:
        for i, link in enumerate(links):
            link.reset((float(i), 0.0, -20.0), 0.0)
        for _ in range(40):
            done, failed = links.step(range(4), [(0.0, 0.0, 0.0)] * 4)
            assert len(done) == 4 and not failed
    finally:
        links.close()
    vehicle.stop()
    rx = re.search(r"rx (\d+) datagrams (\d+) frames", vehicle.stderr())
    datagrams, frames = int(rx.group(1)), int(rx.group(2))
    # besides the rounds: discovery heartbeats, one datagram of parameter reads and one reset a vehicle
    assert datagrams <= 40 + 30 and frames >= 4 * 40


def test_discover_falls_back_to_the_instance_ports_and_names_what_it_found(sitl):
    from agent.vehicles.links import Links
    from test_fleet import free_port_pair
    base = free_port_pair()
    sitl("--lockstep", "--no-record", "--vehicles", "2", port=base)
    sitl("--lockstep", "--no-record", "--sysid", "7", port=base + 10)
    links = Links.discover(base, 3, settle_s=0.3)
    try:                                                  # the port's two, then the one at PORT + 10
        assert [(link.port, link.target[0]) for link in links] == [(base, 1), (base, 2), (base + 10, 7)]
        assert len(links.ports) == 2
    finally:
        links.close()
    t0 = time.monotonic()
    with pytest.raises(LinkLost) as err:
        Links.discover(base, 4, connect_timeout_s=1.5)
    assert time.monotonic() - t0 < 4.0
    text = str(err.value)
    assert "found 3 of 4 vehicles" in text and f"sysid 1, 2 at 127.0.0.1:{base}" in text
    assert f"sysid 7 at 127.0.0.1:{base + 10}" in text and f"nothing at 127.0.0.1:{base + 20}" in text
