"""Frames: rotation matrices (3.25/3.26), Euler rates (3.27/3.28), quaternions, ENU/FLU."""
import math
import random

import pytest

from sitl import frames

RNG = random.Random(7)
E = frames.Euler
ATTITUDES = [E(theta=RNG.uniform(-1.5, 1.5), phi=RNG.uniform(-3.1, 3.1), psi=RNG.uniform(-3.1, 3.1)) for _ in range(50)]


def matmul(a, b):
    return tuple(tuple(sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)) for i in range(3))


def close(a, b, tol=1e-12):
    return all(abs(x - y) <= tol for ra, rb in zip(a, b) for x, y in zip(ra, rb))


IDENTITY = ((1, 0, 0), (0, 1, 0), (0, 0, 1))


def elementary(e):
    """Rz(psi) Ry(theta) Rx(phi) built from the three elementary rotations of eq 3.25."""
    theta, phi, psi = e.theta, e.phi, e.psi
    c, s = math.cos, math.sin
    Rz = ((c(psi), -s(psi), 0), (s(psi), c(psi), 0), (0, 0, 1))
    Ry = ((c(theta), 0, s(theta)), (0, 1, 0), (-s(theta), 0, c(theta)))
    Rx = ((1, 0, 0), (0, c(phi), -s(phi)), (0, s(phi), c(phi)))
    return matmul(Rz, matmul(Ry, Rx))


@pytest.mark.parametrize("att", ATTITUDES[:10])
def test_body_to_ned_is_the_zyx_product_of_eq_3_25(att):
    assert close(frames.body_to_ned(att), elementary(att))


@pytest.mark.parametrize("att", ATTITUDES)
def test_3_25_and_3_26_are_inverses(att):
    R, Rt = frames.body_to_ned(att), frames.ned_to_body(att)
    assert close(matmul(R, Rt), IDENTITY)
    assert close(matmul(Rt, R), IDENTITY)
    vec = (1.5, -2.0, 0.25)
    back = frames.rotate(Rt, *frames.rotate(R, *vec))
    assert all(abs(a - b) < 1e-12 for a, b in zip(back, vec))


def test_euler_sign_conventions():
    # pitch up: the nose (body x) points up, i.e. toward -Z in NED
    nose = frames.rotate(frames.body_to_ned(E(theta=0.3, phi=0.0, psi=0.0)), 1, 0, 0)
    assert nose[2] < 0 and nose[0] > 0
    # roll right: the right side (body y) goes down (+Z)
    right = frames.rotate(frames.body_to_ned(E(theta=0.0, phi=0.3, psi=0.0)), 0, 1, 0)
    assert right[2] > 0
    # yaw 90°: the nose points east (+Y)
    nose = frames.rotate(frames.body_to_ned(E(theta=0.0, phi=0.0, psi=math.pi / 2)), 1, 0, 0)
    assert abs(nose[1] - 1) < 1e-12


@pytest.mark.parametrize("att", ATTITUDES)
def test_3_27_and_3_28_are_inverses(att):
    rates = (0.7, -1.3, 2.1)
    euler_rates = frames.euler_rates_from_body_rates(att, *rates)
    back = frames.body_rates_from_euler_rates(att, euler_rates)
    assert all(abs(a - b) < 1e-9 for a, b in zip(back, rates))


@pytest.mark.parametrize("att", ATTITUDES[:20])
def test_euler_rates_reproduce_the_body_angular_velocity(att):
    # Kinematics: dR/dt = R [omega]x with omega = (P, Q, R) in body axes. Advance the angles with
    # eq 3.28 over a tiny dt (central difference) and compare with R [omega]x.
    P, Q, R = 0.4, -0.9, 1.7
    d = frames.euler_rates_from_body_rates(att, P, Q, R)
    dt = 1e-6
    Rp = frames.body_to_ned(E(*(a + b * dt for a, b in zip(att, d))))
    Rm = frames.body_to_ned(E(*(a - b * dt for a, b in zip(att, d))))
    dR = tuple(tuple((Rp[i][j] - Rm[i][j]) / (2 * dt) for j in range(3)) for i in range(3))
    skew = ((0, -R, Q), (R, 0, -P), (-Q, P, 0))
    assert close(dR, matmul(frames.body_to_ned(att), skew), tol=1e-6)


@pytest.mark.parametrize("att", ATTITUDES)
def test_quaternion_matches_rotation_matrix(att):
    q = frames.quaternion_from_euler(att)
    assert abs(sum(c * c for c in q) - 1) < 1e-12
    assert close(frames.rotation_from_quaternion(q), frames.body_to_ned(att))


@pytest.mark.parametrize("att", [E(theta=2.0, phi=0.5, psi=-1.0), E(theta=-2.5, phi=3.0, psi=7.0),
                                 E(theta=0.1, phi=-4.0, psi=10.0), E(theta=1.2, phi=0.3, psi=0.4)])
def test_canonical_euler_is_the_same_attitude_in_range(att):
    c = frames.canonical_euler(att)
    assert -math.pi / 2 <= c.theta <= math.pi / 2
    assert -math.pi <= c.phi < math.pi and -math.pi <= c.psi < math.pi
    assert close(frames.body_to_ned(c), frames.body_to_ned(att))


def test_canonical_euler_leaves_in_range_angles_bit_identical():
    att = E(theta=0.3, phi=-1.1, psi=2.9)
    assert frames.canonical_euler(att) == att


@pytest.mark.parametrize("att", ATTITUDES[:10])
def test_enu_flu_quaternion_matches_axis_swaps(att):
    q = frames.quaternion_ned_frd_to_enu_flu(frames.quaternion_from_euler(att))
    M = frames.rotation_from_quaternion(q)
    R = frames.body_to_ned(att)
    for flu in ((1, 0, 0), (0, 1, 0), (0, 0, 1), (0.3, -0.7, 2.0)):
        frd = frames.frd_to_flu(*flu)        # FRD <-> FLU is its own inverse
        expected = frames.ned_to_enu(*frames.rotate(R, *frd))
        got = frames.rotate(M, *flu)
        assert all(abs(a - b) < 1e-12 for a, b in zip(got, expected))


def test_level_north_facing_vehicle_in_enu_faces_north():
    q = frames.quaternion_ned_frd_to_enu_flu(frames.quaternion_from_euler(E(0.0, 0.0, 0.0)))
    # FLU forward (1, 0, 0) must point north = ENU (0, 1, 0); up stays up
    M = frames.rotation_from_quaternion(q)
    assert all(abs(a - b) < 1e-12 for a, b in zip(frames.rotate(M, 1, 0, 0), (0, 1, 0)))
    assert all(abs(a - b) < 1e-12 for a, b in zip(frames.rotate(M, 0, 0, 1), (0, 0, 1)))
