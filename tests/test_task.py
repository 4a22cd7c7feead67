"""Task rules (agent/mdp/task.py: eq 3.1, §3.1) and the observation (agent/mdp/observation.py, §3.3.4)."""
import dataclasses
import math

import numpy as np
import pytest

from agent.mdp.observation import ObservationBuilder, RunningNorm
from agent.mdp.task import TaskConfig, advance_angle_deg, load_task_config, sample_start, terminal
from sitl.config import ConfigError

CFG = TaskConfig()


def test_shipped_yaml_matches_the_dataclass_and_design_defaults():
    cfg = load_task_config()
    # the dataclass holds every default but training's own rules, which live in task.yaml alone
    assert dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, rules={})) == TaskConfig()
    assert cfg.train.rules["divergence"] is False and cfg.train.rules["reward_model"] == "min_time"
    assert (cfg.radius_m, cfg.terminal_distance_m, cfg.time_limit_s) == (10.0, 0.5, 30.0)   # DESIGN §5
    assert cfg.target_ned[2] < -cfg.radius_m


@pytest.mark.parametrize("override, key", [({"target_ned": [0, 0, -9.0]}, "task.target_ned"),
                                           ({"terminal_distance_m": 12.0}, "task.terminal_distance_m"),
                                           ({"model1_step_values": [1.0]}, "task.model1_step_values"),
                                           ({"reward_model": "model9"}, "task.reward_model"),
                                           ({"radius": 3.0}, "task.radius: unknown key")])
def test_bad_task_values_name_the_key(override, key):
    with pytest.raises(ConfigError, match=key):
        load_task_config({"task": override})


def test_sample_start_on_the_sphere_thesis_clusters_at_the_poles_uniform_does_not():
    rng = np.random.default_rng(0)
    target = np.array(CFG.target_ned)
    for mode in ("thesis", "uniform"):
        starts = np.array([sample_start(rng, target, 10.0, mode) for _ in range(20_000)])
        assert np.allclose(np.linalg.norm(starts - target, axis=1), 10.0)
        cos_phi = (starts[:, 2] - target[2]) / 10.0              # eq 3.1: z0 = r cos φ (NED, down)
        polar = np.mean(np.abs(cos_phi) > 0.9)
        # thesis: φ ~ U(0, π): P(|cos φ| > 0.9) = 2 acos(0.9)/π = 0.287; uniform on the sphere: 0.1
        expected = 2 * math.acos(0.9) / math.pi if mode == "thesis" else 0.1
        assert polar == pytest.approx(expected, abs=0.015)
        assert abs(np.mean(cos_phi)) < 0.02 and np.all(starts[:, 2] < 0)   # all above the ground
    with pytest.raises(ValueError):
        sample_start(rng, target, 10.0, "gaussian")


def test_advance_angle():
    pos, target = np.array([0.0, 0.0, -20.0]), np.array([10.0, 0.0, -20.0])
    assert advance_angle_deg([3.0, 0.0, 0.0], pos, target) == pytest.approx(0.0)
    assert advance_angle_deg([-3.0, 0.0, 0.0], pos, target) == pytest.approx(180.0)
    assert advance_angle_deg([0.0, 0.0, 1.0], pos, target) == pytest.approx(90.0)
    assert advance_angle_deg([1.0, 1.0, 0.0], pos, target) == pytest.approx(45.0)
    assert advance_angle_deg([0.0, 0.0, 0.0], pos, target) == 90.0          # at rest: defined as 90°
    assert advance_angle_deg([1.0, 0.0, 0.0], target, target) == 0.0        # at the target


def test_terminal_rules_of_section_3_1():
    assert terminal(10, 0.2, 0.49, 120.0, False, CFG) == (True, False, "success")
    assert terminal(10, 0.2, 5.0, 120.0, False, CFG) == (False, False, None)        # before step 50: no divergence
    assert terminal(50, 1.0, 5.0, 90.0, False, CFG) == (False, False, None)         # 90° is not "more than 90°"
    assert terminal(50, 1.0, 5.0, 90.5, False, CFG) == (True, False, "diverged")
    assert terminal(1500, 30.0, 5.0, 10.0, False, CFG) == (False, True, "timeout")  # truncated, not terminated
    assert terminal(1500, 29.999999999, 5.0, 10.0, False, CFG) == (False, True, "timeout")   # float-summed clock
    assert terminal(1499, 29.98, 5.0, 10.0, False, CFG) == (False, False, None)
    assert terminal(3, 0.06, 5.0, 10.0, True, CFG) == (True, False, "crash")
    assert terminal(3, 0.06, 0.1, 10.0, True, CFG) == (True, False, "crash")        # a crash is a crash
    assert terminal(1500, 30.0, 0.3, 10.0, False, CFG) == (True, False, "success")  # success beats the clock


SINCOS = TaskConfig(obs_attitude="sincos", obs_prev_action=False, obs_near_field_m=0.0, obs_pos_bound_m=15.0,
                    obs_vel_bound_mps=12.0, obs_rate_bound_rad_s=10.0)


def test_observation_layout_and_scaling():
    pos, vel, euler, rates = [3.0, -6.0, -27.0], [6.0, 0.0, -12.0], [0.1, -0.2, 3.0], [5.0, 0.0, -10.0]
    target = CFG.target_ned
    ob = ObservationBuilder(SINCOS)                              # scale11, sincos
    o = ob.build(pos, vel, euler, rates, target)
    assert ob.obs_dim == 15 and o.shape == (15,) and o.dtype == np.float32
    expected = [3 / 15, -6 / 15, 3 / 15, 0.5, 0.0, -1.0, math.sin(0.1), math.cos(0.1), math.sin(-0.2), math.cos(-0.2),
                math.sin(3.0), math.cos(3.0), 0.5, 0.0, -1.0]
    np.testing.assert_allclose(o, expected, rtol=1e-6, atol=1e-7)
    thesis = ObservationBuilder(dataclasses.replace(SINCOS, obs_normalization="scale01", obs_attitude="euler"))
    o01 = thesis.build(pos, vel, euler, rates, target)
    assert thesis.obs_dim == 12
    # (v − lo)/(hi − lo): relative x 3 in [−15, 15] -> 0.6; roll 0.1 in [−π, π]; rate −10 in [−10, 10] -> 0
    np.testing.assert_allclose(o01[[0, 6, 11]], [0.6, (0.1 + math.pi) / (2 * math.pi), 0.0], rtol=1e-6, atol=1e-7)
    with_action = ObservationBuilder(dataclasses.replace(SINCOS, obs_prev_action=True))
    o_a = with_action.build(pos, vel, euler, rates, target, prev_action=[0.5, -0.5, 1.0])
    assert with_action.obs_dim == 18 and o_a[-3:].tolist() == [0.5, -0.5, 1.0]


def test_line_of_sight_features_by_hand():
    """obs_line_of_sight: distance, closing speed (> 0 toward the target) and crossing speed, after
    the near-field copy, scaled by the position and velocity bounds."""
    cfg = dataclasses.replace(SINCOS, obs_line_of_sight=True)
    ob = ObservationBuilder(cfg)
    assert ob.obs_dim == ObservationBuilder(SINCOS).obs_dim + 3
    target = CFG.target_ned
    pos = [target[0] - 3.0, target[1] - 4.0, target[2]]         # 5 m away, south-west of the target
    vel = [3.0, 4.0, 0.0]                                         # 5 m/s straight at it ...
    o = ob.build(pos, [v + c for v, c in zip(vel, [-4.0 * 0.8, 4.0 * 0.6, 0.0])], [0.0, 0.0, 0.0], [0.0] * 3, target)
    # ... plus 4 m/s across the line of sight ((−0.8, 0.6) is the unit vector ⟂ (0.6, 0.8))
    np.testing.assert_allclose(o[3:6], [5.0 / 15, 5.0 / 12, 4.0 / 12], rtol=1e-6)
    away = ob.build(pos, [-3.0, -4.0, 0.0], [0.0, 0.0, 0.0], [0.0] * 3, target)
    np.testing.assert_allclose(away[3:6], [5.0 / 15, -5.0 / 12, 0.0], rtol=1e-6, atol=1e-7)
    at = ob.build(list(target), [1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0] * 3, target)     # at the target: finite
    assert np.isfinite(at).all()
    np.testing.assert_allclose(at[3:6], [0.0, 0.0, 1.0 / 12], rtol=1e-6)    # all of v is crossing there


def test_default_observation_rotation_matrix_near_field_and_previous_action():
    """Default layout: e/10, tanh(e/1 m), v/4, R (body FRD -> NED) row by row, rates/4, previous action."""
    ob = ObservationBuilder(CFG)
    assert ob.obs_dim == 24
    phi = 0.3                                                    # roll only: R = Rx(φ)
    target = np.array(CFG.target_ned)
    e = np.array([0.4, -2.0, 1.0])
    o = ob.build(target + e, [2.0, 0.0, -1.0], [phi, 0.0, 0.0], [1.0, -2.0, 0.5], target, prev_action=[0.1, 0.2, -0.3])
    c, s = math.cos(phi), math.sin(phi)
    expected = [*(e / 10), *np.tanh(e / 1.0), 0.5, 0.0, -0.25, 1, 0, 0, 0, c, -s, 0, s, c, 0.25, -0.5, 0.125,
                0.1, 0.2, -0.3]
    np.testing.assert_allclose(o, expected, rtol=1e-6, atol=1e-7)
    # the last row of R is the body z axis in NED: level -> (0, 0, 1); the thrust points along -z
    level = ob.build(target, [0, 0, 0], [0.0, 0.0, 1.2], [0, 0, 0], target)
    np.testing.assert_allclose(level[15:18], [0, 0, 1], atol=1e-7)
    # the near-field copy resolves the success sphere: 0.5 m is 0.05 of the scaled position, 0.46 of the copy
    near = ob.build(target + [0.5, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], target)
    assert near[0] == pytest.approx(0.05) and near[3] == pytest.approx(math.tanh(0.5), rel=1e-6)


def test_yaw_wrap_is_continuous_in_sincos():
    ob = ObservationBuilder(SINCOS)
    a = ob.build([0, 0, -30], [0, 0, 0], [0, 0, math.pi - 1e-6], [0, 0, 0], CFG.target_ned)
    b = ob.build([0, 0, -30], [0, 0, 0], [0, 0, -math.pi + 1e-6], [0, 0, 0], CFG.target_ned)
    assert np.abs(a - b).max() < 1e-5


def test_running_norm_standardizes_and_round_trips():
    rng = np.random.default_rng(0)
    data = rng.normal([5.0, -2.0], [3.0, 0.5], size=(5000, 2))
    rn = RunningNorm(2)
    for chunk in np.array_split(data, 37):
        rn.update(chunk)
    np.testing.assert_allclose(rn.mean, data.mean(axis=0), rtol=1e-6)
    np.testing.assert_allclose(rn.var, data.var(axis=0), rtol=1e-4)
    z = rn.normalize(data)
    assert np.abs(z.mean(axis=0)).max() < 1e-3 and np.allclose(z.std(axis=0), 1.0, atol=1e-3)
    other = RunningNorm(2)
    other.load_state_dict(rn.state_dict())
    np.testing.assert_array_equal(other.normalize(data[:3]), rn.normalize(data[:3]))
    ob = ObservationBuilder(TaskConfig(obs_normalization="running"))
    for _ in range(200):
        ob.build(rng.normal(size=3) * 5, rng.normal(size=3), rng.normal(size=3), rng.normal(size=3), CFG.target_ned)
    ob.freeze()
    state = ob.state_dict()
    x = ob.build([1, 2, -29], [0, 1, 0], [0, 0, 0], [0, 0, 0], CFG.target_ned)
    assert ob.state_dict() == state                                  # frozen: statistics unchanged
    fresh = ObservationBuilder(TaskConfig(obs_normalization="running"))
    fresh.load_state_dict(state)
    fresh.freeze()
    np.testing.assert_array_equal(fresh.build([1, 2, -29], [0, 1, 0], [0, 0, 0], [0, 0, 0], CFG.target_ned), x)


def test_training_starts_exploring_in_motion_and_toward_the_target():
    from agent.mdp.task import sample_training_start
    vmax = (12.0, 12.0, 3.0)
    task = load_task_config({"task": {"train": {"velocity_toward_mps": 10.0, "eval_start_fraction": 0.0,
                                                "velocity_fraction": 1.0, "velocity_std_mps": 0.0}}})
    rng = np.random.default_rng(0)
    target = np.array(task.target_ned)
    closing = []
    for _ in range(500):
        start, m = sample_training_start(rng, task, vmax)
        d = np.linalg.norm(start - target)
        assert 0.7 - 1e-9 <= d <= 12.0 + 1e-9 and start[2] < 0
        assert abs(m.phi) <= 0.3 and abs(m.theta) <= 0.3 and abs(m.P) <= 1.0 and abs(m.Q) <= 1.0
        assert all(abs(v) < lim for v, lim in zip(m.vel_ned, vmax))            # inside the speed limits
        closing.append(np.dot(m.vel_ned, (target - start) / d))
    assert min(closing) >= -1e-9 and np.mean(closing) > 2.0                    # all toward the target
    # the thesis preset's training start is the evaluation's: the sphere, at rest
    thesis = load_task_config({"task": {"train": {"start": "task"}}})
    start, m = sample_training_start(rng, thesis, vmax)
    assert np.linalg.norm(start - target) == pytest.approx(10.0) and m.at_rest


def test_train_rules_are_validated_and_applied_only_to_training():
    with pytest.raises(ConfigError, match="task.train.rules.obs_attitude"):
        load_task_config({"task": {"train": {"rules": {"obs_attitude": "euler"}}}})   # not a rule
    with pytest.raises(ConfigError, match="task.train.rules"):
        load_task_config({"task": {"train": {"rules": {"time_limit_s": -1.0}}}})
    task = load_task_config({"task": {"train": {"rules": {"time_limit_s": 5.0}}}})
    assert task.time_limit_s == 30.0 and task.training().time_limit_s == 5.0      # one key merged into the rules
    assert task.training().reward_model == "min_time" and task.reward_model == "model1"
