"""The one stepping path: N vehicles on the task, as arrays (DESIGN §5).

    stepper = Stepper(Links.discover(14550, 16), task)     # sitl-run --lockstep --vehicles 16
    stepper.reset(i, start, motion=motion)                 # one vehicle's episode begins
    out = stepper.step(rows, actions)                      # one decision of each row: arrays

Everything that turns an agent decision into vehicle commands and back into what the learner
sees lives here, once, for every caller: one vehicle (agent/vehicles/env.py's ``SitlEnv`` is a view of one
row), the gymnasium vector env (agent/vehicles/vector_env.py), evaluation and training rollouts
(agent/vehicles/rollouts.py over agent/vehicles/fleet.py) and the Ray workers (agent/vehicles/ray_workers.py).

A decision: the action (a_T, a_My, a_Mx) of each row, clipped to [−1, 1], becomes the
coefficients (c_T, c_My, c_Mx) = (a_T, s·a_My, s·a_Mx) with s = ``task.action_moment_scale``
(1 = the thesis's full moment authority), sent to the vehicle stamped with its current sim time
(agent/vehicles/link.py: the commands of a round in one datagram per port); the reply is the state one
control period later. With ``action_repeat`` K > 1 the pilot decides every K control periods:
the same command is held, the rules below are applied after each period and the rewards summed.
Each row's reply is taken as it comes, and a row with periods left gets its next command at once;
the rows whose replies came together are computed together. Then, as in thesis §3.3 steps 3–6:
distance and advance angle, terminal rules (agent/mdp/task.py), reward (agent/mdp/rewards.py) and, once
the decision is done, the observation (agent/mdp/observation.py), each as arrays over the rows.
Every row is the bits its vehicle gives alone (tests/test_rows.py), so a vehicle's episode does
not depend on which others flew with it.

Episodes (:meth:`Stepper.reset`): the vehicle is placed (MAV_CMD_USER_1) at the start with the
yaw given (0 in the thesis, §3.2), at rest and level, and optionally set in motion
(MAV_CMD_USER_2, reset in motion). :meth:`Stepper.draw_start` draws a start: in evaluation on the
sphere of radius r around the target (eq 3.1, or uniform: ``task.start_sampling``), in training
from the task's ``train:`` part (agent.mdp.task.sample_training_start: exploring starts, some in
motion). Training also has its own terminal rules and reward (``TaskConfig.training()``); each
row is in training or evaluation on its own (``Stepper.training``).

T_min (s): the point-mass time-optimal bound of an episode started at rest, to the nearest
point of the success sphere (agent/mdp/tmin.py), from the vehicle's own parameters read over the link;
solved when first asked for (:meth:`Stepper.T_min`; ~0.4 s a start), for rows with
``compute_t_min`` on. Crash: the vehicle cannot go below z = 0; ground contact ends the episode
as ``crash`` (the vehicle disarms on a hard touchdown and announces it; a soft landing is still a
failure of this task: the target is well above the ground).

The link's own failures are not outcomes of the task: a row whose vehicle failed in a decision
comes back in ``Outcome.failed`` (its episode is lost) and the others' results stand.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent.vehicles.link import LinkError, State, VehicleInfo
from agent.vehicles.links import Links
from agent.mdp.observation import ObservationBuilder
from agent.mdp.rewards import passed_of, reward_of, reward_rows
from agent.mdp.rowmath import FLOATS
from agent.mdp.task import (AT_REST, REASON_NAMES, Motion, TaskConfig, approach, approach_rows, sample_start,
                        sample_training_start, terminal_codes, terminal_rows, tilt, tilt_deg_rows)
from agent.mdp.tmin import sphere_job, t_min

GROUND_Z_M = 0.0       # NED z of the ground at home: z >= this is ground contact


@dataclass
class Outcome:
    """One decision of the rows ``rows`` (those whose vehicles answered), as arrays in that order."""
    rows: np.ndarray            # (k,) int: the rows
    obs: np.ndarray             # (k, obs_dim) float32: the observation after the decision
    reward: np.ndarray          # (k,) float64: the rewards of its control periods, summed
    terminated: np.ndarray      # (k,) bool
    truncated: np.ndarray       # (k,) bool
    reason: np.ndarray          # (k,) int8: agent.mdp.task.REASON_NAMES code of the episode's end (0: goes on)
    passes: np.ndarray          # (k,) float64: its control periods that were passes that missed (rewards.passed_of)
    failed: dict                # row -> the LinkError that interrupted it (its episode is lost)


def clip_actions(actions) -> np.ndarray:
    """Actions (a_T, a_My, a_Mx) per row as float64 in [−1, 1], (k, 3)."""
    return np.minimum(np.maximum(np.asarray(actions, dtype=np.float64).reshape(-1, 3), -1.0), 1.0)


def state_rows(states) -> np.ndarray:
    """Link states (agent.vehicles.link.State) as a (k, 13) float64 array in State's field order."""
    return np.array(states, dtype=np.float64).reshape(-1, len(State._fields))


# columns of state_rows
_T, _POS, _VEL, _THETA, _PHI, _PSI, _PQ, _RATES = 0, slice(1, 4), slice(4, 7), 7, 8, 9, slice(10, 12), slice(10, 13)


class Stepper:
    """N vehicles (``links``, connected) flying ``task`` (module docstring). Row i is vehicle
    ``links[i]``; per-row settings (``training``, ``compute_t_min``, ``record_path``) are arrays
    the callers set."""

    def __init__(self, links: Links, task: TaskConfig, action_repeat: int | None = None, training: bool = False,
                 compute_t_min: bool = True, record_path: bool = False):
        action_repeat = task.action_repeat if action_repeat is None else action_repeat
        if action_repeat < 1:
            raise ValueError(f"action_repeat: must be >= 1, got {action_repeat}")
        self.links, self.task, self.n = links, task, len(links)
        # the pilot decides every action_repeat control periods (the vehicle still steps each one;
        # terminal rules and rewards are applied at every control step, rewards summed)
        self.action_repeat = action_repeat
        self.moment_scale = task.action_moment_scale
        self.obs_builder = ObservationBuilder(task)
        self.target = np.asarray(task.target_ned, dtype=np.float64)
        self._target = tuple(float(c) for c in task.target_ned)
        self._train_rules = task.training()
        n = self.n
        self.infos: list[VehicleInfo] = [None] * n
        self.dt = np.zeros(n)
        for i in range(n):
            self.refresh(i)
        self.training = np.full(n, bool(training))
        # agent/mdp/tmin.py's numerical bound takes ~0.4 s a start: training turns it off for its own
        # episodes (no T_min there) and on for evaluations
        self.compute_t_min = np.full(n, bool(compute_t_min))
        self.record_path = np.full(n, bool(record_path))
        self.steps = np.zeros(n, dtype=np.int64)
        self.t0_ms = np.zeros(n, dtype=np.int64)
        self.distance = np.full(n, math.nan)
        self.closing = np.zeros(n)                    # m/s toward the target (min_time's time-to-go term)
        self.prev_action = np.full((n, 3), math.nan)  # NaN: no previous action (the first step)
        self.start: list = [None] * n
        self.motion: list[Motion] = [AT_REST] * n
        self.paths: list[list] = [[] for _ in range(n)]
        self._T_min: list = [math.nan] * n            # None: to be solved when asked for
        self._t_min_cache: dict[tuple, float] = {}

    def refresh(self, i: int) -> VehicleInfo:
        """Take vehicle ``i``'s parameters as its link read them (at connect, after a reconnect);
        LinkError if it is not a lockstep vehicle."""
        link = self.links[i]
        info = link.info
        if not info.lockstep:
            raise LinkError(f"vehicle at {link.name} runs in real time; start it with `sitl-run --lockstep`")
        self.infos[i] = info
        self.dt[i] = info.control_period_s
        return info

    # -- the task's settings per row ------------------------------------------------------------------
    def rules(self, i: int) -> TaskConfig:
        """The terminal rules, time limit and reward in force for row ``i``: the task's, or training's own."""
        return self._train_rules if self.training[i] else self.task

    def v_max_mps(self, i: int = 0) -> tuple[float, float, float]:
        return self.infos[i].v_max_mps

    def t_min_job(self, start, i: int = 0) -> tuple:
        """The arguments of agent.mdp.tmin.t_min for T_min from rest at ``start`` on vehicle ``i``."""
        v = self.infos[i]
        return sphere_job(start, self.target, self.task.terminal_distance_m, v.k, v.g_mps2, v.v_max_mps)

    def t_min_for(self, start, i: int = 0) -> float:
        """T_min (s) from rest at ``start`` to the nearest point of the success sphere (radius the
        terminal distance around the target): success is declared there, so a bound to the target
        itself would not bound the completion time. Cached per start (evaluations repeat starts)."""
        job = self.t_min_job(tuple(float(c) for c in start), i)
        if job not in self._t_min_cache:
            self._t_min_cache[job] = t_min(*job)
        return self._t_min_cache[job]

    def T_min(self, i: int) -> float:
        """Row ``i``'s episode T_min (s; module docstring), solved when first asked for; NaN if off
        or the start is in motion (T_min is a bound from rest)."""
        if self._T_min[i] is None:
            self._T_min[i] = self.t_min_for(self.start[i], i)
        return self._T_min[i]

    # -- episodes -----------------------------------------------------------------------------------------
    def draw_start(self, rng: np.random.Generator, i: int) -> tuple[np.ndarray, Motion]:
        """A start (NED position, m; Motion) for row ``i`` from ``rng``: training's start distribution
        if the row is in training, else the evaluation's sphere (at rest)."""
        if self.training[i]:
            return sample_training_start(rng, self.task, self.v_max_mps(i))
        return sample_start(rng, self.target, self.task.radius_m, self.task.start_sampling), AT_REST

    def reset(self, i: int, start, yaw: float = 0.0, motion: Motion | None = None) -> None:
        """Begin an episode of row ``i`` at ``start`` (NED, m) with ``yaw`` (rad), at rest and level
        or in ``motion`` (a Motion). LinkError (CommandDenied, LinkLost, ...) from the vehicle."""
        link = self.links[i]
        start = np.asarray(start, dtype=np.float64)
        motion = Motion(*(motion or AT_REST))
        state = link.reset(tuple(start), float(yaw), tuple(self.target))
        if not motion.at_rest:
            state = link.reset_motion(motion.vel_ned, motion.phi, motion.theta, motion.P, motion.Q)
        self.start[i], self.motion[i] = start, motion
        self._T_min[i] = None if self.compute_t_min[i] and motion.at_rest else math.nan
        self.steps[i] = 0
        self.t0_ms[i] = state.t_ms
        self.prev_action[i] = math.nan
        s = state_rows([state])
        d, closing, _ = approach_rows(s[:, _POS], s[:, _VEL], self.target)
        self.distance[i], self.closing[i] = d[0], closing[0]
        self.paths[i] = [state.position] if self.record_path[i] else []

    def aim(self, task: TaskConfig, rows) -> None:
        """Fly ``rows`` on toward ``task``'s target under its rules from where they are now, without
        a reset (a mission's next leg or sub-goal, agent/cli/mission.py): their episode clock, steps and
        distance start again here, in whatever motion they have (no T_min: that is a bound from
        rest); the previous action stays, as the policy saw it. The target is every row's."""
        self.task, self._train_rules = task, task.training()
        self.target = np.asarray(task.target_ned, dtype=np.float64)
        self._target = tuple(float(c) for c in task.target_ned)
        for i in rows:
            s = self.links[i].state
            self.start[i] = np.array(s.position)
            self.motion[i] = Motion(s.velocity, s.phi, s.theta, s.P, s.Q)
            self._T_min[i] = math.nan
            self.steps[i], self.t0_ms[i] = 0, s.t_ms
            self.distance[i], self.closing[i], _ = approach(FLOATS, s.x, s.y, s.z, s.x_dot, s.y_dot, s.z_dot,
                                                            self._target)

    def state(self, i: int) -> State | None:
        return self.links[i].state

    def t(self, i: int) -> float:
        """Row ``i``'s episode time, s (sim time since its reset)."""
        s = self.links[i].state
        return (s.t_ms - int(self.t0_ms[i])) / 1000.0 if s is not None else 0.0

    def observe(self, rows) -> np.ndarray:
        """The observations of ``rows`` (k × obs_dim, float32)."""
        rows = np.asarray(rows, dtype=np.intp)
        if len(rows) == 1:                            # one vehicle: on floats, the same bits (agent/mdp/rowmath.py)
            i = int(rows[0])
            s = self.links[i].state
            return self.obs_builder.build_one(s.x, s.y, s.z, s.x_dot, s.y_dot, s.z_dot, s.phi, s.theta, s.psi,
                                              s.P, s.Q, s.R, self._target, tuple(self.prev_action[i].tolist()))
        s = state_rows([self.links[i].state for i in rows])
        return self.obs_builder.build_rows(s[:, _POS], s[:, _VEL], s[:, [_PHI, _THETA, _PSI]], s[:, _RATES],
                                           self.target, self.prev_action[rows])

    def info(self, i: int, reason: str | int | None) -> dict:
        """Row ``i``'s gymnasium ``info``: ``reason`` (None, "success", "timeout", "diverged", "crash",
        "tilted", "lost"; a code is named), ``distance`` (m), ``t`` (s since the reset), ``success``,
        ``steps`` (control periods); at the episode's end also ``T_min`` (s) where it is defined
        (``compute_t_min`` on, a start at rest). Plain Python values: no NaN, so two equal episodes
        give equal infos."""
        if not isinstance(reason, (str, type(None))):
            reason = REASON_NAMES[reason]
        info = {"reason": reason, "distance": float(self.distance[i]), "t": self.t(i),
                "success": reason == "success", "steps": int(self.steps[i])}
        if reason is not None and self.compute_t_min[i] and self.motion[i].at_rest and self.start[i] is not None:
            info["T_min"] = float(self.T_min(i))
        return info

    # -- a decision ---------------------------------------------------------------------------------------
    def coefficients(self, a: np.ndarray) -> np.ndarray:
        """The commands of clipped actions ``a`` (k × 3): (c_T, c_My, c_Mx) = (a_T, s·a_My, s·a_Mx),
        s the moment scale."""
        c = a.copy()
        c[:, 1:] *= self.moment_scale
        return c

    def step(self, rows, actions, meanwhile=None) -> Outcome:
        """One decision of each of ``rows`` (distinct, each with an episode under way) with its
        row of ``actions`` (k × 3): ``action_repeat`` control periods, fewer if its episode ends.

        ``meanwhile(period, periods)``, if given, runs once per control period, after that period's
        first commands went out and before their replies are awaited: the pilot's own work (the
        trainer's learner updates) then overlaps the vehicles' step on the other core instead of
        following it. Whatever it does must not touch these vehicles."""
        rows = np.asarray(rows, dtype=np.intp).reshape(-1)
        row_list = rows.tolist()
        k = len(row_list)
        a = clip_actions(actions)
        commands = self.coefficients(a).tolist()
        # per-row bookkeeping in Python lists: a decision is a handful of rows, numpy's per-call
        # cost would be most of it
        total, reason, passes = [0.0] * k, [0] * k, [0] * k
        terminated, truncated = [False] * k, [False] * k
        where = {r: j for j, r in enumerate(row_list)}
        left = [self.action_repeat] * k
        failed: dict[int, LinkError] = {}
        links = self.links
        links.send_steps(row_list, commands)
        K, begun = self.action_repeat, 1                  # periods whose commands went out
        if meanwhile is not None:
            meanwhile(0, K)
        while True:
            done, lost = links.wait_steps()
            if not done and not lost:
                break
            failed.update(lost)
            if not done:
                continue
            js = sorted(where[r] for r in done)
            whole = len(js) == k                          # every row of the decision at once: no indexing
            r_, te, tr, re, pa = self._after_period(rows if whole else rows[js], a if whole else a[js])
            again = []
            for j, r1, e1, e2, c1, p1 in zip(js, r_.tolist(), te.tolist(), tr.tolist(), re.tolist(), pa.tolist()):
                total[j] += r1
                passes[j] += p1
                terminated[j], truncated[j], reason[j] = e1, e2, c1
                left[j] -= 1
                if not (e1 or e2) and left[j]:
                    again.append(j)
            if again:
                links.send_steps([row_list[j] for j in again], [commands[j] for j in again])
                period = K - min(left[j] for j in again)
                if meanwhile is not None and period >= begun:
                    begun = period + 1
                    meanwhile(period, K)
        ok = [j for j, r in enumerate(row_list) if r not in failed] if failed else range(k)
        flown = rows[list(ok)] if failed else rows
        return Outcome(flown, self.observe(flown), np.array([total[j] for j in ok]),
                       np.array([terminated[j] for j in ok], dtype=bool), np.array([truncated[j] for j in ok], dtype=bool),
                       np.array([reason[j] for j in ok], dtype=np.int8),
                       np.array([passes[j] for j in ok], dtype=np.float64), failed)

    def _after_period(self, rows: np.ndarray, a: np.ndarray):
        """The vehicles' replies to one control period of actions ``a``: (reward, terminated,
        truncated, reason code, pass) per row. One row is computed on floats, several on arrays: the
        same formulas (agent/mdp/rowmath.py), the same bits."""
        if len(rows) == 1:
            return self._after_period_one(int(rows[0]), a[0])
        links, target = self.links, self.target
        s = state_rows([links[i].state for i in rows])
        self.steps[rows] += 1
        pos, vel = s[:, _POS], s[:, _VEL]
        prev_distance, prev_closing = self.distance[rows], self.closing[rows]
        d, closing, angle = approach_rows(pos, vel, target)
        tilt = tilt_deg_rows(s[:, _PHI], s[:, _THETA])
        ended = [links[i].flight_end for i in rows]       # set when the vehicle announces a crash/disarm
        crashed = (pos[:, 2] >= GROUND_Z_M) | np.array([e is not None and e.reason in ("crash", "disarm")
                                                         for e in ended], dtype=bool)
        t = (s[:, _T] - self.t0_ms[rows]) / 1000.0
        steps, dt, prev_action = self.steps[rows], self.dt[rows], self.prev_action[rows]
        training = self.training[rows]
        n_training = np.count_nonzero(training)
        if n_training in (0, len(rows)):                  # one mode for all (the usual case)
            rules = self._train_rules if n_training else self.task
            terminated, truncated, reason = terminal_rows(steps, t, d, angle, crashed, rules, tilt)
            r = reward_rows(rules.reward_model, rules, prev_distance, d, angle, steps, dt, reason, a, prev_action,
                            s[:, _PQ], (prev_closing, closing))
            passed = passed_of(rules, d, (prev_closing, closing), reason)
        else:                                             # evaluation's rows and training's rows
            r = np.zeros(len(rows))
            terminated, truncated = np.zeros(len(rows), dtype=bool), np.zeros(len(rows), dtype=bool)
            reason, passed = np.zeros(len(rows), dtype=np.int8), np.zeros(len(rows), dtype=bool)
            for m, rules in ((~training, self.task), (training, self._train_rules)):
                te, tr, re = terminal_rows(steps[m], t[m], d[m], angle[m], crashed[m], rules, tilt[m])
                terminated[m], truncated[m], reason[m] = te, tr, re
                r[m] = reward_rows(rules.reward_model, rules, prev_distance[m], d[m], angle[m], steps[m], dt[m], re,
                                   a[m], prev_action[m], s[m][:, _PQ], (prev_closing[m], closing[m]))
                passed[m] = passed_of(rules, d[m], (prev_closing[m], closing[m]), re)
        self.distance[rows], self.closing[rows], self.prev_action[rows] = d, closing, a
        if np.count_nonzero(self.record_path):
            for i in rows[self.record_path[rows]]:
                self.paths[i].append(links[i].state.position)
        return r, terminated, truncated, reason, passed

    def _after_period_one(self, i: int, a: np.ndarray):
        """:meth:`_after_period` of row ``i`` alone, on floats (a few microseconds, not numpy's per-call cost)."""
        link = self.links[i]
        s = link.state
        self.steps[i] += 1
        step = int(self.steps[i])
        prev_distance, prev_closing = float(self.distance[i]), float(self.closing[i])
        d, closing, angle = approach(FLOATS, s.x, s.y, s.z, s.x_dot, s.y_dot, s.z_dot, self._target)
        end = link.flight_end                              # set when the vehicle announces a crash/disarm
        crashed = s.z >= GROUND_Z_M or (end is not None and end.reason in ("crash", "disarm"))
        rules = self.rules(i)
        terminated, truncated, reason = terminal_codes(FLOATS, step, (s.t_ms - int(self.t0_ms[i])) / 1000.0, d, angle,
                                                       crashed, rules, tilt(FLOATS, s.phi, s.theta))
        action = tuple(a.tolist())
        r = reward_of(FLOATS, rules.reward_model, rules, prev_distance, d, angle, step, float(self.dt[i]), reason,
                      action, tuple(self.prev_action[i].tolist()), (s.P, s.Q), (prev_closing, closing))
        passed = passed_of(rules, d, (prev_closing, closing), reason)
        self.distance[i], self.closing[i], self.prev_action[i] = d, closing, action
        if self.record_path[i]:
            self.paths[i].append(s.position)
        return (np.array([r]), np.array([terminated]), np.array([truncated]), np.array([reason], dtype=np.int8),
                np.array([passed]))
