"""`SitlEnv`: the thesis task (§3.1–3.3.4) as a gymnasium environment flying `sitl-run` in lockstep.

Two modes (DESIGN §5: training and evaluation are separate). ``training = False`` (evaluation,
the default): the thesis task — starts on the sphere, the task's terminal rules, time limit and
reward. ``training = True``: the task's ``train:`` part — its start distribution
(agent.task.sample_training_start: exploring starts, some in motion) and its own rules and
reward (``TaskConfig.training()``). The observation is the same in both.

reset: the vehicle is placed (MAV_CMD_USER_1) at rest, level, with yaw 0 as in the thesis (§3.2,
all state variables but the position are zero): in evaluation at a random point on the sphere of
radius r around the target (eq 3.1, or uniform on the sphere: ``task.start_sampling``);
``options={"start": (x, y, z)}`` (and optionally ``"yaw"``) places it at a given point instead
(evaluation on fixed starts), and ``"motion"`` (an agent.task.Motion) sets its velocity,
attitude and rates right after (MAV_CMD_USER_2, reset in motion). A training start in motion
goes the same way.

step: the action (a_T, a_My, a_Mx), each in [−1, 1], becomes the coefficients (c_T, c_My, c_Mx)
= (a_T, s·a_My, s·a_Mx) with s = ``task.action_moment_scale`` (1 = the thesis's full moment
authority), sent to the vehicle stamped with the current sim time; the reply is the state one
control period later (``task.action_repeat`` K > 1: the pilot decides every K control periods,
the same command held, the rules below applied after each period, rewards summed). Then, as in
thesis §3.3 steps 3–6: observation (agent/observation.py), distance and advance angle, terminal
rules (agent/task.py), reward (agent/rewards.py).

``info`` (every step): ``reason`` (None, "success", "timeout", "diverged" or "crash"),
``distance`` (m), ``t`` (s since the reset), ``success``, ``steps``; on the episode's last
step also ``T_min`` (s, the point-mass time-optimal bound of this episode to the
nearest point of the success sphere, agent/tmin.py, from the vehicle's own parameters read over
the link: k = T_max/(m g) and the speed limits; NaN while ``compute_t_min`` is off or the start
is in motion). ``env.T_min`` is the same value, computed when first asked for, so no reset
waits for it. An evaluation over a fleet (agent/rollouts.py) turns the envs' own T_min off and
solves its starts' side by side instead.

Crash: the vehicle cannot go below z = 0; ground contact ends the episode as ``crash`` — the
vehicle disarms on a hard touchdown (announced as a flight end "crash"), and a soft landing is
still a failure of this task (the target is well above the ground).

The link's own failures are not outcomes of the task: :class:`agent.link.LinkLost` and
:class:`agent.link.VehicleRestarted` propagate; :meth:`SitlEnv.recover` waits for the vehicle
and the caller discards the interrupted episode.
"""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from agent.link import Link, LinkError, State, VehicleInfo
from agent.observation import ObservationBuilder
from agent.rewards import reward
from agent.task import (AT_REST, Motion, TaskConfig, advance_angle_deg, sample_start, sample_training_start,
                        terminal, tilt_deg)
from agent.tmin import sphere_job, t_min

GROUND_Z_M = 0.0       # NED z of the ground at home: z >= this is ground contact


class SitlEnv(gym.Env):
    """Fly the vehicle at ``link`` (an :class:`agent.link.Link`, connected here) on ``task``."""

    metadata = {"render_modes": []}

    def __init__(self, link: Link, task: TaskConfig, record_path: bool = False, compute_t_min: bool = True,
                 action_repeat: int | None = None, training: bool = False):
        action_repeat = task.action_repeat if action_repeat is None else action_repeat
        if action_repeat < 1:
            raise ValueError(f"action_repeat: must be >= 1, got {action_repeat}")
        self.link = link
        # the pilot decides every action_repeat control periods (the vehicle still steps each one;
        # terminal rules and rewards are applied at every control step, rewards summed)
        self.action_repeat = action_repeat
        self.moment_scale = task.action_moment_scale
        self.training = training
        # agent/tmin.py's numerical bound takes ~0.4 s a start on this machine: training turns it
        # off for its own episodes (T_min = NaN there) and on for evaluations
        self.compute_t_min = compute_t_min
        self.task = task
        self._train_rules = task.training()
        self.info_vehicle: VehicleInfo = link.info or link.connect()
        self._check_vehicle()
        self.obs_builder = ObservationBuilder(task)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self.obs_builder.obs_dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.target = np.asarray(task.target_ned, dtype=float)
        self.record_path = record_path
        self.path: list[tuple[float, float, float]] = []
        self.state: State | None = None
        self._steps = 0
        self._t0_ms = 0
        self._prev_action = None
        self._distance = math.nan
        self._closing = 0.0            # m/s toward the target (min_time's time-to-go term)
        self._T_min = math.nan          # T_min of this episode, None until first asked for (T_min)
        self.start = None
        self.motion = AT_REST
        self._t_min_cache: dict[tuple, float] = {}

    def _check_vehicle(self) -> None:
        v = self.info_vehicle
        if not v.lockstep:
            raise LinkError(f"vehicle at {self.link.address} runs in real time; start it with `sitl-run --lockstep`")

    @property
    def rules(self) -> TaskConfig:
        """The terminal rules, time limit and reward in force: the task's, or training's own."""
        return self._train_rules if self.training else self.task

    @property
    def v_max_mps(self) -> tuple[float, float, float]:
        v = self.info_vehicle
        return (v.v_max_x_mps, v.v_max_y_mps, v.v_max_z_mps)

    @property
    def dt(self) -> float:
        """Control period, s (the vehicle's SIM_CTRL_MS)."""
        return self.info_vehicle.control_period_s

    def t_min_job(self, start) -> tuple:
        """The arguments of agent.tmin.t_min for T_min from rest at ``start`` (:meth:`t_min_for`)."""
        v = self.info_vehicle
        return sphere_job(start, self.target, self.task.terminal_distance_m, v.k, v.g_mps2, self.v_max_mps)

    def t_min_for(self, start) -> float:
        """T_min (s) from rest at ``start`` to the nearest point of the success sphere (radius the
        terminal distance around the target): success is declared there, so a bound to the target
        itself would not bound the completion time. Cached per start (evaluations repeat starts)."""
        key = tuple(float(c) for c in start)
        if key not in self._t_min_cache:
            self._t_min_cache[key] = t_min(*self.t_min_job(key))
        return self._t_min_cache[key]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        motion = options.get("motion") or AT_REST
        if options.get("start") is not None:
            start = np.asarray(options["start"], dtype=float)
        elif self.training:
            start, motion = sample_training_start(self.np_random, self.task, self.v_max_mps)
        else:
            start = sample_start(self.np_random, self.target, self.task.radius_m, self.task.start_sampling)
        yaw = float(options.get("yaw", 0.0))
        self.state = self.link.reset(tuple(start), yaw, tuple(self.target))
        motion = Motion(*motion)
        if not motion.at_rest:
            self.state = self.link.reset_motion(motion.vel_ned, motion.phi, motion.theta, motion.P, motion.Q)
        self.start, self.motion = start, motion
        # T_min is the bound from rest: it is reported for starts at rest only
        self._T_min = None if self.compute_t_min and motion.at_rest else math.nan
        self._steps = 0
        self._t0_ms = self.state.t_ms
        self._prev_action = None
        self._distance = math.dist(self.state.position, self.target)
        self._closing = self.closing_speed(self.state)
        self.path = [self.state.position] if self.record_path else []
        return self._observe(), self._info(None)

    def step(self, action):
        a = self.clip_action(action)
        total = 0.0
        for _ in range(self.action_repeat):
            r, terminated, truncated, reason = self.after_control(self.link.step(*self.coefficients(a)), a)
            total += r
            if terminated or truncated:
                break
        return self.finish_step(total, terminated, truncated, reason)

    # -- step() in pieces: agent/fleet.py sends the commands of N vehicles before it reads any reply
    @staticmethod
    def clip_action(action) -> np.ndarray:
        """The action (a_T, a_My, a_Mx) as 3 floats in [−1, 1]."""
        return np.minimum(np.maximum(np.asarray(action, dtype=np.float64).reshape(3), -1.0), 1.0)

    def coefficients(self, a: np.ndarray) -> tuple[float, float, float]:
        """The command of action ``a``: (c_T, c_My, c_Mx) = (a_T, s·a_My, s·a_Mx), s the moment scale."""
        k = self.moment_scale
        return float(a[0]), k * float(a[1]), k * float(a[2])

    def after_control(self, s: State, a: np.ndarray):
        """The vehicle's reply ``s`` to one control period of action ``a``: (reward, terminated, truncated, reason)."""
        self.state = s
        self._steps += 1
        if self.record_path:
            self.path.append(s.position)
        prev_distance, prev_closing = self._distance, self._closing
        self._distance = d = math.dist(s.position, self.target)
        self._closing = self.closing_speed(s)
        angle = advance_angle_deg(s.velocity, s.position, self.target)
        end = self.link.flight_end          # set when the vehicle announces a crash/disarm
        crashed = s.z >= GROUND_Z_M or (end is not None and end.reason in ("crash", "disarm"))
        rules = self.rules
        terminated, truncated, reason = terminal(self._steps, self.t, d, angle, crashed, rules,
                                                 tilt_deg(s.phi, s.theta))
        r = reward(rules.reward_model, rules, prev_distance, d, angle, self._steps, self.dt,
                   reason, a, self._prev_action, (s.P, s.Q), (prev_closing, self._closing))
        self._prev_action = a
        return float(r), terminated, truncated, reason

    def finish_step(self, total: float, terminated: bool, truncated: bool, reason: str | None):
        """The gymnasium step result after the action's control periods."""
        return self._observe(), total, terminated, truncated, self._info(reason)

    def closing_speed(self, s: State) -> float:
        """The speed of ``s`` toward the target, m/s (negative: moving away; 0 at the target)."""
        rx, ry, rz = self.target[0] - s.x, self.target[1] - s.y, self.target[2] - s.z
        d = math.sqrt(rx * rx + ry * ry + rz * rz)
        vx, vy, vz = s.velocity
        return (vx * rx + vy * ry + vz * rz) / d if d > 1e-9 else 0.0

    @property
    def t(self) -> float:
        """Episode time, s (sim time since the reset)."""
        return (self.state.t_ms - self._t0_ms) / 1000.0 if self.state else 0.0

    def _observe(self) -> np.ndarray:
        s = self.state
        return self.obs_builder.build(s.position, s.velocity, s.euler, (s.P, s.Q, s.R),
                                      self.target, self._prev_action)

    @property
    def T_min(self) -> float:
        """This episode's T_min (s; module docstring), solved or fetched when first asked for."""
        if self._T_min is None:
            self._T_min = self.t_min_for(self.start)
        return self._T_min

    def _info(self, reason: str | None) -> dict:
        info = {"reason": reason, "distance": self._distance, "t": self.t,
                "success": reason == "success", "steps": self._steps}
        if reason is not None:
            info["T_min"] = self.T_min
        return info

    def recover(self, wait_s: float = 60.0) -> VehicleInfo:
        """After a link failure: wait for the vehicle (bounded), re-read its parameters."""
        self.info_vehicle = self.link.reconnect(wait_s)
        self._check_vehicle()
        self.state = None
        return self.info_vehicle

    def close(self) -> None:
        self.link.close()
