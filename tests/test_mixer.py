"""Mixer (thesis §3.3.2): coefficients → targets (3.34–3.36) → rotor speeds (3.41), saturation."""
import itertools
import math

import pytest

from sitl.mixer import mix, rotor_wrench
from sitl.vehicle import load_vehicle_params

p = load_vehicle_params()


def realised(c_T, c_My, c_Mx):
    """Thrust and moments from the mixed rotor speeds, by eqs 3.37–3.40 written out here."""
    w1, w2, w3, w4 = (o * o for o in mix(p, c_T, c_My, c_Mx).omega)
    T = p.k_T * (w1 + w2 + w3 + w4)
    M_x = p.k_T * (w4 - w2) * p.arm_length_m
    M_y = p.k_T * (w1 - w3) * p.arm_length_m
    M_z = p.k_MT * (w1 - w2 + w3 - w4)
    return T, M_x, M_y, M_z


def test_targets_follow_3_34_to_3_36():
    assert mix(p, -1, 0, 0).T_target_N == pytest.approx(p.T_min_N)
    assert mix(p, 1, 0, 0).T_target_N == pytest.approx(p.T_max_N)
    assert mix(p, 0, 0, 0).T_target_N == pytest.approx((p.T_min_N + p.T_max_N) / 2)
    m = mix(p, 0, 0.5, -0.25)
    assert m.M_y_target_Nm == pytest.approx(0.5 * p.My_max_Nm)
    assert m.M_x_target_Nm == pytest.approx(-0.25 * p.Mx_max_Nm)


GRID = [(c_T, c_My, c_Mx) for c_T in (-0.45, -0.2, 0.0, 0.2, 0.4)
        for c_My in (-1.0, -0.3, 0.0, 0.7, 1.0) for c_Mx in (-1.0, 0.0, 0.5, 1.0)]


@pytest.mark.parametrize("c", GRID)
def test_mixed_rotor_speeds_reproduce_the_targets_and_zero_yaw(c):
    m = mix(p, *c)
    assert not m.saturated
    T, M_x, M_y, M_z = realised(*c)
    assert T == pytest.approx(m.T_target_N, rel=1e-12)
    assert M_x == pytest.approx(m.M_x_target_Nm, abs=1e-12)
    assert M_y == pytest.approx(m.M_y_target_Nm, abs=1e-12)
    assert M_z == pytest.approx(0.0, abs=1e-15)
    assert rotor_wrench(p, m.omega) == pytest.approx((T, M_x, M_y, M_z), abs=1e-12)


def test_rotor_layout_signs():
    m = mix(p, 0, 0.5, 0)      # nose up: more thrust on R1 (+x) than R3 (−x)
    assert m.omega[0] > m.omega[2] and m.omega[1] == m.omega[3]
    m = mix(p, 0, 0, 0.5)      # right side down: more thrust on R4 (−y) than R2 (+y)
    assert m.omega[3] > m.omega[1] and m.omega[0] == m.omega[2]


@pytest.mark.parametrize("c_T", [-1.0, -0.5, 0.0, 0.3, 1.0])
def test_pure_thrust_has_four_equal_rotors_and_no_yaw(c_T):
    m = mix(p, c_T, 0, 0)
    assert len(set(m.omega)) == 1 and not m.saturated
    assert rotor_wrench(p, m.omega)[1:] == (0.0, 0.0, 0.0)


def test_documented_non_saturating_band_near_hover():
    # vehicle.yaml: full roll and pitch together do not saturate for c_T in [-0.49, 0.40]
    for c_T in (-0.48, p.hover_c_T, 0.40):
        for c_My, c_Mx in itertools.product((-1, 1), repeat=2):
            assert not mix(p, c_T, c_My, c_Mx).saturated
    assert mix(p, -0.5, 1, 0).saturated and mix(p, 0.45, 0, -1).saturated


def test_low_thrust_big_moment_clamps_a_rotor_to_zero():
    m = mix(p, -1, 1, 0)
    assert m.saturated and m.omega[2] == 0.0
    T, _, M_y, M_z = realised(-1, 1, 0)
    assert M_y < m.M_y_target_Nm and T > m.T_target_N and M_z > 0   # targets not met, yaw appears


def test_high_thrust_big_moment_clamps_a_rotor_to_omega_max():
    m = mix(p, 1, 0, -1)
    assert m.saturated and m.omega[1] == p.omega_max_rad_s
    T, M_x, _, _ = realised(1, 0, -1)
    assert T < m.T_target_N and M_x > m.M_x_target_Nm


def test_saturation_never_gives_nan_or_out_of_range_speeds():
    values = [i / 10 for i in range(-10, 11)]
    for c in itertools.product(values, repeat=3):
        m = mix(p, *c)
        assert all(math.isfinite(o) and 0.0 <= o <= p.omega_max_rad_s for o in m.omega), c


@pytest.mark.parametrize("field,index", [("c_T", 0), ("c_My", 1), ("c_Mx", 2)])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), 1.0001, -1.5, "x", None])
def test_bad_coefficients_name_the_field(field, index, bad):
    c = [0.0, 0.0, 0.0]
    c[index] = bad
    with pytest.raises(ValueError, match=field):
        mix(p, *c)
