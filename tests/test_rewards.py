"""Reward models (agent/mdp/rewards.py) against the thesis's formulas (§3.3.3) and hand-computed values."""
import math

import pytest

from agent.mdp.rewards import angle_reward, reward, time_to_go
from agent.mdp.task import TaskConfig

CFG = TaskConfig()            # the shipped values: success C 500, failure C 10, model 1 step at 90°
DT = 0.02


@pytest.mark.parametrize("angle, expected", [(0.0, 1.0), (45.0, 1.0), (89.999, 1.0), (90.0, -1.0), (135.0, -1.0),
                                             (180.0, -1.0)])
def test_model1_step_function(angle, expected):
    assert reward("model1", CFG, 10.0, 9.9, angle, 5, DT, None) == expected


def test_model1_staircase_is_configurable():
    cfg = TaskConfig(model1_step_edges_deg=(30.0, 90.0), model1_step_values=(1.0, 0.5, -1.0))
    assert [angle_reward("model1", cfg, a) for a in (0.0, 29.9, 30.0, 89.9, 90.0, 170.0)] == [1.0, 1.0, 0.5, 0.5, -1.0, -1.0]


@pytest.mark.parametrize("angle, expected", [(0.0, 1.0), (45.0, 0.5), (90.0, 0.0), (135.0, -0.5), (180.0, -1.0)])
def test_model2_linear(angle, expected):
    assert reward("model2", CFG, 10.0, 9.9, angle, 5, DT, None) == pytest.approx(expected)


def test_model3_tangent_in_degrees_reproduces_figure_7():
    # Algorithm 4: 0.0888 tan(-0.9436 angle + 84.923797313630573), the tangent's argument in degrees.
    f = lambda a: reward("model3", CFG, 10.0, 9.9, a, 5, DT, None)
    assert f(0.0) == pytest.approx(0.0888 * math.tan(math.radians(84.923797313630573)), rel=1e-12)
    assert f(0.0) == pytest.approx(1.0, abs=5e-4)            # ≈ +1 straight at the target
    assert f(90.0) == pytest.approx(0.0, abs=1e-6)           # zero crossing at 90°
    assert f(180.0) == pytest.approx(-1.0, abs=5e-4)         # ≈ −1 straight away
    assert f(30.0) == pytest.approx(0.0888 * math.tan(math.radians(-0.9436 * 30 + 84.923797313630573)))
    # rises steeply toward 0° (Figure 7's purpose): the last 10° gain more than 30°..60° does
    assert f(0.0) - f(10.0) > f(30.0) - f(60.0) > 0
    samples = [f(a) for a in range(0, 181)]
    assert all(x > y for x, y in zip(samples, samples[1:]))   # monotone, no pole inside [0°, 180°]


@pytest.mark.parametrize("model", ["model1", "model2"])
def test_models_1_2_terminal_rewards(model):
    # success: C / (n_steps dt) = 500 / (250 * 0.02 s) = 100; failure: -10 per metre of final distance
    assert reward(model, CFG, 0.6, 0.45, 10.0, 250, DT, "success") == pytest.approx(100.0)
    for reason in ("timeout", "diverged", "crash"):
        assert reward(model, CFG, 3.0, 3.2, 10.0, 250, DT, reason) == pytest.approx(-32.0)


def test_model3_terminal_rewards():
    assert reward("model3", CFG, 0.6, 0.45, 10.0, 250, DT, "success") == 500.0
    assert reward("model3", CFG, 0.6, 0.45, 10.0, 999, DT, "success") == 500.0   # constant, not ∝ 1/time
    assert reward("model3", CFG, 7.0, 7.5, 10.0, 250, DT, "diverged") == pytest.approx(-75.0)


def test_progress_model_hand_computed():
    cfg = TaskConfig(reward_model="progress", smoothness_gain=0.5)
    # gain (d_prev − d)/r − c dt − k |Δa|²: 10 (9.0 − 8.8)/10 − 1 * 0.02 − 0.5 * (0.2² + 0.1²) = 0.2 − 0.02 − 0.025
    r = reward("progress", cfg, 9.0, 8.8, 170.0, 3, DT, None, action=(0.5, 0.1, 0.0), prev_action=(0.3, 0.0, 0.0))
    assert r == pytest.approx(0.155)
    assert reward("progress", cfg, 0.6, 0.4, 0.0, 3, DT, "success") == pytest.approx(0.2 - 0.02 + 10.0)
    assert reward("progress", cfg, 3.0, 3.0, 0.0, 3, DT, "crash") == pytest.approx(-0.02 - 10.0)
    assert reward("progress", cfg, 3.0, 3.0, 0.0, 3, DT, "diverged") == pytest.approx(-0.02 - 10.0)
    assert reward("progress", cfg, 3.0, 3.0, 0.0, 3, DT, "timeout") == pytest.approx(-0.02)   # truncation: no penalty
    assert reward("progress", cfg, 9.0, 8.8, 0.0, 3, DT, None) == pytest.approx(0.18)        # no previous action


def test_progress_return_telescopes_so_faster_is_better():
    # Same path, covered in fewer steps: the progress sums to gain (d0 − dT)/r either way; time costs.
    def episode_return(n):
        ds = [10.0 - 9.5 * i / n for i in range(n + 1)]
        return sum(reward("progress", CFG, ds[i], ds[i + 1], 0.0, i + 1, DT, "success" if i == n - 1 else None)
                   for i in range(n))
    fast, slow = episode_return(100), episode_return(700)
    assert fast == pytest.approx(10.0 * 9.5 / 10.0 - 100 * DT + 10.0)
    assert fast > slow


def test_min_time_model_hand_computed():
    cfg = TaskConfig(reward_model="min_time", progress_per_m=1.0, time_penalty_per_s=2.0, rate_cost=0.1,
                     success_bonus=5.0, failure_penalty=10.0)
    # k (d_prev − d) − c dt − w (P² + Q²) dt: (9.0 − 8.9) − 2 * 0.02 − 0.1 * (1² + 2²) * 0.02 = 0.1 − 0.04 − 0.01
    assert reward("min_time", cfg, 9.0, 8.9, 170.0, 3, DT, None, rates_PQ=(1.0, 2.0)) == pytest.approx(0.05)
    assert reward("min_time", cfg, 0.5, 0.4, 0.0, 3, DT, "success") == pytest.approx(0.1 - 0.04 + 5.0)
    for failure in ("crash", "diverged", "tilted", "lost"):
        assert reward("min_time", cfg, 3.0, 3.0, 0.0, 3, DT, failure) == pytest.approx(-0.04 - 10.0)
    assert reward("min_time", cfg, 3.0, 3.1, 0.0, 3, DT, "timeout") == pytest.approx(-0.1 - 0.04)   # truncation


def test_min_time_speed_bonus_pays_the_closing_speed_of_the_last_step():
    cfg = TaskConfig(reward_model="min_time", time_penalty_per_s=2.0, success_bonus=5.0, success_speed_bonus=0.5)
    # the last step closed 0.1 m in 20 ms: 5 m/s, so + 0.5 * 5 on top of the bonus
    assert reward("min_time", cfg, 0.5, 0.4, 0.0, 3, DT, "success") == pytest.approx(0.1 - 0.04 + 5.0 + 2.5)
    assert reward("min_time", cfg, 0.36, 0.35, 0.0, 3, DT, "success") == pytest.approx(0.01 - 0.04 + 5.0 + 0.25)
    # only on success: a step that closes fast but goes on earns nothing extra
    assert reward("min_time", cfg, 1.0, 0.9, 0.0, 3, DT, None) == pytest.approx(0.1 - 0.04)
    with pytest.raises(Exception, match="success_speed_bonus"):
        TaskConfig(success_speed_bonus=-1.0).validate("task")


def test_time_to_go_is_the_constant_acceleration_closing_time():
    a = 15.0
    assert time_to_go(10.0, 0.0, a) == pytest.approx(math.sqrt(2 * 10.0 / a))      # from rest: d = a t²/2
    t = time_to_go(5.0, 8.0, a)
    assert 8.0 * t + 0.5 * a * t * t == pytest.approx(5.0)                        # closing: d = v t + a t²/2
    assert time_to_go(0.0, 3.0, a) == 0.0                                          # at the target, closing
    assert time_to_go(0.0, -3.0, a) == pytest.approx(2 * 3.0 / a)                  # moving away: turn back first


def test_min_time_time_to_go_term_pays_speeding_up_and_charges_braking():
    cfg = TaskConfig(reward_model="min_time", progress_per_m=1.0, time_penalty_per_s=2.0, time_to_go_gain=2.0,
                     time_to_go_accel_mps2=15.0)
    base = TaskConfig(reward_model="min_time", progress_per_m=1.0, time_penalty_per_s=2.0)
    # the same 0.16 m closed at 8 m/s: coasting on at 8 m/s, or braking to 7 m/s
    coast = reward("min_time", cfg, 5.0, 4.84, 0.0, 3, DT, None, closing_mps=(8.0, 8.0))
    brake = reward("min_time", cfg, 5.0, 4.84, 0.0, 3, DT, None, closing_mps=(8.0, 7.0))
    plain = reward("min_time", base, 5.0, 4.84, 0.0, 3, DT, None, closing_mps=(8.0, 7.0))
    assert coast == pytest.approx(plain + 2.0 * (time_to_go(5.0, 8.0, 15.0) - time_to_go(4.84, 8.0, 15.0)))
    assert brake < plain < coast            # distance alone cannot tell them apart; t_go can
    # a potential: over a flight the terms sum to c (t_go(first) - t_go(last)), whatever the path
    states = [(10.0, 0.0), (9.7, 3.0), (8.0, 6.0), (4.0, 9.0), (1.0, 4.0), (0.3, 5.0)]
    total = sum(reward("min_time", cfg, d0, d1, 0.0, 3, DT, None, closing_mps=(v0, v1))
                - reward("min_time", base, d0, d1, 0.0, 3, DT, None, closing_mps=(v0, v1))
                for (d0, v0), (d1, v1) in zip(states[:-1], states[1:]))
    assert total == pytest.approx(2.0 * (time_to_go(10.0, 0.0, 15.0) - time_to_go(0.3, 5.0, 15.0)))


def test_min_time_pass_penalty_charges_a_miss_near_the_target_once():
    cfg = TaskConfig(reward_model="min_time", progress_per_m=1.0, time_penalty_per_s=2.0, pass_penalty=5.0,
                     pass_radius_m=3.0)
    base = TaskConfig(reward_model="min_time", progress_per_m=1.0, time_penalty_per_s=2.0)

    def extra(d0, d1, v0, v1, reason=None):
        return (reward("min_time", cfg, d0, d1, 0.0, 3, DT, reason, closing_mps=(v0, v1))
                - reward("min_time", base, d0, d1, 0.0, 3, DT, reason, closing_mps=(v0, v1)))
    assert extra(0.8, 0.7, 4.0, -0.5) == pytest.approx(-5.0)      # closest approach at 0.7 m: a miss
    assert extra(0.8, 0.7, 4.0, 0.0) == pytest.approx(-5.0)       # stopped short: opening from here on
    assert extra(0.7, 0.8, -0.5, -1.0) == 0.0                     # already opening: charged once, not again
    assert extra(0.8, 0.7, 4.0, 3.0) == 0.0                       # still closing
    assert extra(4.0, 3.5, 4.0, -0.5) == 0.0                      # turned away far from the target
    assert extra(0.6, 0.3, 4.0, -0.5, "success") == 0.0           # a success is no miss
    with pytest.raises(Exception, match="pass_penalty"):
        TaskConfig(pass_penalty=-1.0).validate("task")
    with pytest.raises(Exception, match="pass_radius_m"):
        TaskConfig(pass_radius_m=0.0).validate("task")


def test_unknown_model_is_an_error():
    with pytest.raises(ValueError, match="unknown reward model"):
        reward("model4", CFG, 1.0, 1.0, 0.0, 1, DT, None)
