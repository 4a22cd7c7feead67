"""Vehicle: configuration, flight physics against analytic cases, ground contact, determinism."""
import dataclasses
import json
import math
import random

import pytest

from sitl import config, frames
from sitl.config import ConfigError
from sitl.vehicle import PhysicsSettings, Vehicle, VehicleParams, load_vehicle_params

P = load_vehicle_params()
# BDF5 is fifth order from its fifth step on: it runs with 10 sub-steps per control period (2 ms).
INTEGRATORS = [PhysicsSettings(integrator="rk4"), PhysicsSettings(integrator="bdf5", physics_substeps=10),
               PhysicsSettings(integrator="bdf5", bdf5_startup="bdf", physics_substeps=10)]
IDS = ["rk4", "bdf5-rk4", "bdf5-bdf"]


def fly(veh, seconds, command=None):
    if command is not None:
        veh.set_command(*command)
    for _ in range(round(seconds * 1000 / veh.physics.control_period_ms)):
        veh.step_control()
    return veh.snapshot()


# -- parameters ----------------------------------------------------------------------------------

def test_shipped_thrust_to_weight_is_in_range():
    assert 1.8 <= P.T_max_N / (P.mass_kg * P.g_mps2) <= 2.5
    assert P.T_max_N == pytest.approx(4 * P.k_T * P.omega_max_rad_s ** 2)
    assert 0 <= P.T_min_N < P.mass_kg * P.g_mps2


@pytest.mark.parametrize("key,value,match", [
    ("mass_kg", -1.0, "vehicle.mass_kg"),
    ("Izz_kgm2", 0.1, "vehicle.Izz_kgm2"),               # violates the inertia triangle inequality
    ("k_T", "big", "vehicle.k_T"),
    ("T_min_N", 20.0, "vehicle.T_min_N"),                # above the weight
    ("T_max_N", 14.0, "vehicle.T_max_N"),                # below the weight
    ("T_max_N", 40.0, "vehicle.T_max_N"),                # more than the rotors give
    ("Mx_max_Nm", 5.0, "vehicle.Mx_max_Nm"),
    ("v_max_z_mps", 0.0, "vehicle.v_max_z_mps"),
    ("wingspan_m", 1.0, "vehicle.wingspan_m"),            # unknown key
])
def test_bad_vehicle_values_name_the_key(key, value, match):
    with pytest.raises(ConfigError, match=match):
        load_vehicle_params({"vehicle": {key: value}})


def test_user_file_and_overrides_apply():
    p = load_vehicle_params({"vehicle": {"mass_kg": 1.4}}, overrides={"v_max_z_mps": 4.0, "k_T": None})
    assert (p.mass_kg, p.v_max_z_mps, p.k_T) == (1.4, 4.0, P.k_T)


@pytest.mark.parametrize("data,match", [
    ({"physics_substeps": 3}, "sim.physics.physics_substeps"),    # 20000 us / 3 is not whole
    ({"physics_substeps": 0}, "sim.physics.physics_substeps"),
    ({"control_period_ms": 0}, "sim.physics.control_period_ms"),
    ({"integrator": "euler"}, "sim.physics.integrator"),
    ({"bdf5_startup": "euler"}, "sim.physics.bdf5_startup"),
    ({"crash_speed_mps": -1.0}, "sim.physics.crash_speed_mps"),
])
def test_bad_physics_settings_name_the_key(data, match):
    with pytest.raises(ConfigError, match=match):
        config.from_dict(PhysicsSettings, data, "sim.physics")


def test_physics_step_is_whole_microseconds():
    s = config.from_dict(PhysicsSettings, {"control_period_ms": 20, "physics_substeps": 16}, "sim.physics")
    assert s.physics_dt_us == 1250 and s.physics_dt_s == 0.00125


# -- start, arming, ground ------------------------------------------------------------------------

def test_starts_idle_on_the_ground_at_home_and_stays_exactly_there():
    veh = Vehicle(P, PhysicsSettings())
    first = veh.snapshot()
    assert (first.x, first.y, first.z) == (0.0, 0.0, 0.0)
    assert first.on_ground and not first.armed and first.omega == (0.0, 0.0, 0.0, 0.0)
    fly(veh, 2.0)
    assert veh.snapshot()._replace(t_s=0.0) == first


def test_armed_below_weight_stays_on_the_ground_and_full_thrust_takes_off():
    veh = Vehicle(P, PhysicsSettings())
    assert veh.arm()
    s = fly(veh, 1.0, (-0.2, 0.3, -0.3))
    assert s.on_ground and s.z == 0.0 and s.x == 0.0 and s.theta == 0.0
    s = fly(veh, 0.5, (1.0, 0.0, 0.0))
    assert not s.on_ground and s.z < -0.1 and s.z_dot < 0


@pytest.mark.parametrize("physics", INTEGRATORS, ids=IDS)
def test_gentle_touchdown_lands_and_can_take_off_again(physics):
    veh = Vehicle(P, physics)
    veh.reset((0.0, 0.0, -0.1), 0.5)
    s = fly(veh, 0.5, (-1.0, 0.0, 0.0))     # T_min: hits at about sqrt(2 * 9.03 * 0.1) = 1.3 m/s
    assert s.on_ground and not s.crashed and s.armed
    assert (s.z, s.w, s.z_dot, s.theta, s.phi, s.P, s.Q, s.R) == (0.0,) * 8
    assert s.psi == 0.5
    s = fly(veh, 0.5, (1.0, 0.0, 0.0))
    assert not s.on_ground and s.z < 0


@pytest.mark.parametrize("physics", INTEGRATORS, ids=IDS)
def test_hard_touchdown_is_a_crash(physics):
    veh = Vehicle(P, physics)
    veh.reset((0.0, 0.0, -5.0), 0.0)
    s = fly(veh, 3.0, (-1.0, 0.0, 0.0))     # descends at the 3 m/s limit, above the 2 m/s crash speed
    assert s.crashed and not s.armed and s.on_ground
    assert s.omega == (0.0, 0.0, 0.0, 0.0) and s.T_N == 0.0
    assert (s.z, s.u, s.v, s.w, s.P, s.Q, s.R) == (0.0,) * 7
    assert not veh.arm() and not veh.armed
    assert fly(veh, 1.0)._replace(t_s=0.0) == s._replace(t_s=0.0)
    veh.reset((0.0, 0.0, -5.0), 0.0)
    assert not veh.crashed and veh.armed and not veh.on_ground


def test_disarmed_vehicle_resting_on_the_ground_never_jitters():
    veh = Vehicle(P, PhysicsSettings(integrator="bdf5"))
    veh.reset((3.0, -2.0, -0.02), 1.0)
    veh.disarm()
    fly(veh, 0.5)
    rest = veh.snapshot()
    assert rest.on_ground and rest.z == 0.0
    for _ in range(500):
        veh.step_physics()
        s = veh.snapshot()
        assert (s.x, s.y, s.z, s.w, s.z_dot) == (3.0, -2.0, 0.0, 0.0, 0.0)
        assert all(math.isfinite(v) for v in s.to_dict().values())


# -- flight physics against analytic cases --------------------------------------------------------

@pytest.mark.parametrize("physics", INTEGRATORS, ids=IDS)
def test_hover_holds_position_for_10_s(physics):
    veh = Vehicle(P, physics)
    veh.reset((2.0, -3.0, -10.0), 0.8)
    c_hover = 2 * (P.mass_kg * P.g_mps2 - P.T_min_N) / (P.T_max_N - P.T_min_N) - 1   # eq 3.34 inverted
    s = fly(veh, 10.0, (c_hover, 0.0, 0.0))
    assert math.dist((s.x, s.y, s.z), (2.0, -3.0, -10.0)) < 1e-3


@pytest.mark.parametrize("physics", INTEGRATORS, ids=IDS)
def test_free_fall_matches_half_g_t_squared_until_the_ground(physics):
    p = dataclasses.replace(P, v_max_z_mps=100.0)     # no speed limit in the way
    veh = Vehicle(p, physics)
    veh.reset((0.0, 0.0, -20.0), 0.0)
    veh.disarm()
    # An implicit-Euler first step (bdf start-up) is off by about g h^2 / 2 = 2e-5 m in z for good.
    tol = 1e-6 if physics.integrator == "rk4" or physics.bdf5_startup == "rk4" else 5e-5
    t = 0.0
    while t < 1.9:                                     # ground at t = sqrt(2 * 20 / g) = 2.02 s
        veh.step_control()
        t += physics.control_period_ms / 1000
        s = veh.snapshot()
        assert s.z == pytest.approx(-20.0 + 0.5 * p.g_mps2 * t * t, abs=tol)
        assert s.z_dot == pytest.approx(p.g_mps2 * t, abs=tol)
    s = fly(veh, 0.5)
    assert s.on_ground and s.crashed and s.z == 0.0        # hit at 19.8 m/s


def test_speed_limits_hold():
    veh = Vehicle(P, PhysicsSettings())
    veh.reset((0.0, 0.0, -100.0), 0.0)
    veh.disarm()                                   # free fall is capped at v_max_z
    zs = []
    for _ in range(100):
        veh.step_control()
        zs.append(veh.snapshot().z_dot)
    assert max(zs) <= P.v_max_z_mps + 1e-12 and zs[-1] == pytest.approx(P.v_max_z_mps, abs=1e-12)
    veh.reset((0.0, 0.0, -500.0), 0.0)
    fly(veh, 0.1, (P.hover_c_T, -0.3, 0.3))        # tilt forward-right, then fly level-ish tilted
    speeds = []
    for _ in range(400):
        veh.set_command(0.9, 0.0, 0.0)
        veh.step_control()
        s = veh.snapshot()
        speeds.append((s.x_dot, s.y_dot, s.z_dot))
    for axis, lim in enumerate((P.v_max_x_mps, P.v_max_y_mps, P.v_max_z_mps)):
        assert max(abs(v[axis]) for v in speeds) <= lim + 1e-9
    assert max(abs(v[0]) for v in speeds) == pytest.approx(P.v_max_x_mps)


@pytest.mark.parametrize("physics", INTEGRATORS, ids=IDS)
@pytest.mark.parametrize("psi,c_My,c_Mx,attitude,axis,sign", [
    (0.0, 0.2, 0.0, "theta", 0, -1),          # nose up: accelerates south (−X)
    (0.0, -0.2, 0.0, "theta", 0, +1),         # nose down: north
    (0.0, 0.0, 0.2, "phi", 1, +1),            # right side down: east (+Y)
    (0.0, 0.0, -0.2, "phi", 1, -1),           # left side down: west
    (math.pi / 2, 0.2, 0.0, "theta", 1, -1),  # facing east, nose up: west (−Y)
])
def test_moment_coefficients_tilt_and_accelerate_the_right_way(physics, psi, c_My, c_Mx, attitude, axis, sign):
    veh = Vehicle(P, physics)
    veh.reset((0.0, 0.0, -50.0), psi)
    fly(veh, 0.1, (P.hover_c_T, c_My, c_Mx))
    s = fly(veh, 0.3, (P.hover_c_T, 0.0, 0.0))
    assert getattr(s, attitude) * math.copysign(1.0, c_My + c_Mx) > 0.05
    vel = (s.x_dot, s.y_dot)
    assert vel[axis] * sign > 0.1 and abs(vel[1 - axis]) < 1e-9


@pytest.mark.parametrize("physics", INTEGRATORS, ids=IDS)
def test_pure_thrust_never_yaws(physics):
    veh = Vehicle(P, physics)
    veh.reset((0.0, 0.0, -30.0), 1.234)
    rng = random.Random(5)
    for _ in range(200):
        veh.set_command(rng.uniform(-1, 1), 0.0, 0.0)
        veh.step_control()
        s = veh.snapshot()
        assert (s.psi, s.R, s.P, s.Q, s.theta, s.phi, s.M_z_Nm) == (1.234, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_rk4_and_bdf5_agree_on_a_manoeuvre():
    finals = []
    for physics in (PhysicsSettings(integrator="rk4", physics_substeps=10), INTEGRATORS[1]):   # the same 2 ms steps
        veh = Vehicle(P, physics)
        veh.reset((0.0, 0.0, -50.0), 0.3)
        rng = random.Random(11)
        for _ in range(100):
            veh.set_command(rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3))
            veh.step_control()
        finals.append(veh.snapshot())
    a, b = finals
    assert math.dist((a.x, a.y, a.z), (b.x, b.y, b.z)) < 1e-8


def test_flip_through_vertical_pitch_stays_finite_and_correct():
    p = dataclasses.replace(P, v_max_x_mps=1e3, v_max_y_mps=1e3, v_max_z_mps=1e3)
    veh = Vehicle(p, PhysicsSettings())
    veh.reset((0.0, 0.0, -500.0), 0.0)
    fly(veh, 0.2, (P.hover_c_T, 0.5, 0.0))        # spin up about y ...
    s0 = veh.snapshot()
    veh.disarm()                                   # ... then coast: no moment, Q constant
    s = fly(veh, 0.5)
    assert all(math.isfinite(v) for v in s.to_dict().values())
    a = s0.theta + s0.Q * 0.5                      # total pitch rotation, beyond 90°
    assert a > math.pi / 2 + 0.3 and abs(s.theta) <= math.pi / 2
    c, si = math.cos(a), math.sin(a)
    Ry = ((c, 0, si), (0, 1, 0), (-si, 0, c))
    R = frames.body_to_ned(frames.Euler(phi=s.phi, theta=s.theta, psi=s.psi))
    assert all(abs(R[i][j] - Ry[i][j]) < 1e-9 for i in range(3) for j in range(3))


# -- commands, time, determinism, snapshot --------------------------------------------------------

@pytest.mark.parametrize("bad,field", [((math.nan, 0, 0), "c_T"), ((0, 2.0, 0), "c_My"),
                                        ((0, 0, -math.inf), "c_Mx")])
def test_bad_commands_name_the_field_and_change_nothing(bad, field):
    veh = Vehicle(P, PhysicsSettings())
    veh.reset((0.0, 0.0, -10.0), 0.0)
    veh.set_command(0.1, 0.2, 0.3)
    before = veh.snapshot()
    with pytest.raises(ValueError, match=field):
        veh.set_command(*bad)
    assert veh.snapshot() == before


@pytest.mark.parametrize("start,yaw", [((0, 0, 1.0), 0.0), ((math.nan, 0, -1), 0.0), ((0, 0, -1), math.inf)])
def test_bad_resets_are_refused(start, yaw):
    veh = Vehicle(P, PhysicsSettings())
    before = veh.snapshot()
    with pytest.raises(ValueError):
        veh.reset(start, yaw)
    assert veh.snapshot() == before


def test_sim_time_is_whole_microseconds_and_keeps_running_across_resets():
    physics = PhysicsSettings(control_period_ms=20, physics_substeps=8)
    veh = Vehicle(P, physics)
    veh.step_physics()
    assert veh.sim_time_us == 2500
    veh.step_control()
    assert veh.sim_time_us == 22500
    veh.reset((0, 0, -5), 0)
    assert veh.sim_time_us == 22500 and veh.snapshot().t_s == 0.0225


@pytest.mark.parametrize("physics", INTEGRATORS, ids=IDS)
def test_same_reset_and_commands_give_bit_identical_states(physics):
    def episode(veh, seed):
        veh.reset((1.0, 2.0, -15.0), 0.4)
        rng = random.Random(seed)
        out = []
        for _ in range(150):
            veh.set_command(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1))
            veh.step_control()
            out.append(veh.snapshot()._replace(t_s=0.0))
        return out

    used = Vehicle(P, physics)
    episode(used, 1)                          # some other flight first (may crash)
    used.disarm()
    fresh = Vehicle(P, physics)
    assert episode(used, 2) == episode(fresh, 2)


def test_snapshot_to_dict_is_flat_numeric_json():
    veh = Vehicle(P, PhysicsSettings())
    veh.reset((0.0, 0.0, -10.0), 0.0)
    veh.set_command(-1.0, 1.0, 0.0)
    s = veh.snapshot()
    d = s.to_dict()
    assert d["omega1"] == s.omega[0] and "omega" not in d
    assert d["saturated"] == 1 and d["armed"] == 1 and d["crashed"] == 0
    assert all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in d.values())
    assert json.loads(json.dumps(d)) == d
    assert set(d) >= {"t_s", "x", "y", "z", "u", "v", "w", "theta", "phi", "psi", "P", "Q", "R",
                      "x_dot", "y_dot", "z_dot", "c_T", "c_My", "c_Mx", "T_N", "M_x_Nm", "M_y_Nm",
                      "on_ground"}


@pytest.mark.parametrize("theta", [0.3, 2.0])      # canonical as integrated; beyond 90°: canonicalised
def test_snapshot_fields_by_name(theta):
    """The snapshot (built positionally, for speed) puts every value in the field that names it."""
    from sitl.dynamics import ned_velocity
    from sitl.mixer import mix, rotor_wrench
    veh = Vehicle(P, PhysicsSettings())
    veh.reset((1.0, 2.0, -30.0), 0.5)
    veh.set_motion((1.5, -0.5, 0.25), 0.1, 0.2, 0.3, -0.4)
    veh.set_command(0.1, -0.2, 0.3)
    veh.step_control()
    st = list(veh._s)
    st[6] = theta
    veh._s = tuple(st)
    x, y, z, u, v, w, th, phi, psi, P_, Q, R = veh._s
    e = frames.canonical_euler(frames.Euler(phi=phi, theta=th, psi=psi))
    m = mix(P, 0.1, -0.2, 0.3)
    T, M_x, M_y, M_z = rotor_wrench(P, m.omega)
    x_dot, y_dot, z_dot = ned_velocity(veh._s)
    expected = dict(t_s=0.02, x=x, y=y, z=z, u=u, v=v, w=w, theta=e.theta, phi=e.phi, psi=e.psi, P=P_, Q=Q, R=R,
                    x_dot=x_dot, y_dot=y_dot, z_dot=z_dot, omega=m.omega, c_T=0.1, c_My=-0.2, c_Mx=0.3, T_N=T,
                    M_x_Nm=M_x, M_y_Nm=M_y, M_z_Nm=M_z, armed=True, on_ground=False, crashed=False,
                    saturated=m.saturated)
    assert veh.snapshot()._asdict() == expected
    assert (theta > math.pi / 2) == (e.theta != theta)


def test_vehicle_accepts_sim_settings_holding_physics():
    @dataclasses.dataclass
    class Sim:
        physics: PhysicsSettings

    veh = Vehicle(P, Sim(PhysicsSettings(physics_substeps=4)))
    veh.step_control()
    assert veh.sim_time_us == 20000


def test_vehicle_params_is_the_dataclass_loaded():
    assert isinstance(P, VehicleParams)
