"""Integrators: measured convergence order on problems with analytic solutions."""
import math

import pytest

from sitl.integrators import BDF5, RK4, make_integrator


def oscillator(y):                    # q' = p, p' = −q: q = cos t, p = −sin t from (1, 0)
    return [y[1], -y[0]]


def decay(y):                         # y' = −y: y = e^{−t}
    return [-y[0]]


PROBLEMS = {
    "oscillator": (oscillator, [1.0, 0.0], lambda t: [math.cos(t), -math.sin(t)]),
    "decay": (decay, [1.0], lambda t: [math.exp(-t)]),
}
T_END = 4.0


def global_error(integrator, problem, n):
    f, y0, exact = PROBLEMS[problem]
    integrator.reset()
    h, y = T_END / n, list(y0)
    for _ in range(n):
        y = integrator.step(f, y, h)
    return max(abs(a - b) for a, b in zip(y, exact(T_END)))


def measured_order(integrator, problem, steps):
    """Least-squares slope of log(error) against log(h)."""
    xs = [math.log(T_END / n) for n in steps]
    ys = [math.log(global_error(integrator, problem, n)) for n in steps]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)


@pytest.mark.parametrize("problem", PROBLEMS)
def test_rk4_is_fourth_order(problem):
    assert measured_order(RK4(), problem, [20, 40, 80, 160]) == pytest.approx(4.0, abs=0.2)


@pytest.mark.parametrize("problem", PROBLEMS)
def test_bdf5_with_rk4_startup_is_fifth_order(problem):
    assert measured_order(BDF5("rk4"), problem, [40, 80, 160, 320]) == pytest.approx(5.0, abs=0.3)


@pytest.mark.parametrize("problem", PROBLEMS)
def test_bdf5_with_bdf_startup_is_limited_to_second_order(problem):
    # The BDF1 (implicit Euler) first step has local error O(h^2), which then dominates.
    assert measured_order(BDF5("bdf"), problem, [40, 80, 160, 320]) == pytest.approx(2.0, abs=0.3)


def test_bdf5_steps_satisfy_eq_3_33():
    f, y0, _ = PROBLEMS["oscillator"]
    h, ys = 0.01, [list(y0)]
    bdf = BDF5("rk4")
    for _ in range(6):
        ys.append(bdf.step(f, ys[-1], h))
    n = len(ys) - 2                                   # last step: y_{n+1} from y_n … y_{n−4}
    y1, yn = ys[n + 1], ys[n - 4:n + 1][::-1]        # yn = [y_n, y_{n−1}, …, y_{n−4}]
    fy = f(y1)
    for i in range(2):
        rhs = 60 / 137 * (h * fy[i] + 5 * yn[0][i] - 5 * yn[1][i] + 10 / 3 * yn[2][i]
                          - 5 / 4 * yn[3][i] + 1 / 5 * yn[4][i])
        assert abs(y1[i] - rhs) < 1e-13


def test_reset_clears_the_history():
    f, y0, _ = PROBLEMS["oscillator"]
    fresh, used = BDF5("rk4"), BDF5("rk4")
    y = list(y0)
    for _ in range(10):
        y = used.step(f, y, 0.05)
    used.reset()
    a, b = list(y0), list(y0)
    for _ in range(8):
        a, b = fresh.step(f, a, 0.05), used.step(f, b, 0.05)
        assert a == b


def test_make_integrator_selects_and_rejects():
    assert isinstance(make_integrator("rk4"), RK4)
    assert make_integrator("bdf5", "bdf").startup == "bdf"
    with pytest.raises(ValueError, match="integrator"):
        make_integrator("euler")
    with pytest.raises(ValueError, match="bdf5_startup"):
        make_integrator("bdf5", "euler")
