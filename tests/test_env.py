"""SitlEnv over a real `sitl-run --lockstep` (conftest's `link`): spaces, starts on the sphere, the four outcomes, T_min,
the moment scale, and the training mode (its own starts, some in motion, and its own rules)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from agent.vehicles.env import SitlEnv
from agent.mdp.task import Motion, load_task_config
from agent.mdp.tmin import t_min

DT = 0.02


def make_env(link, **task):
    """One decision per control period, full moment authority (the thesis's), unless ``task`` says otherwise."""
    task = {"action_repeat": 1, "action_moment_scale": 1.0, **task}
    return SitlEnv(link, dataclasses.replace(load_task_config(), **task), compute_t_min=False)


def test_spaces_and_random_starts_on_the_sphere(link):
    env = make_env(link)
    assert env.action_space.shape == (3,) and env.action_space.low.min() == -1 and env.action_space.high.max() == 1
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs) and obs.dtype == np.float32
    starts = []
    for _ in range(5):
        env.reset()
        starts.append(env.start)
        # the vehicle really is there (float32 on the wire), at rest
        assert math.dist(env.state.position, env.target) == pytest.approx(10.0, abs=1e-4)
        assert env.state.velocity == (0.0, 0.0, 0.0)
    assert len({tuple(s) for s in starts}) == 5
    env.reset(seed=3)
    first = env.start
    env.reset(seed=3)
    assert np.array_equal(first, env.start)         # seeded: reproducible starts


def test_hover_step_info_and_timeout_truncation(link):
    env = make_env(link, time_limit_s=0.5)
    env.reset(options={"start": (0.0, 10.0, -30.0)})
    for i in range(1, 26):
        obs, r, terminated, truncated, info = env.step(np.zeros(3))
        assert info["t"] == pytest.approx(i * DT) and info["steps"] == i
        assert info["distance"] == pytest.approx(10.0, abs=1e-4)      # hover holds still
        if i < 25:
            assert not (terminated or truncated) and info["reason"] is None
    assert truncated and not terminated and info["reason"] == "timeout" and not info["success"]


def test_descending_onto_the_target_is_a_success(link):
    env = make_env(link, radius_m=1.0, terminal_distance_m=0.5)
    env.reset(options={"start": (0.0, 0.0, -31.0)})                   # 1 m above the target
    for _ in range(100):
        obs, r, terminated, truncated, info = env.step(np.array([-1.0, 0.0, 0.0]))
        if terminated or truncated:
            break
    assert terminated and info["reason"] == "success" and info["success"]
    assert 0.4 <= info["distance"] <= 0.5          # a step at most 3 m/s x 0.02 s inside the sphere
    # falling from rest at a = g - T_min/m: 0.5 m takes sqrt(2 * 0.5 / a) (before the 3 m/s limit)
    a = link.info.g_mps2 - link.info.T_min_N / link.info.mass_kg
    assert info["t"] == pytest.approx(math.sqrt(1.0 / a), abs=DT)


def test_flying_away_diverges_after_50_steps(link):
    env = make_env(link)
    env.reset(options={"start": (0.0, 0.0, -20.0)})                   # below the target
    n = 0
    while True:
        n += 1
        obs, r, terminated, truncated, info = env.step(np.array([-1.0, 0.0, 0.0]))   # sink away from it
        if terminated or truncated:
            break
    assert terminated and info["reason"] == "diverged" and n == 50


def test_hitting_the_ground_is_a_crash(link):
    env = make_env(link, target_ned=(0.0, 0.0, -12.0))
    env.reset(options={"start": (0.0, 0.0, -2.0)})                    # 2 m up, falling at up to 3 m/s
    for _ in range(49):
        obs, r, terminated, truncated, info = env.step(np.array([-1.0, 0.0, 0.0]))
        if terminated or truncated:
            break
    assert terminated and info["reason"] == "crash" and env.state.z == 0.0


def test_t_min_uses_the_vehicle_parameters_read_over_the_link(link):
    env = SitlEnv(link, load_task_config())
    _, info = env.reset(options={"start": (10.0, 0.0, -30.0)})
    v = link.info
    # to the nearest point of the success sphere: 9.5 m north of the start, level
    expected = t_min((10.0, 0.0, -30.0), (0.5, 0.0, -30.0), v.k, v.g_mps2,
                     (v.v_max_x_mps, v.v_max_y_mps, v.v_max_z_mps))
    assert "T_min" not in info and env.T_min == pytest.approx(expected)   # asked for: solved then
    # level flight, 9.5 m: between the unlimited closed form sqrt(2 d / A), A = g sqrt(k^2 - 1), and
    # accelerate-at-A-then-cruise at the 12 m/s north limit (a feasible plan, so an upper bound)
    A, d, vx = v.g_mps2 * math.sqrt(v.k ** 2 - 1), 9.5, v.v_max_x_mps
    assert math.sqrt(2 * d / A) < expected <= vx / A + (d - vx ** 2 / (2 * A)) / vx + 1e-3


def test_action_repeat_holds_the_command_and_checks_every_period(link):
    env = SitlEnv(link, dataclasses.replace(load_task_config(), radius_m=1.0, action_moment_scale=1.0),
                  compute_t_min=False, action_repeat=3)
    env.reset(options={"start": (0.0, 0.0, -31.0)})                   # 1 m above the target
    obs, r, terminated, truncated, info = env.step(np.zeros(3))        # hover: 3 periods, summed reward
    assert info["steps"] == 3 and info["t"] == pytest.approx(3 * DT) and not terminated
    while not terminated:
        obs, r, terminated, truncated, info = env.step(np.array([-1.0, 0.0, 0.0]))
    # success is detected at the period it happens, not at the end of the repeat: the same
    # period as flying the same commands one period at a time (the vehicle is deterministic)
    ref = SitlEnv(link, env.task, compute_t_min=False, action_repeat=1)
    ref.reset(options={"start": (0.0, 0.0, -31.0)})
    for _ in range(3):
        ref.step(np.zeros(3))
    done = False
    while not done:
        _, _, done, _, ref_info = ref.step(np.array([-1.0, 0.0, 0.0]))
    assert info["reason"] == ref_info["reason"] == "success"
    assert info["steps"] == ref_info["steps"] and info["distance"] == ref_info["distance"]
    with pytest.raises(ValueError, match="action_repeat"):
        SitlEnv(link, load_task_config(), action_repeat=0)


def test_moment_scale_scales_the_pitching_moment_the_vehicle_applies(link):
    """One period of a full pitch action from hover: Q = M_y/I_yy · dt (eq 3.19b, no gyroscopic term at
    rest; a 1 N·m moment does not saturate at hover thrust), halved by a moment scale of 0.5."""
    v = link.info
    rates = {}
    for scale in (1.0, 0.5):
        env = make_env(link, action_moment_scale=scale)
        env.reset(options={"start": (0.0, 0.0, -30.0)})
        env.step(np.array([0.0, 1.0, 0.0]))
        rates[scale] = env.state.Q
    assert rates[1.0] == pytest.approx(v.My_max_Nm / v.Iyy_kgm2 * DT, rel=1e-3)
    assert rates[0.5] == pytest.approx(0.5 * rates[1.0], rel=1e-3)


def test_training_mode_draws_its_own_starts_in_motion_and_applies_its_own_rules(link):
    task = load_task_config()
    env = SitlEnv(link, task, compute_t_min=False, training=True)
    env.reset(seed=11)
    moving = at_rest = 0
    for _ in range(40):
        env.reset()
        d = math.dist(env.start, env.target)
        assert task.train.start_distance_m[0] - 1e-9 <= d <= task.train.start_distance_m[1] + 1e-9 or \
            d == pytest.approx(task.radius_m)
        if env.motion.at_rest:
            at_rest += 1
            assert env.state.velocity == (0.0, 0.0, 0.0)
        else:
            moving += 1
            # the vehicle really flies in that motion (float32 on the wire)
            np.testing.assert_allclose(env.state.velocity, env.motion.vel_ned, atol=1e-4)
            assert env.state.phi == pytest.approx(env.motion.phi, abs=1e-5)
            assert env.state.Q == pytest.approx(env.motion.Q, abs=1e-5)
    assert moving > 20 and at_rest > 3           # exploring starts move; a quarter start as the evaluation does
    # training's rules: no divergence, its own time limit and terminal distance
    assert env.rules.divergence is False and env.rules.time_limit_s == task.train.rules["time_limit_s"]
    env.training = False
    assert env.rules == task and env.rules.divergence is True and env.rules.time_limit_s == 30.0


def test_evaluation_ignores_the_train_overrides(link):
    """The same flight that diverges at step 50 under the thesis rules flies on in training mode."""
    task = dataclasses.replace(load_task_config(), action_repeat=1, action_moment_scale=1.0)
    for training, expect in ((False, "diverged"), (True, None)):
        env = SitlEnv(link, task, compute_t_min=False, training=training)
        env.reset(options={"start": (0.0, 0.0, -20.0)})                # below the target
        for n in range(1, 61):
            _, _, terminated, truncated, info = env.step(np.array([-1.0, 0.0, 0.0]))   # sink away from it
            if terminated or truncated:
                break
        assert info["reason"] == expect and (n == 50 if expect else n == 60)


def test_an_evaluation_start_in_motion(link):
    env = make_env(link)
    env.compute_t_min = True
    m = Motion((1.0, -0.5, 0.3), 0.1, -0.2, 0.5, -0.4)
    env.reset(options={"start": (0.0, 10.0, -30.0), "motion": m})
    np.testing.assert_allclose(env.state.velocity, m.vel_ned, atol=1e-4)
    assert (env.state.phi, env.state.theta) == pytest.approx((0.1, -0.2), abs=1e-5)
    assert math.isnan(env.T_min)                    # T_min is a bound from rest


def test_closing_speed_is_the_velocity_toward_the_target(link):
    """What min_time's time-to-go term reads: the speed toward the target (negative: away)."""
    env = make_env(link)
    m = Motion((2.0, -1.0, 0.5), 0.0, 0.0, 0.0, 0.0)
    env.reset(options={"start": (0.0, 10.0, -30.0), "motion": m})     # the target is 10 m west (-y)
    assert env.closing_speed(env.state) == pytest.approx(1.0, abs=1e-3)
    assert env.stepper.closing[env.row] == pytest.approx(1.0, abs=1e-3)      # what the reward reads
    env.reset(options={"start": (0.0, -10.0, -30.0), "motion": m})    # now 10 m east: moving away
    assert env.closing_speed(env.state) == pytest.approx(-1.0, abs=1e-3)
