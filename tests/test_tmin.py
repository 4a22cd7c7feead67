"""T_min (agent/mdp/tmin.py) against the closed form, exact 1-D solutions, independent bounds and a brute force."""
import itertools
import math

import numpy as np
import pytest
import torch

from conftest import integration_fixture
from agent.mdp.tmin import Ahead, _solve_block_tridiagonal, _t_min_numeric, t_min, t_min_many, t_min_unlimited

G = 9.81
K_IRIS = 28.2656 / (1.5 * 9.81)          # sitl/configs/vehicle.yaml: T_max / (m g) = 1.921
VMAX_IRIS = (12.0, 12.0, 3.0)
TARGET = np.array([0.0, 0.0, -30.0])


def iris_jobs(starts):
    """t_min's arguments for each start toward TARGET with the Iris's k and speed limits."""
    return [(tuple(start), tuple(TARGET), K_IRIS, G, VMAX_IRIS) for start in starts]


def sphere_starts(rng, n):
    """``n`` random starts on the sphere of radius 10 m around TARGET."""
    return [tuple(TARGET + 10.0 * d / np.linalg.norm(d)) for d in rng.normal(size=(n, 3))]


def one_axis_time(dist, accel, vmax):
    """Exact 1-D rest-to-pass time: full acceleration, then cruise at vmax once reached."""
    if dist <= vmax ** 2 / (2 * accel):
        return math.sqrt(2 * dist / accel)
    return vmax / (2 * accel) + dist / vmax


@pytest.mark.parametrize("k, r, elev_deg", [(2.0, 5.0, 26.565), (2.0, 10.0, 0.0), (2.0, 10.0, 90.0),
                                            (2.0, 10.0, -90.0), (1.5, 1.0, 0.0), (3.0, 20.0, 90.0)])
def test_closed_form_matches_notes(k, r, elev_deg):
    # docs/time-optimal-bound.md: A = g(sqrt(k^2 - cos^2 phi) - sin phi), T = sqrt(2r/A).
    phi = math.radians(elev_deg)
    start = TARGET - r * np.array([math.cos(phi), 0.0, -math.sin(phi)])    # target seen at elevation phi
    A = G * (math.sqrt(k ** 2 - math.cos(phi) ** 2) - math.sin(phi))
    assert t_min_unlimited(start, TARGET, k, G) == pytest.approx(math.sqrt(2 * r / A), rel=1e-12)
    assert t_min(start, TARGET, k, G, None) == pytest.approx(math.sqrt(2 * r / A), rel=1e-12)
    # table values of the notes (k = 2, r = 10: horizontal 1.08 s, up 1.43 s)
    if (k, r) == (2.0, 10.0) and elev_deg in (0.0, 90.0):
        assert t_min_unlimited(start, TARGET, k, G) == pytest.approx({0.0: 1.08, 90.0: 1.43}[elev_deg], abs=0.005)


@pytest.mark.parametrize("delta", [(3.0, 1.0, -2.0), (0.0, 0.0, 10.0), (-4.0, 6.0, 1.0)])
def test_numeric_program_reproduces_closed_form_when_limits_are_inactive(delta):
    delta = np.array(delta)
    exact = t_min_unlimited(-delta, np.zeros(3), 2.0, G)
    T = _t_min_numeric(delta[None], 2.0, G, np.array([100.0, 100.0, 100.0]), 48, 1e-6)[0]
    assert T == pytest.approx(exact, rel=1e-5)


@pytest.mark.parametrize("dz, accel", [(-10.0, (K_IRIS - 1) * G), (10.0, (K_IRIS + 1) * G)])
def test_vertical_flight_is_the_exact_one_axis_solution(dz, accel):
    # Straight up (dz < 0) the best net acceleration is (k-1)g, straight down (k+1)g, then cruise at 3 m/s.
    start = TARGET - np.array([0.0, 0.0, dz])
    exact = one_axis_time(abs(dz), accel, 3.0)
    assert t_min(start, TARGET, K_IRIS, G, VMAX_IRIS) == pytest.approx(exact, rel=2e-3)
    assert t_min(start, TARGET, K_IRIS, G, VMAX_IRIS, n_steps=192) == pytest.approx(exact, rel=5e-4)


def test_independent_lower_bounds_and_discretisation_over_the_sphere():
    rng = np.random.default_rng(3)
    for _ in range(6):
        d = rng.standard_normal(3)
        d *= 10.0 / np.linalg.norm(d)
        T = t_min(TARGET - d, TARGET, K_IRIS, G, VMAX_IRIS)
        # Each axis alone: |w_x|, |w_y| <= k g; w_z in [g - k g, g + k g]; |v_i| <= v_max_i.
        az = (K_IRIS + 1) * G if d[2] > 0 else (K_IRIS - 1) * G
        axis_bounds = [one_axis_time(abs(d[0]), K_IRIS * G, 12.0), one_axis_time(abs(d[1]), K_IRIS * G, 12.0),
                       one_axis_time(abs(d[2]), az, 3.0)]
        assert T >= max(axis_bounds) * (1 - 1e-9)
        assert T >= t_min_unlimited(TARGET - d, TARGET, K_IRIS, G) * (1 - 1e-9)
        fine = t_min(TARGET - d, TARGET, K_IRIS, G, VMAX_IRIS, n_steps=192)
        assert fine <= T * (1 + 1e-4)                       # more pieces can only help ...
        assert T <= fine * 1.01                             # ... and 48 are within 1 %


def brute_force_xz(delta_xz, k, vmax_xz, pieces=4, n_dirs=28, n_support=360, lo=0.5, hi=2.0):
    """Independent check: enumerate every sequence of `pieces` equal-time constant controls from a
    discrete set (full thrust in n_dirs directions, or hover) in the x-z plane, keep those that
    respect the speed box at the piece ends, and bisect on T for Δ inside the convex hull of
    their end points (tested with n_support directions). Convex combinations of feasible
    control sequences are feasible and end at the same combination of end points, so Δ in the
    hull means Δ is truly reachable at T: the result is an upper bound on T_min."""
    ang = np.linspace(0.0, 2 * np.pi, n_dirs, endpoint=False)
    controls = np.concatenate([np.stack([k * G * np.cos(ang), G + k * G * np.sin(ang)], axis=1), [[0.0, 0.0]]])
    seq = controls[np.array(list(itertools.product(range(len(controls)), repeat=pieces)))]   # (S, pieces, 2)
    c = np.linspace(0.0, 2 * np.pi, n_support, endpoint=False)
    C = np.stack([np.cos(c), np.sin(c)])

    def reachable(T):
        h = T / pieces
        ok = np.all(np.abs(h * np.cumsum(seq, axis=1)) <= np.asarray(vmax_xz) + 1e-12, axis=(1, 2))
        ends = np.einsum("skd,k->sd", seq[ok], h * h * (pieces - np.arange(pieces) - 0.5))
        support = (torch.from_numpy(ends) @ torch.from_numpy(C)).amax(dim=0).numpy()   # torch: 1-thread GEMM
        return bool(np.all(delta_xz @ C <= support))

    assert reachable(hi), "brute force: start the bisection from a reachable time"
    while hi - lo > 1e-4:             # hi stays a reachable time throughout
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if reachable(mid) else (mid, hi)
    return hi


def test_far_horizontal_target_beats_any_constant_direction_and_matches_brute_force():
    # Horizontal, 10 m: vx saturates at 12 m/s. A constant direction holding altitude has
    # horizontal acceleration g sqrt(k^2 - 1); the optimum tilts further (drops) while accelerating
    # and climbs back while cruising, so it is faster than every constant-direction flight.
    d = np.array([10.0, 0.0, 0.0])
    T = t_min(TARGET - d, TARGET, K_IRIS, G, VMAX_IRIS)
    level = one_axis_time(10.0, G * math.sqrt(K_IRIS ** 2 - 1), 12.0)
    assert T < level - 0.01
    assert T > one_axis_time(10.0, K_IRIS * G, 12.0)              # all thrust horizontal: impossible bound
    threads = torch.get_num_threads()
    torch.set_num_threads(1)            # numpy's threaded BLAS crawls on a busy 2-core machine
    try:
        T_bf = brute_force_xz(np.array([10.0, 0.0]), K_IRIS, (12.0, 3.0))
    finally:
        torch.set_num_threads(threads)
    assert T <= T_bf * (1 + 1e-3)           # 4 divides 48: the brute force's controls are among ours
    assert T_bf <= T * 1.03                 # and a coarse exhaustive search lands close above it,
    assert T_bf < level                     # itself faster than any constant direction


@integration_fixture
def ahead():
    """``ahead(jobs)``: an agent.mdp.tmin.Ahead (agent-fly's evaluations: T_min computed in a forked helper
    while flying), closed at teardown if the test did not close it."""
    made = []

    def make(jobs):
        made.append(Ahead(jobs))
        return made[-1]
    yield make
    for a in made:
        a.close()


def test_ahead_gives_the_same_bits_as_a_call_here_and_none_for_what_it_was_not_given(ahead):
    jobs = iris_jobs(sphere_starts(np.random.default_rng(3), 4))
    ahead = ahead(jobs)
    try:
        for job in reversed(jobs):                       # any order: it reads on up to the one asked for
            assert ahead.get(job) == t_min(*job)         # exactly (same code, same inputs)
        assert ahead.get(((1.0, 2.0, -20.0), tuple(TARGET), K_IRIS, G, VMAX_IRIS)) is None
    finally:
        ahead.close()
    assert ahead.get(jobs[0]) == t_min(*jobs[0])         # kept after the helper is gone


def test_ahead_without_waiting_answers_none_until_the_helper_has_sent_a_value(ahead):
    jobs = iris_jobs(sphere_starts(np.random.default_rng(4), 3))
    ahead = ahead(jobs)
    try:
        first = ahead.get(jobs[-1], wait=False)            # asked at once: the helper has just started
        assert first is None or first == t_min(*jobs[-1])
        assert ahead.get(jobs[-1]) == t_min(*jobs[-1])       # waiting: the value
        assert [ahead.get(job, wait=False) for job in jobs] == [t_min(*job) for job in jobs]
    finally:
        ahead.close()


def test_ahead_without_its_helper_answers_none(ahead):
    job = ((10.0, 0.0, -30.0), tuple(TARGET), K_IRIS, G, VMAX_IRIS)
    ahead = ahead([job])
    ahead.close()                                        # gone before it said anything
    assert ahead.get(job) in (None, t_min(*job))


@pytest.mark.parametrize("n", [1, 2, 3, 5, 6, 7, 48])
def test_block_tridiagonal_solver_equals_a_dense_solve(n):
    # The Newton systems' solver (block cyclic reduction) against numpy's dense solve of the same matrix.
    rng = np.random.default_rng(n)
    b, m = 2, 5
    D = rng.normal(size=(b, n, 3, 3))
    D = D @ np.swapaxes(D, -1, -2) + 6.0 * np.eye(3)            # diagonal blocks: symmetric, dominant
    O = rng.normal(size=(b, n - 1, 3, 3))                        # off-diagonal blocks: any (not symmetric)
    dense = np.zeros((b, 3 * n, 3 * n))
    for k in range(n):
        dense[:, 3 * k:3 * k + 3, 3 * k:3 * k + 3] = D[:, k]
    for k in range(n - 1):
        dense[:, 3 * k:3 * k + 3, 3 * k + 3:3 * k + 6] = O[:, k]
        dense[:, 3 * k + 3:3 * k + 6, 3 * k:3 * k + 3] = np.swapaxes(O[:, k], -1, -2)
    R = rng.normal(size=(b, n, 3, m))
    Z = _solve_block_tridiagonal(D, O, R)
    expected = np.linalg.solve(dense, R.reshape(b, 3 * n, m)).reshape(b, n, 3, m)
    assert np.abs(Z - expected).max() < 1e-12


def test_many_starts_side_by_side_give_the_same_bits_as_each_alone():
    # One start's T_min must not depend on the batch it was solved in (agent-fly, the trainer's
    # evaluations and Ray workers batch different sets of starts): bit for bit, any order, any subset.
    rng = np.random.default_rng(11)
    starts = sphere_starts(rng, 9)
    starts.append((0.0, 0.0, -20.0))                             # straight up: a limit binds, 1-D solution
    starts.append(tuple(TARGET + np.array([0.3, 0.0, 0.0])))     # near: no limit binds, the closed form
    jobs = iris_jobs(starts)
    alone = [t_min(*job) for job in jobs]
    assert t_min_many(jobs) == alone
    order = rng.permutation(len(jobs))
    assert t_min_many([jobs[i] for i in order]) == [alone[i] for i in order]
    assert t_min_many(jobs[3:7]) == alone[3:7]
    assert t_min_many([]) == []
