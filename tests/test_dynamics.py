"""State derivative (3.18–3.28) checked against Newton/Euler laws written independently here."""
import math
import random

import pytest

from sitl import frames
from sitl.dynamics import limit_speed, make_state_derivative, ned_velocity
from sitl.vehicle import load_vehicle_params

p = load_vehicle_params()
RNG = random.Random(3)


def random_state():
    return [RNG.uniform(-5, 5), RNG.uniform(-5, 5), RNG.uniform(-20, -1),
            RNG.uniform(-4, 4), RNG.uniform(-4, 4), RNG.uniform(-4, 4),
            RNG.uniform(-1.2, 1.2), RNG.uniform(-3, 3), RNG.uniform(-3, 3),
            RNG.uniform(-2, 2), RNG.uniform(-2, 2), RNG.uniform(-2, 2)]


STATES = [random_state() for _ in range(25)]


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def test_level_hover_is_an_equilibrium():
    f = make_state_derivative(p, p.weight_N, 0.0, 0.0, 0.0)
    s = [1.0, 2.0, -10.0, 0, 0, 0, 0, 0, 0.7, 0, 0, 0]
    assert f(s) == pytest.approx([0.0] * 12, abs=1e-12)


@pytest.mark.parametrize("s", STATES)
def test_translational_dynamics_obey_newton_in_the_rotating_body_frame(s):
    # m (dv_b/dt + omega x v_b) = R^T m g e_Z + (0, 0, -T): the NED acceleration is gravity plus thrust.
    T = 17.0
    d = make_state_derivative(p, T, 0.3, -0.2, 0.05)(s)
    v_b, omega = s[3:6], s[9:12]
    lhs = [a + b for a, b in zip(d[3:6], cross(omega, v_b))]
    g_body = frames.rotate(frames.ned_to_body(frames.Euler(theta=s[6], phi=s[7], psi=s[8])), 0.0, 0.0, p.g_mps2)
    rhs = [g_body[0], g_body[1], g_body[2] - T / p.mass_kg]
    assert lhs == pytest.approx(rhs, abs=1e-12)


@pytest.mark.parametrize("s", STATES)
def test_rotational_dynamics_obey_euler_equations(s):
    # I dω/dt + ω × (I ω) = M (principal axes)
    M = (0.3, -0.2, 0.05)
    d = make_state_derivative(p, 10.0, *M)(s)
    I = (p.Ixx_kgm2, p.Iyy_kgm2, p.Izz_kgm2)
    omega = s[9:12]
    gyro = cross(omega, [i * w for i, w in zip(I, omega)])
    lhs = [i * dw + g for i, dw, g in zip(I, d[9:12], gyro)]
    assert lhs == pytest.approx(M, abs=1e-12)


@pytest.mark.parametrize("s", STATES)
def test_kinematics_use_3_25_and_3_28(s):
    d = make_state_derivative(p, 10.0, 0.0, 0.0, 0.0)(s)
    e = frames.Euler(theta=s[6], phi=s[7], psi=s[8])
    assert d[0:3] == pytest.approx(frames.rotate(frames.body_to_ned(e), *s[3:6]), abs=1e-12)
    rates = frames.euler_rates_from_body_rates(e, *s[9:12])
    assert d[6:9] == pytest.approx((rates.theta, rates.phi, rates.psi), abs=1e-12)      # state order
    assert ned_velocity(s) == pytest.approx(d[0:3], abs=1e-12)


def test_tilted_thrust_accelerates_the_right_way():
    # pitch up (theta > 0) at psi = 0: thrust tilts back, acceleration toward −X (DESIGN sign facts)
    for theta, phi, psi, sign_x, sign_y in ((0.2, 0, 0, -1, 0), (0, 0.2, 0, 0, 1),
                                           (0.2, 0, math.pi / 2, 0, -1)):
        s = [0, 0, -10, 0, 0, 0, theta, phi, psi, 0, 0, 0]
        d = make_state_derivative(p, 20.0, 0, 0, 0)(s)
        a_ned = frames.rotate(frames.body_to_ned(frames.Euler(phi=phi, theta=theta, psi=psi)), *d[3:6])
        for a, sign in ((a_ned[0], sign_x), (a_ned[1], sign_y)):
            assert (a > 1e-3) if sign > 0 else (a < -1e-3) if sign < 0 else abs(a) < 1e-12


def test_limit_speed_leaves_a_slow_state_untouched():
    s = [0, 0, -5, 1.0, -2.0, 0.5, 0.1, 0.2, 0.3, 0, 0, 0]
    assert limit_speed(s, 12, 12, 3, 0.01) is s


@pytest.mark.parametrize("s", STATES[:10])
def test_limit_speed_clamps_each_ned_component(s):
    s = list(s)
    s[3:6] = [20.0, -15.0, 9.0]
    h = 0.01
    out = limit_speed(s, 12.0, 12.0, 3.0, h)
    before, after = ned_velocity(s), ned_velocity(out)
    for i, (b, a, lim) in enumerate(zip(before, after, (12.0, 12.0, 3.0))):
        assert abs(a) <= lim + 1e-12
        assert a == pytest.approx(max(-lim, min(lim, b)), abs=1e-12)
        assert out[i] == pytest.approx(s[i] - 0.5 * (b - a) * h, abs=1e-12)   # the excess speed's ½·h taken back
    assert out[6:] == s[6:]


def test_speed_limited_climb_barely_depends_on_the_step():
    """Full thrust for 2 s against the 3 m/s climb limit: 10 ms steps land where 0.1 ms steps do."""
    from sitl.vehicle import PhysicsSettings, Vehicle, load_vehicle_params
    z = []
    for substeps in (2, 200):
        veh = Vehicle(load_vehicle_params(), PhysicsSettings(physics_substeps=substeps))
        veh.reset((0.0, 0.0, -100.0))
        veh.set_command(1.0, 0.0, 0.0)
        for _ in range(100):
            veh.step_control()
        assert veh.snapshot().z_dot == pytest.approx(-3.0, abs=1e-12)
        z.append(veh.snapshot().z)
    assert z[0] == pytest.approx(z[1], abs=1e-4)        # without giving the excess back: 7.5e-2 m apart
