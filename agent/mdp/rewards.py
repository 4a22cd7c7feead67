"""Reward models: the thesis's three (§3.3.3, Algorithms 2-4) and a progress reward of ours.

All four share one signature, :func:`reward`, called once per control step with the step's
outcome (``terminated_reason`` from agent/mdp/task.py: "success", "timeout", "diverged", "crash" or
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

Optionally (``pass_penalty`` > 0) minus that once on each step that turns closing into opening
(closing speed > 0 before it, ≤ 0 after) nearer than ``pass_radius_m`` to the target without
succeeding: a pass that misses. The evaluation ends such a flight a moment later (the divergence
rule, §3.1 rule 3: an advance angle above 90° is an opening speed), training without that rule
lets the pilot turn back for a success at the cost of about a second. This prices the miss
without ending the episode, so the critic still sees the recovery. It is not shaping: it moves the
optimum toward passes that do not miss, which is what the evaluation counts.
"""
from __future__ import annotations

import numpy as np

from agent.mdp.rowmath import ARRAYS, FLOATS, ops_for
from agent.mdp.task import REASON_CODE, TaskConfig

_MODEL3_A, _MODEL3_B, _MODEL3_C = 0.0888, -0.9436, 84.923797313630573   # Algorithm 4


def time_to_go(distance, closing_speed, accel: float, ops=None):
    """t_go = (√(v_c² + 2 a d) − v_c) / a, s: the time to close ``distance`` d (m) from closing speed
    v_c (m/s, > 0 toward the target) at constant acceleration a (m/s²) toward it. It is 0 at the
    target when closing, 2|v_c|/a when moving away from it (the time to turn back). Floats or arrays."""
    ops = ops or ops_for(distance)
    return (ops.sqrt(closing_speed * closing_speed + 2.0 * accel * distance) - closing_speed) / accel


def angle_reward_of(ops, model: str, cfg: TaskConfig, advance_angle_deg):
    """Per-step (non-terminal) reward of thesis model 1, 2 or 3 for an advance angle in degrees
    (a float, or an array: ``ops``, agent.mdp.rowmath)."""
    if model == "model1":
        values = cfg.model1_step_values if ops is FLOATS else np.asarray(cfg.model1_step_values, dtype=np.float64)
        return values[ops.step_index(cfg.model1_step_edges_deg, advance_angle_deg)]
    if model == "model2":
        return 1.0 - advance_angle_deg / 90.0
    if model == "model3":
        return _MODEL3_A * ops.tan(ops.radians(_MODEL3_B * advance_angle_deg + _MODEL3_C))
    raise ValueError(f"no per-step angle reward for model {model!r}")


def angle_reward(model: str, cfg: TaskConfig, advance_angle_deg: float) -> float:
    """:func:`angle_reward_of` one angle."""
    return float(angle_reward_of(FLOATS, model, cfg, float(advance_angle_deg)))


def angle_reward_rows(model: str, cfg: TaskConfig, advance_angle_deg) -> np.ndarray:
    """:func:`angle_reward_of` an array of angles."""
    return angle_reward_of(ARRAYS, model, cfg, np.asarray(advance_angle_deg, dtype=np.float64))


FAILURES = ("crash", "diverged", "tilted", "lost")
_IS_FAILURE = np.zeros(len(REASON_CODE), dtype=bool)      # by reason code
_IS_FAILURE[[REASON_CODE[r] for r in FAILURES]] = True
_SUCCESS, _NONE = REASON_CODE["success"], REASON_CODE[None]


def reward_of(ops, model: str, cfg: TaskConfig, prev_distance, distance, advance_angle_deg, n_steps, dt, reason,
              action=None, prev_action=None, rates_PQ=None, closing_mps=None):
    """Reward of one control step (see the module docstring for each model) of one vehicle
    (floats, ``ops`` agent.mdp.rowmath.FLOATS) or of n at once (arrays of n, ARRAYS).

    ``prev_distance``/``distance``: m to the target before/after the step; ``n_steps``: control
    steps taken so far, this one included; ``dt``: control period, s; ``reason``: the step's
    outcome code from :func:`agent.mdp.task.terminal_codes` ("timeout" included; 0 if it goes on);
    ``action``/``prev_action``: the commands (c_T, c_My, c_Mx) of this step and the one before, as
    their three components (only the progress model's smoothness term reads them; NaN in
    ``prev_action``, or None, = no previous action); ``rates_PQ``: body roll and pitch rates after
    the step, rad/s (min_time's rate cost); ``closing_mps``: the closing speed toward the target
    before and after the step, m/s (min_time's time-to-go term).
    """
    success, failure = reason == _SUCCESS, _IS_FAILURE[reason]
    if model in ("model1", "model2", "model3"):
        per_step = angle_reward_of(ops, model, cfg, advance_angle_deg)
        won = (cfg.success_reward_constant if model == "model3" else
               cfg.success_reward_constant / (n_steps * dt))
        return ops.where(reason == _NONE, per_step, ops.where(success, won, -cfg.failure_reward_constant * distance))
    if model == "progress":
        r = cfg.progress_gain * (prev_distance - distance) / cfg.radius_m - cfg.time_penalty_per_s * dt
        if cfg.smoothness_gain and action is not None and prev_action is not None:
            d0, d1, d2 = (a - b for a, b in zip(action, prev_action))
            cost = cfg.smoothness_gain * (d0 * d0 + d1 * d1 + d2 * d2)
            r = r - ops.where(cost != cost, 0.0, cost)         # NaN: no previous action, no smoothness cost
        return _ends(ops, r, success, failure, cfg.success_bonus, cfg.failure_penalty)
    if model == "min_time":
        r = cfg.progress_per_m * (prev_distance - distance) - cfg.time_penalty_per_s * dt
        if cfg.rate_cost and rates_PQ is not None:
            P, Q = rates_PQ
            r = r - cfg.rate_cost * (P * P + Q * Q) * dt
        if cfg.time_to_go_gain:
            a = cfg.time_to_go_accel_mps2
            before, after = closing_mps
            r = r + cfg.time_to_go_gain * (time_to_go(prev_distance, before, a, ops)
                                           - time_to_go(distance, after, a, ops))
        if cfg.pass_penalty:
            r = ops.add_where(r, -cfg.pass_penalty, passed_of(cfg, distance, closing_mps, reason))
        won = cfg.success_bonus
        if cfg.success_speed_bonus and ops.any(success):
            won = won + cfg.success_speed_bonus * ops.maximum(0.0, (prev_distance - distance) / dt)
        return _ends(ops, r, success, failure, won, cfg.failure_penalty)
    raise ValueError(f"unknown reward model {model!r} (expected one of model1, model2, model3, progress, min_time)")


def passed_of(cfg: TaskConfig, distance, closing_mps, reason):
    """Whether a control step was a pass that missed (floats or arrays): closing before it (closing
    speed > 0), not after (≤ 0), nearer than ``cfg.pass_radius_m`` to the target, the episode going
    on. min_time's ``pass_penalty`` charges these; the learner's pass curriculum
    (agent/learner/ddpg.py, ``curriculum_pass_penalty``) counts them instead and charges them at
    update time."""
    before, after = closing_mps
    return (before > 0.0) & (after <= 0.0) & (distance < cfg.pass_radius_m) & (reason == _NONE)


def _ends(ops, r, success, failure, bonus, penalty):
    """``r`` plus ``bonus`` where the step succeeded, minus ``penalty`` where it failed (only there)."""
    return ops.add_where(ops.add_where(r, bonus, success), -penalty, failure)


def reward_rows(model: str, cfg: TaskConfig, prev_distance, distance, advance_angle_deg, n_steps, dt,
                reason, action=None, prev_action=None, rates_PQ=None, closing_mps=None) -> np.ndarray:
    """:func:`reward_of` n vehicles (arrays of n; ``action``/``prev_action`` n × 3 with a row of NaN
    for none, ``rates_PQ`` n × 2, ``closing_mps`` a pair of (n,)), (n,)."""
    def cols(m, k):
        return None if m is None else tuple(np.asarray(m, dtype=np.float64)[:, j] for j in range(k))
    r = reward_of(ARRAYS, model, cfg, np.asarray(prev_distance, dtype=np.float64),
                  np.asarray(distance, dtype=np.float64), np.asarray(advance_angle_deg, dtype=np.float64),
                  np.asarray(n_steps), dt, np.asarray(reason), cols(action, 3), cols(prev_action, 3),
                  cols(rates_PQ, 2), None if closing_mps is None else tuple(np.asarray(c, dtype=np.float64)
                                                                             for c in closing_mps))
    return np.asarray(r, dtype=np.float64)


def reward(model: str, cfg: TaskConfig, prev_distance: float, distance: float,
           advance_angle_deg: float, n_steps: int, dt: float, terminated_reason: str | None,
           action=None, prev_action=None, rates_PQ=(0.0, 0.0), closing_mps=(0.0, 0.0)) -> float:
    """:func:`reward_of` one vehicle, its outcome ``terminated_reason`` by name ("success",
    "timeout", ..., or None); ``prev_action`` None = no previous action."""
    def comps(v):
        return None if v is None else tuple(float(c) for c in v)
    return float(reward_of(FLOATS, model, cfg, float(prev_distance), float(distance), float(advance_angle_deg),
                           int(n_steps), float(dt), REASON_CODE[terminated_reason], comps(action), comps(prev_action),
                           comps(rates_PQ), comps(closing_mps)))
