"""Reward models: the thesis's three (§3.3.3, Algorithms 2-4) and a progress reward of ours.

All four share one signature, :func:`reward`, called once per control step with the step's
outcome (``terminated_reason`` from agent/task.py: "success", "timeout", "diverged", "crash" or
None). The advance angle is in degrees, as in the thesis.

Thesis models (Algorithm 4 spells out the structure; models 1 and 2 differ only in the per-step law):

* non-terminal step: a function of the advance angle,
    - model 1 (Fig. 6a, "step function"): the text gives no values; ours is a staircase,
      ``model1_step_values[i]`` for ``edges[i-1] <= angle < edges[i]``; default +1 below 90°,
      −1 from 90° on (the same sign change at 90° as models 2 and 3);
    - model 2 (Fig. 6b, "linear function"): ``1 − angle/90``: +1 at 0°, 0 at 90°, −1 at 180°,
      the end points of model 3;
    - model 3 (Fig. 7): ``0.0888 · tan(−0.9436 · angle + 84.923797313630573)`` with the tangent's
      argument in **degrees**: then reward(0°) = 0.0888 · tan(84.92°) = +0.99967, reward(90°) =
      0.0888 · tan(−0.0002°) = −3.1e-7 ≈ 0 and reward(180°) = −0.99975, an odd curve through (90°, 0) that
      rises steeply toward 0° as Figure 7's text says ("increasing the reward rapidly as the
      advance angle approaches zero"); its poles (argument ±90°) lie at −5.4° and 185.4°, outside
      [0°, 180°]. Read in radians the curve would have period 3.3° in the angle: no figure
      could describe that, so the constants 0.0888 (≈ 1/tan 84.92°) and 84.9238 (≈ 0.9436 × 90)
      only make sense in degrees.
* terminal step (instead of the per-step reward):
    - success: models 1 and 2 ``success_reward_constant / (n_steps · dt)`` (∝ 1/time taken),
      model 3 ``success_reward_constant``;
    - failure (timeout, divergence, and our crash): ``−failure_reward_constant · distance``.

``progress`` (ours; docs/learning.md). The thesis rewards pay for *pointing* at the
target, not for getting there: a slow crawl in the right direction earns the full per-step
reward, so a longer episode earns more — consistent with the thesis's 13.8 s mean against a
~1-2 s physical bound. Instead, per step::

    progress_gain · (d_prev − d) / r          progress toward the target (telescopes to gain · (d0 − dT)/r)
    − time_penalty_per_s · dt                 a constant cost of time: the return is best when fastest
    − smoothness_gain · |a − a_prev|²         optional command smoothness (Swift-style), 0 = off

plus ``success_bonus`` on success and ``−failure_penalty`` on crash or divergence (and on
training's own failures, ``tilted`` and ``lost``). The progress
term is potential-based shaping (Ng et al. 1999) with Φ = −gain·d/r (exactly so for γ = 1; for
γ < 1 it differs by a small pull (1−γ)·gain·d/r toward the target), so it densifies "reach the
target, as fast as possible" without changing what is optimal. A timeout adds nothing: it is a
truncation, the learner bootstraps through it, and a penalty there would punish a state for a
clock it cannot see.

``min_time`` (ours; the default of training, docs/learning.md): the same shaping in metres, not
in fractions of the task radius, so a start 1 m away and one 12 m away get the same reward per
metre closed::

    progress_per_m · (d_prev − d)             potential-based progress, Φ = −progress_per_m · d
    − time_penalty_per_s · dt                 a constant cost of time: the optimum is the fastest flight
    − rate_cost · (P² + Q²) · dt              optional: damps roll/pitch rates (0 = off)

plus ``success_bonus`` once on success and ``−failure_penalty`` on crash, divergence, ``tilted``
or ``lost``; optionally (``success_speed_bonus`` > 0) plus ``success_speed_bonus · (d_prev − d)/dt``
on success, the speed at which the last step closed on the target (m/s): it pays at once for what
the time cost pays only through the return (arriving fast, not braking). It is not shaping: it can
move the optimum toward a faster crossing (a detour that arrives faster may pay), so it is off
unless set. Optionally (``time_to_go_gain`` c > 0) plus a second potential in seconds,
``c · (t_go(s) − t_go(s'))`` with :func:`time_to_go` (Φ = −c · t_go): the time a mass closing at
``v_c`` with acceleration ``a`` (``time_to_go_accel_mps2``) needs for the distance left. Distance
alone cannot tell a flight that brakes from one that passes through — both close the same metres,
the braking one later, and the critic must learn that from the time cost through the return
(docs/learning.md: it did not). t_go falls as the vehicle speeds up toward the target and rises as
it brakes or turns away, so each decision is paid at once for what it does to the time still
needed; with c equal to the time cost, the shaped return of a flight is its bonus minus the time
cost of what it loses against the bound (the critic learns a residual). It is shaping too, so the
optimum stays the fastest flight. Because Φ depends on the state alone (distance and, with the
t_go term, closing speed), the optimum of the shaped return is the optimum of "bonus − time
cost": reach the success sphere as early as possible, at any speed — the final velocity is free,
so the fastest policy crosses the sphere without braking. The penalty exceeds the largest
cost-to-go of a slow flight, so ending an episode early never pays.
"""
from __future__ import annotations

import numpy as np

from agent.task import REASON_CODE, TaskConfig

_MODEL3_A, _MODEL3_B, _MODEL3_C = 0.0888, -0.9436, 84.923797313630573   # Algorithm 4


def time_to_go(distance, closing_speed, accel: float):
    """t_go = (√(v_c² + 2 a d) − v_c) / a, s: the time to close ``distance`` d (m) from closing speed
    v_c (m/s, > 0 toward the target) at constant acceleration a (m/s²) toward it. It is 0 at the
    target when closing, 2|v_c|/a when moving away from it (the time to turn back). Floats or arrays."""
    return (np.sqrt(closing_speed * closing_speed + 2.0 * accel * distance) - closing_speed) / accel


def angle_reward_rows(model: str, cfg: TaskConfig, advance_angle_deg) -> np.ndarray:
    """Per-step (non-terminal) reward of thesis model 1, 2 or 3 for advance angles in degrees (array)."""
    angle = np.asarray(advance_angle_deg, dtype=np.float64)
    if model == "model1":
        values = np.asarray(cfg.model1_step_values, dtype=np.float64)
        return values[np.searchsorted(np.asarray(cfg.model1_step_edges_deg, dtype=np.float64), angle, side="right")]
    if model == "model2":
        return 1.0 - angle / 90.0
    if model == "model3":
        return _MODEL3_A * np.tan(np.radians(_MODEL3_B * angle + _MODEL3_C))
    raise ValueError(f"no per-step angle reward for model {model!r}")


def angle_reward(model: str, cfg: TaskConfig, advance_angle_deg: float) -> float:
    """:func:`angle_reward_rows` of one angle."""
    return float(angle_reward_rows(model, cfg, [advance_angle_deg])[0])


FAILURES = ("crash", "diverged", "tilted", "lost")
_FAILURE_CODES = np.array([REASON_CODE[r] for r in FAILURES], dtype=np.int8)
_SUCCESS, _NONE = REASON_CODE["success"], REASON_CODE[None]


def reward_rows(model: str, cfg: TaskConfig, prev_distance, distance, advance_angle_deg, n_steps, dt,
                reason, action=None, prev_action=None, rates_PQ=None, closing_mps=None) -> np.ndarray:
    """Rewards of one control step of n vehicles at once (see the module docstring for each model), (n,).

    ``prev_distance``/``distance``: m to the target before/after the step (n,); ``n_steps``: control
    steps taken so far, this one included; ``dt``: control period, s (scalar or (n,));
    ``reason``: each step's outcome code from :func:`agent.task.terminal_rows` ("timeout" included;
    0 if it goes on); ``action``/``prev_action``: the commands (c_T, c_My, c_Mx) of this step and
    the one before (n × 3; only the progress model's smoothness term reads them; a row of NaN in
    ``prev_action``, or None, = no previous action); ``rates_PQ``: body roll and pitch rates after
    the step, rad/s (n × 2; min_time's rate cost); ``closing_mps``: the closing speed toward the
    target before and after the step, m/s (a pair of (n,); min_time's time-to-go term).
    """
    prev_distance = np.asarray(prev_distance, dtype=np.float64)
    distance = np.asarray(distance, dtype=np.float64)
    reason = np.asarray(reason)
    success, failure = reason == _SUCCESS, np.isin(reason, _FAILURE_CODES)
    if model in ("model1", "model2", "model3"):
        per_step = angle_reward_rows(model, cfg, advance_angle_deg)
        won = (cfg.success_reward_constant if model == "model3" else
               cfg.success_reward_constant / (np.asarray(n_steps) * dt))
        return np.where(reason == _NONE, per_step, np.where(success, won, -cfg.failure_reward_constant * distance))
    if model == "progress":
        r = cfg.progress_gain * (prev_distance - distance) / cfg.radius_m - cfg.time_penalty_per_s * dt
        if cfg.smoothness_gain and action is not None and prev_action is not None:
            da = np.asarray(action, dtype=np.float64) - np.asarray(prev_action, dtype=np.float64)
            cost = cfg.smoothness_gain * (da[:, 0] * da[:, 0] + da[:, 1] * da[:, 1] + da[:, 2] * da[:, 2])
            r = r - np.where(np.isnan(cost), 0.0, cost)          # no previous action: no smoothness cost
        return r + np.where(success, cfg.success_bonus, 0.0) - np.where(failure, cfg.failure_penalty, 0.0)
    if model == "min_time":
        if rates_PQ is None:
            P = Q = np.zeros_like(distance)
        else:
            rates_PQ = np.asarray(rates_PQ, dtype=np.float64)
            P, Q = rates_PQ[:, 0], rates_PQ[:, 1]
        r = cfg.progress_per_m * (prev_distance - distance) - cfg.time_penalty_per_s * dt \
            - cfg.rate_cost * (P * P + Q * Q) * dt
        if cfg.time_to_go_gain:
            a = cfg.time_to_go_accel_mps2
            before, after = (np.asarray(c, dtype=np.float64) for c in closing_mps)
            r = r + cfg.time_to_go_gain * (time_to_go(prev_distance, before, a) - time_to_go(distance, after, a))
        won = cfg.success_bonus + cfg.success_speed_bonus * np.maximum(0.0, (prev_distance - distance) / dt)
        return r + np.where(success, won, 0.0) - np.where(failure, cfg.failure_penalty, 0.0)
    raise ValueError(f"unknown reward model {model!r} (expected one of model1, model2, model3, progress, min_time)")


def reward(model: str, cfg: TaskConfig, prev_distance: float, distance: float,
           advance_angle_deg: float, n_steps: int, dt: float, terminated_reason: str | None,
           action=None, prev_action=None, rates_PQ=(0.0, 0.0), closing_mps=(0.0, 0.0)) -> float:
    """:func:`reward_rows` of one vehicle, its outcome ``terminated_reason`` by name ("success",
    "timeout", ..., or None); ``prev_action`` None = no previous action."""
    def row(v):
        return None if v is None else np.reshape(np.asarray(v, dtype=np.float64), (1, -1))
    return float(reward_rows(model, cfg, [prev_distance], [distance], [advance_angle_deg], n_steps, dt,
                             [REASON_CODE[terminated_reason]], row(action), row(prev_action), row(rates_PQ),
                             ([closing_mps[0]], [closing_mps[1]]))[0])
