"""The array forms of the task (observation, advance angle, tilt, terminal rules, rewards): each row of
a batch of n vehicles is the bits of the same vehicle computed alone, wherever it sits in the batch
and whatever the other rows are. This is what lets N vehicles fly each episode exactly as one does."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agent.mdp.observation import ObservationBuilder
from agent.mdp.rewards import reward, reward_rows
from agent.mdp.task import (REASON_CODE, REASON_NAMES, TaskConfig, advance_angle_deg, advance_angle_deg_rows,
                        load_task_config, terminal, terminal_rows, tilt_deg, tilt_deg_rows)
from sitl.frames import Euler, body_to_ned

N = 37          # not a multiple of any SIMD width: a tail is left over


def random_states(rng, n, target):
    pos = target + rng.normal(size=(n, 3)) * rng.choice([0.01, 1.0, 8.0], size=(n, 1))
    vel = rng.normal(size=(n, 3)) * 3.0
    vel[rng.random(n) < 0.1] = 0.0                       # at rest: the 90° branch
    pos[rng.random(n) < 0.05] = target                   # at the target: the 0° branch
    euler = rng.uniform(-3.0, 3.0, size=(n, 3))
    rates = rng.normal(size=(n, 3))
    prev = rng.uniform(-1.0, 1.0, size=(n, 3))
    prev[rng.random(n) < 0.2] = np.nan                   # no previous action (the first step)
    return pos, vel, euler, rates, prev


def shuffled_batches(rng, n):
    """Index sets: every row alone, the whole batch, and random sub-batches in random order."""
    yield from ([i] for i in range(n))
    yield list(range(n))
    for _ in range(10):
        yield list(rng.permutation(n)[:int(rng.integers(2, n + 1))])


@pytest.mark.parametrize("cfg", [TaskConfig(), TaskConfig(obs_attitude="sincos", obs_line_of_sight=True),
                                 TaskConfig(obs_attitude="euler", obs_normalization="scale01",
                                            obs_prev_action=False, obs_near_field_m=0.0)])
def test_observation_rows_are_each_vehicles_own_bits(cfg):
    rng = np.random.default_rng(5)
    target = np.array(cfg.target_ned)
    pos, vel, euler, rates, prev = random_states(rng, N, target)
    ob = ObservationBuilder(cfg)
    alone = np.stack([ob.build(pos[i], vel[i], Euler(*euler[i]), rates[i], target,
                               None if np.isnan(prev[i]).any() else prev[i]) for i in range(N)])
    assert alone.shape == (N, ob.obs_dim) and np.isfinite(alone).all()
    for rows in shuffled_batches(rng, N):
        batch = ob.build_rows(pos[rows], vel[rows], euler[rows], rates[rows], target, prev[rows])
        assert np.array_equal(batch, alone[rows])


def test_the_rotation_features_are_sitl_frames_body_to_ned_bit_for_bit():
    """The observation's rotation matrix (eq 3.25) as sitl.frames computes it for the vehicle."""
    cfg = TaskConfig(obs_near_field_m=0.0, obs_prev_action=False)
    ob = ObservationBuilder(cfg)
    rng = np.random.default_rng(2)
    euler = rng.uniform(-3.2, 3.2, size=(200, 3))
    raw = ob.raw_rows(np.zeros((200, 3)), np.zeros((200, 3)), euler, np.zeros((200, 3)), (0.0, 0.0, 0.0))
    expected = np.array([[x for row in body_to_ned(Euler(*e)) for x in row] for e in euler])
    assert np.array_equal(raw[:, 6:15], expected)


def test_advance_angle_and_tilt_rows_are_each_vehicles_own_bits():
    rng = np.random.default_rng(7)
    target = np.array([1.0, -2.0, -30.0])
    pos, vel, euler, _, _ = random_states(rng, N, target)
    angle = np.array([advance_angle_deg(vel[i], pos[i], target) for i in range(N)])
    tilt = np.array([tilt_deg(euler[i, 0], euler[i, 1]) for i in range(N)])
    assert (angle == 0.0).any() and (angle == 90.0).any() and ((angle > 0) & (angle < 180)).any()
    for rows in shuffled_batches(rng, N):
        assert np.array_equal(advance_angle_deg_rows(vel[rows], pos[rows], target), angle[rows])
        assert np.array_equal(tilt_deg_rows(euler[rows, 0], euler[rows, 1]), tilt[rows])


def test_terminal_rows_are_the_rules_of_each_vehicle_in_priority_order():
    cfg = dataclasses.replace(TaskConfig(), tilt_limit_deg=60.0, max_distance_m=20.0)
    rng = np.random.default_rng(3)
    n = 400
    step = rng.integers(1, 1600, n)
    t = step * 0.02
    d = rng.choice([0.3, 0.5, 0.50001, 5.0, 25.0], n)
    angle = rng.choice([10.0, 90.0, 90.5, 170.0], n)
    crashed = rng.random(n) < 0.1
    tilt = rng.choice([10.0, 60.0, 61.0], n)
    terminated, truncated, reason = terminal_rows(step, t, d, angle, crashed, cfg, tilt)
    got = [(bool(a), bool(b), REASON_NAMES[c]) for a, b, c in zip(terminated, truncated, reason)]
    assert got == [terminal(int(step[i]), t[i], d[i], angle[i], bool(crashed[i]), cfg, tilt[i]) for i in range(n)]
    assert {r for *_, r in got} == {None, "success", "diverged", "crash", "tilted", "lost", "timeout"}


@pytest.mark.parametrize("model", ["model1", "model2", "model3", "progress", "min_time"])
def test_reward_rows_are_each_vehicles_own_bits(model):
    cfg = dataclasses.replace(load_task_config().training(), reward_model=model, smoothness_gain=0.2,
                              rate_cost=0.05, time_to_go_gain=0.5, success_speed_bonus=0.1,
                              pass_penalty=3.0, pass_radius_m=6.0)
    rng = np.random.default_rng(11)
    n = N
    prev_d, d = rng.uniform(0.0, 12.0, n), rng.uniform(0.0, 12.0, n)
    angle = rng.uniform(0.0, 180.0, n)
    steps = rng.integers(1, 300, n)
    codes = rng.choice([REASON_CODE[r] for r in REASON_NAMES], n).astype(np.int8)
    action, prev = rng.uniform(-1, 1, (n, 3)), rng.uniform(-1, 1, (n, 3))
    prev[rng.random(n) < 0.3] = np.nan
    rates, closing = rng.normal(size=(n, 2)), (rng.normal(size=n), rng.normal(size=n))
    alone = np.array([reward(model, cfg, prev_d[i], d[i], angle[i], int(steps[i]), 0.02, REASON_NAMES[codes[i]],
                             action[i], None if np.isnan(prev[i]).any() else prev[i], tuple(rates[i]),
                             (closing[0][i], closing[1][i])) for i in range(n)])
    assert np.isfinite(alone).all()
    for rows in shuffled_batches(rng, n):
        got = reward_rows(model, cfg, prev_d[rows], d[rows], angle[rows], steps[rows], 0.02, codes[rows],
                          action[rows], prev[rows], rates[rows], (closing[0][rows], closing[1][rows]))
        assert np.array_equal(got, alone[rows])


def test_array_functions_fall_back_to_maths_own_where_numpy_gives_other_bits():
    """agent.mdp.rowmath: a numpy function that disagrees with math's on the probe is replaced by math's,
    element by element, so one vehicle (floats) and many (arrays) keep the same bits on any CPU."""
    import math

    from agent.mdp.rowmath import _PROBE, _agreeing
    x = np.random.default_rng(1).uniform(-5.0, 5.0, 200)
    off = _agreeing(lambda v: np.nextafter(np.sin(v), np.inf), math.sin, _PROBE)    # one ulp off everywhere
    got = off(x)
    assert got.dtype == np.float64 and np.array_equal(got, [math.sin(v) for v in x])
