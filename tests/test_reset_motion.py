"""Reset in motion, MAV_CMD_USER_2 (DESIGN §3 "Reset in motion"): the vehicle, the real link, the recording."""
from __future__ import annotations

import math
import random
import time

import pytest

from agent.vehicles.link import CommandDenied, Link
from sitl import wire
from sitl.params import float32
from sitl.recorder.reader import LogFile
from sitl.frames import Euler, quaternion_from_euler
from sitl.vehicle import PhysicsSettings, Vehicle, load_vehicle_params

STATE = ("LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION")
PARAMS = load_vehicle_params()
CTRL_MS = 20
MOTION = ((2.0, -1.5, 0.5), 0.2, -0.15, 0.3, -0.4)       # vel N, E, D m/s; roll, pitch rad; P, Q rad/s


# -- the vehicle ------------------------------------------------------------------------------

def vehicle(integrator: str = "rk4") -> Vehicle:
    return Vehicle(PARAMS, PhysicsSettings(integrator=integrator))


def test_set_motion_converts_the_ned_velocity_with_the_new_attitude():
    v = vehicle()
    v.reset((1.0, 2.0, -10.0), yaw=0.7)
    v.set_motion(*MOTION)
    s = v.snapshot()
    assert (s.x, s.y, s.z, s.psi, s.R, s.t_s) == (1.0, 2.0, -10.0, 0.7, 0.0, 0.0)   # kept, no time passed
    assert (s.phi, s.theta, s.P, s.Q) == (0.2, -0.15, 0.3, -0.4)
    assert (s.x_dot, s.y_dot, s.z_dot) == pytest.approx(MOTION[0], abs=1e-14)        # eq 3.25 of eq 3.26's (u, v, w)
    assert (s.u, s.v, s.w) != pytest.approx(MOTION[0], abs=1e-3)                     # body ≠ NED when tilted


def test_motion_moves_the_vehicle_from_the_first_step():
    v = vehicle()
    v.reset((0.0, 0.0, -10.0))
    v.set_motion((3.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0)
    v.step_control()                                      # hover thrust, level: constant velocity
    s = v.snapshot()
    assert s.x == pytest.approx(3.0 * CTRL_MS / 1000, rel=1e-12) and s.z == pytest.approx(-10.0, abs=1e-12)


@pytest.mark.parametrize("bad,why", [
    (((math.nan, 0, 0), 0, 0, 0, 0), "finite"),
    (((0, 0, 0), math.inf, 0, 0, 0), "finite"),
    (((PARAMS.v_max_x_mps * 1.01, 0, 0), 0, 0, 0, 0), "speed limit"),
    (((0, -PARAMS.v_max_y_mps * 1.01, 0), 0, 0, 0, 0), "speed limit"),
    (((0, 0, PARAMS.v_max_z_mps * 1.01), 0, 0, 0, 0), "speed limit"),
    (((0, 0, 0), math.pi / 2, 0, 0, 0), "pi/2"),
    (((0, 0, 0), 0, -math.pi / 2, 0, 0), "pi/2"),
])
def test_set_motion_rejects_bad_values_and_changes_nothing(bad, why):
    v = vehicle()
    v.reset((0.0, 0.0, -10.0), 0.3)
    before = v.snapshot()
    with pytest.raises(ValueError, match=why):
        v.set_motion(*bad)
    assert v.snapshot() == before
    v.set_motion(*MOTION)                                 # still allowed: nothing ran


def test_set_motion_only_between_reset_and_first_step():
    v = vehicle()
    with pytest.raises(ValueError, match="between a reset"):
        v.set_motion(*MOTION)                             # never reset
    v.reset((0.0, 0.0, -10.0))
    v.step_physics()
    with pytest.raises(ValueError, match="between a reset"):
        v.set_motion(*MOTION)
    v.reset((0.0, 0.0, -10.0))
    v.disarm()
    v.arm()
    with pytest.raises(ValueError, match="between a reset"):
        v.set_motion(*MOTION)


@pytest.mark.parametrize("integrator", ["rk4", "bdf5"])
def test_motion_clears_the_integrator_history(integrator):
    rng = random.Random(3)
    commands = [(rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3)) for _ in range(30)]

    def fly(v):
        v.reset((0.0, 0.0, -20.0), 0.1)
        v.set_motion(*MOTION)
        out = []
        for c in commands:
            v.set_command(*c)
            v.step_control()
            s = v.snapshot()
            out.append((s.x, s.y, s.z, s.u, s.v, s.w, s.theta, s.phi, s.psi, s.P, s.Q, s.R))
        return out

    fresh = fly(vehicle(integrator))
    used = vehicle(integrator)
    fly(used)
    used.reset((5.0, 5.0, -3.0))
    for _ in range(7):
        used.step_control()
    assert fly(used) == fresh                             # bit-identical, whatever came before


# -- over the link ------------------------------------------------------------------------------

@pytest.fixture
def running(sitl):
    return sitl("--lockstep")                             # recording on: the start must carry the motion


def reset(link, start=(1.0, -2.0, -12.0), yaw=0.4):
    link.drain()
    link.send(wire.encode_reset(link.mav, start, yaw))
    link.wait("COMMAND_ACK", 2.0, lambda m: m.command == wire.MAV_CMD_RESET and m.result == wire.Result.ACCEPTED)
    return link.wait("LOCAL_POSITION_NED", 1.0).time_boot_ms


def send_motion(link, vel, phi, theta, P, Q):
    link.drain()
    link.send(wire.encode_reset_motion(link.mav, vel, phi, theta, P, Q))
    return link.wait("COMMAND_ACK", 2.0, lambda m: m.command == wire.MAV_CMD_RESET_MOTION)


def current_state(link, t_ms):
    """The current state without stepping: a stale stamp is answered with it (DESIGN §3 "Clock")."""
    link.drain()
    link.send(wire.encode_coefficients(link.mav, t_ms - CTRL_MS, 0.0, 0.0, 0.0))
    lp = link.wait("LOCAL_POSITION_NED", 1.0)
    att = link.wait("ATTITUDE", 1.0)
    return (lp.time_boot_ms, lp.x, lp.y, lp.z, lp.vx, lp.vy, lp.vz, att.roll, att.pitch, att.yaw,
            att.rollspeed, att.pitchspeed, att.yawspeed)


def test_ack_then_the_state_in_motion_at_the_same_sim_time(running):
    link = running.link()
    t0 = reset(link)
    link.drain()
    link.send(wire.encode_reset_motion(link.mav, *MOTION))
    order = []
    end = time.monotonic() + 2.0
    while len(order) < 4 and time.monotonic() < end:
        order += [m for m in link.recv(0.1) if m.get_type() in ("COMMAND_ACK",) + STATE]
    ack, lp, att, q = order[:4]
    assert (ack.get_type(), ack.command, ack.result) == ("COMMAND_ACK", 31011, wire.Result.ACCEPTED)
    assert [m.get_type() for m in (lp, att, q)] == list(STATE)
    assert lp.time_boot_ms == att.time_boot_ms == q.time_boot_ms == t0          # no step ran
    assert (lp.x, lp.y, lp.z) == (1.0, -2.0, -12.0)
    assert (lp.vx, lp.vy, lp.vz) == pytest.approx(MOTION[0], abs=1e-6)           # float32 on the wire
    assert (att.roll, att.pitch, att.yaw) == pytest.approx((0.2, -0.15, 0.4), abs=1e-7)
    assert (att.rollspeed, att.pitchspeed, att.yawspeed) == pytest.approx((0.3, -0.4, 0.0), abs=1e-7)
    qw, qx, qy, qz = quaternion_from_euler(Euler(phi=0.2, theta=-0.15, psi=0.4))
    assert (q.q1, q.q2, q.q3, q.q4) == pytest.approx((qw, qx, qy, qz), abs=1e-7)
    assert current_state(link, t0)[0] == t0


@pytest.mark.parametrize("bad,why", [
    (((math.nan, 0, 0), 0, 0, 0, 0), "non-finite"),
    (((0, 0, 0), 0, 0, 0, math.nan), "non-finite"),
    (((PARAMS.v_max_x_mps + 0.5, 0, 0), 0, 0, 0, 0), "vel_ned[0]"),
    (((0, -PARAMS.v_max_y_mps - 0.5, 0), 0, 0, 0, 0), "vel_ned[1]"),
    (((0, 0, PARAMS.v_max_z_mps + 0.5), 0, 0, 0, 0), "vel_ned[2]"),
    (((0, 0, 0), -1.5708, 0, 0, 0), "phi"),
    (((0, 0, 0), 0, 1.5708, 0, 0), "theta"),
    (((0, 0, 0), 0, 0, 4.01, 0), "rates"),
    (((0, 0, 0), 0, 0, 0, -4.01), "rates"),
])
def test_invalid_motion_is_denied_and_changes_nothing(running, bad, why):
    link = running.link()
    t0 = reset(link)
    before = current_state(link, t0)
    assert send_motion(link, *bad).result == wire.Result.DENIED
    text = wire.decode_statustext(link.wait("STATUSTEXT", 1.0, lambda m: "motion" in wire.decode_statustext(m)))
    assert why in text
    assert current_state(link, t0) == before
    assert send_motion(link, *MOTION).result == wire.Result.ACCEPTED    # still the flight's start


def test_motion_after_a_step_is_denied(running):
    link = running.link()
    t0 = reset(link)
    link.send(wire.encode_coefficients(link.mav, t0, 0.0, 0.0, 0.0))
    link.wait("LOCAL_POSITION_NED", 1.0, lambda m: m.time_boot_ms == t0 + CTRL_MS)
    before = current_state(link, t0 + CTRL_MS)
    assert send_motion(link, *MOTION).result == wire.Result.DENIED
    assert current_state(link, t0 + CTRL_MS) == before


def test_pilot_link_reset_motion_and_bit_identical_repeat(running):
    rng = random.Random(11)
    commands = [(rng.uniform(-0.4, 0.4), rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2)) for _ in range(40)]
    with Link(running.port) as pilot:
        assert pilot.read_params(["SIM_RST_RATE"]) == {"SIM_RST_RATE": 4.0}

        def fly():
            start = pilot.reset((0.0, 3.0, -15.0), 0.25)
            s = pilot.reset_motion(*MOTION)
            assert s.t_ms == start.t_ms and s.velocity == pytest.approx(MOTION[0], abs=1e-6)
            assert (s.phi, s.theta, s.psi, s.P, s.Q, s.R) == pytest.approx((0.2, -0.15, 0.25, 0.3, -0.4, 0.0), abs=1e-7)
            return [tuple(pilot.step(*c))[1:] for c in commands]

        first = fly()
        pilot.reset((0.0, 0.0, -2.0), 0.0)                # something else in between
        for _ in range(30):
            pilot.step(-1.0, 0.3, 0.3)
        second = fly()
        assert first == second and first[0] != first[-1]
        with pytest.raises(CommandDenied, match="reset motion"):
            pilot.reset_motion(*MOTION)                   # steps ran
    assert running.stop() == 0
    (path,) = running.log_dir.glob("*.mcap")
    log = LogFile(path)
    flights = log.flights()
    moving = [f for f in flights if f.start_ned == (0.0, 3.0, -15.0)]
    assert len(moving) == 2
    f32 = lambda *values: tuple(float32(v) for v in values)   # COMMAND_LONG params are float32
    for f in moving:                                       # the recorded start carries the motion
        assert f.velocity_ned == pytest.approx(MOTION[0], abs=1e-12)
        assert (f.roll_rad, f.pitch_rad, f.yaw_rad) == f32(0.2, -0.15, 0.25)
        assert f.rates_frd == f32(0.3, -0.4, 0.0)
    rest = next(f for f in flights if f.start_ned == (0.0, 0.0, -2.0))
    assert (rest.velocity_ned, rest.roll_rad, rest.pitch_rad, rest.rates_frd) == ((0.0, 0.0, 0.0), 0.0, 0.0,
                                                                                 (0.0, 0.0, 0.0))
    first_state = next(m.value for m in log.messages("/vehicle/state")
                       if m.value["flight"] == moving[0].flight)
    assert first_state["t_s"] == moving[0].start_t_s and first_state["x_dot"] == pytest.approx(2.0, abs=1e-12)
    assert (first_state["phi"], first_state["P"]) == f32(0.2, 0.3)
