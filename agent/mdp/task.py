"""The thesis task: start on a sphere around the target (eq 3.1), terminal rules (§3.1).

Frames and units: NED world (z = 0 is the ground at home, z < 0 is up), metres, seconds,
degrees for the advance angle (as the thesis states it, §3.3.3).

Everything here is pure (numpy in, numbers out): the pilot (agent/vehicles/stepping.py) calls
:func:`sample_start` at reset, and :func:`approach` and :func:`terminal_codes` after every
control step. Each formula is written once over agent/mdp/rowmath.py's numbers: one vehicle's floats
(the per-vehicle forms :func:`advance_angle_deg`, :func:`tilt_deg`, :func:`terminal`) or the arrays
of all the vehicles that stepped at once (the ``_rows`` forms), each row the same bits as that
vehicle alone (tests/test_rows.py).
The reward models live in agent/mdp/rewards.py, the observation in agent/mdp/observation.py.
"""
from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from agent.mdp.rowmath import ARRAYS, FLOATS
from sitl import config
from sitl.config import require

REWARD_MODELS = ("model1", "model2", "model3", "progress", "min_time")
REASONS = ("success", "timeout", "diverged", "crash", "tilted", "lost")   # tilted, lost: training rules only

# Task keys that the ``train:`` part may set its own way (TrainConfig.rules); the evaluation
# always keeps the task's own values (DESIGN §5). Observation keys are not among them: a
# policy sees the same features in training and in evaluation.
TRAIN_RULE_KEYS = ("terminal_distance_m", "time_limit_s", "divergence", "divergence_after_steps",
                   "divergence_angle_deg", "tilt_limit_deg", "max_distance_m", "reward_model",
                   "model1_step_edges_deg", "model1_step_values", "success_reward_constant",
                   "failure_reward_constant", "progress_gain", "time_penalty_per_s", "success_bonus",
                   "failure_penalty", "smoothness_gain", "progress_per_m", "rate_cost", "success_speed_bonus",
                   "time_to_go_gain", "time_to_go_accel_mps2", "pass_penalty", "pass_radius_m")


@dataclass(frozen=True)
class TrainConfig:
    """The ``task.train:`` part: how *training* episodes start and end (task.yaml explains each key).

    ``start: task`` starts every training episode as the evaluation does (the thesis sphere, at
    rest, level); ``exploring`` draws a share ``eval_start_fraction`` that way and the rest at a
    distance uniform in ``start_distance_m`` in a direction uniform on the sphere, in motion
    (reset in motion, DESIGN §3): roll and pitch U(±tilt_max_rad), roll and pitch rates
    U(±rate_max_rad_s), and for a share ``velocity_fraction`` of them a velocity per axis
    N(0, velocity_std_mps²) plus U(0, velocity_toward_mps) toward the target, inside the speed
    limits (the others start with zero velocity).
    ``rules``: task keys (TRAIN_RULE_KEYS) that training sets its own way, e.g. its time limit,
    no divergence rule, its reward.
    """
    start: Literal["task", "exploring"] = "exploring"
    start_distance_m: tuple[float, float] = (0.7, 12.0)
    eval_start_fraction: float = 0.25
    velocity_fraction: float = 0.7
    velocity_std_mps: float = 3.0
    velocity_toward_mps: float = 0.0
    tilt_max_rad: float = 0.3
    rate_max_rad_s: float = 1.0
    rules: Any = field(default_factory=dict)

    def validate(self, where: str = "task.train") -> None:
        lo, hi = self.start_distance_m
        require(0 < lo <= hi, f"{where}.start_distance_m", f"must be 0 < min <= max, got {list(self.start_distance_m)}")
        for key in ("eval_start_fraction", "velocity_fraction"):
            v = getattr(self, key)
            require(0 <= v <= 1, f"{where}.{key}", f"must be in [0, 1], got {v}")
        for key in ("velocity_std_mps", "velocity_toward_mps", "rate_max_rad_s"):
            require(getattr(self, key) >= 0, f"{where}.{key}", f"must be >= 0, got {getattr(self, key)}")
        require(0 <= self.tilt_max_rad < math.pi / 2, f"{where}.tilt_max_rad",
                f"must be in [0, pi/2), got {self.tilt_max_rad}")
        require(isinstance(self.rules, dict), f"{where}.rules", f"must be a mapping of task keys, got {self.rules!r}")
        for key in self.rules:
            require(key in TRAIN_RULE_KEYS, f"{where}.rules.{key}",
                    f"not a key training may set (one of: {', '.join(TRAIN_RULE_KEYS)})")


@dataclass(frozen=True)
class TaskConfig:
    """The ``task:`` section of agent/configs/task.yaml (every key is explained there)."""
    radius_m: float = 10.0
    terminal_distance_m: float = 0.5
    time_limit_s: float = 30.0
    target_ned: tuple[float, float, float] = (0.0, 0.0, -30.0)
    start_sampling: Literal["thesis", "uniform"] = "thesis"
    divergence: bool = True
    divergence_after_steps: int = 50
    divergence_angle_deg: float = 90.0
    tilt_limit_deg: float = 0.0
    max_distance_m: float = 0.0
    # reward (agent/mdp/rewards.py)
    reward_model: Literal["model1", "model2", "model3", "progress", "min_time"] = "model1"
    model1_step_edges_deg: tuple[float, ...] = (90.0,)
    model1_step_values: tuple[float, ...] = (1.0, -1.0)
    success_reward_constant: float = 500.0
    failure_reward_constant: float = 10.0
    progress_gain: float = 10.0
    time_penalty_per_s: float = 1.0
    success_bonus: float = 10.0
    failure_penalty: float = 10.0
    smoothness_gain: float = 0.0
    progress_per_m: float = 1.0
    rate_cost: float = 0.0
    success_speed_bonus: float = 0.0
    time_to_go_gain: float = 0.0
    time_to_go_accel_mps2: float = 15.0
    pass_penalty: float = 0.0
    pass_radius_m: float = 3.0
    # observation (agent/mdp/observation.py) and action
    obs_normalization: Literal["scale01", "scale11", "running"] = "scale11"
    obs_attitude: Literal["sincos", "euler", "rotation"] = "rotation"
    obs_prev_action: bool = True
    obs_near_field_m: float = 1.0
    obs_line_of_sight: bool = False
    obs_pos_bound_m: float = 10.0
    obs_vel_bound_mps: float = 4.0
    obs_rate_bound_rad_s: float = 4.0
    obs_running_clip: float = 10.0
    action_moment_scale: float = 0.5
    action_repeat: int = 2
    # training (TrainConfig): starts, rules and reward of training episodes
    train: TrainConfig = field(default_factory=TrainConfig)

    def validate(self, where: str = "task") -> None:
        require(self.radius_m > 0, f"{where}.radius_m", f"must be > 0, got {self.radius_m}")
        require(0 < self.terminal_distance_m < self.radius_m, f"{where}.terminal_distance_m",
                f"must be > 0 and < radius_m ({self.radius_m}), got {self.terminal_distance_m}")
        require(self.time_limit_s > 0, f"{where}.time_limit_s", f"must be > 0, got {self.time_limit_s}")
        # z < 0 is up: the whole sphere must be above the ground, or starts would be underground.
        require(-self.target_ned[2] > self.radius_m, f"{where}.target_ned",
                f"target must be above the ground by more than radius_m = {self.radius_m} m "
                f"(z < -{self.radius_m}), got z = {self.target_ned[2]}")
        require(self.divergence_after_steps >= 0, f"{where}.divergence_after_steps",
                f"must be >= 0, got {self.divergence_after_steps}")
        require(0 < self.divergence_angle_deg <= 180, f"{where}.divergence_angle_deg",
                f"must be in (0, 180], got {self.divergence_angle_deg}")
        edges, values = self.model1_step_edges_deg, self.model1_step_values
        require(len(values) == len(edges) + 1, f"{where}.model1_step_values",
                f"needs one more value than model1_step_edges_deg ({len(edges)} edges), got {len(values)}")
        require(all(0 < e < 180 for e in edges) and list(edges) == sorted(set(edges)),
                f"{where}.model1_step_edges_deg", f"must be increasing, inside (0, 180), got {list(edges)}")
        for key in ("success_reward_constant", "failure_reward_constant", "progress_gain",
                    "time_penalty_per_s", "success_bonus", "failure_penalty", "smoothness_gain",
                    "progress_per_m", "rate_cost", "success_speed_bonus", "time_to_go_gain", "pass_penalty", "tilt_limit_deg",
                    "max_distance_m", "obs_near_field_m"):
            require(getattr(self, key) >= 0, f"{where}.{key}", f"must be >= 0, got {getattr(self, key)}")
        require(self.tilt_limit_deg <= 180, f"{where}.tilt_limit_deg", f"must be in [0, 180], got {self.tilt_limit_deg}")
        for key in ("obs_pos_bound_m", "obs_vel_bound_mps", "obs_rate_bound_rad_s", "obs_running_clip",
                    "time_to_go_accel_mps2", "pass_radius_m"):
            require(getattr(self, key) > 0, f"{where}.{key}", f"must be > 0, got {getattr(self, key)}")
        require(0 < self.action_moment_scale <= 1, f"{where}.action_moment_scale",
                f"must be in (0, 1], got {self.action_moment_scale}")
        require(self.action_repeat >= 1, f"{where}.action_repeat", f"must be >= 1, got {self.action_repeat}")
        if isinstance(self.train, TrainConfig):
            self.train.validate(f"{where}.train")
            if self.train.rules:                     # the training view must be a valid task too
                self.training().validate(f"{where}.train.rules")

    def training(self) -> "TaskConfig":
        """The task as training episodes use it: the ``train.rules`` keys replaced (starts: ``train``)."""
        if not self.train.rules:
            return self
        hints = typing.get_type_hints(TaskConfig)
        values = {k: config._coerce(hints[k], v, f"task.train.rules.{k}") for k, v in self.train.rules.items()}
        return dataclasses.replace(self, train=dataclasses.replace(self.train, rules={}), **values)


def _deep_merge(base: dict, top: dict) -> dict:
    """``base`` with ``top``'s keys laid over it; nested mappings merge key by key (``train:``),
    except an empty mapping, which replaces (``rules: {}``: no rules of training's own)."""
    out = dict(base)
    for k, v in top.items():
        out[k] = _deep_merge(out[k], v) if v and isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_task_config(user: dict | None = None, overrides: dict | None = None,
                     preset: dict | None = None) -> TaskConfig:
    """Shipped task.yaml, then a preset's ``task:`` keys (agent/configs/ddpg_<name>.yaml), then the
    user file's ``task:`` section, then ``overrides`` (flat; None values ignored). Nested parts
    (``train:``, ``train.rules:``) merge key by key, so a user file may set one key of them."""
    data = config.shipped_yaml("agent", "task.yaml")["task"]
    for layer in ((preset or {}).get("task"), (user or {}).get("task")):
        if layer is None:
            continue
        if not isinstance(layer, dict):
            raise config.ConfigError(f"task: must be a mapping of keys, got {type(layer).__name__}")
        data = _deep_merge(data, layer)
    if overrides:
        data.update({k: v for k, v in overrides.items() if v is not None})
    return config.from_dict(TaskConfig, data, "task")


def sample_start(rng: np.random.Generator, target_ned, radius_m: float,
                 mode: str = "thesis") -> np.ndarray:
    """A start position (NED, m) on the sphere of radius ``radius_m`` around ``target_ned``.

    ``thesis``: eq 3.1 with φ ~ U(0, π), θ ~ U(0, 2π) — the polar angle is uniform, so the
    density on the sphere is ∝ 1/sin φ: starts cluster at the poles (straight above and below
    the target). ``uniform``: cos φ ~ U(−1, 1), which is uniform on the sphere (Archimedes).
    z0 = r cos φ is along NED down, so φ = 0 is below the target.
    """
    if mode == "thesis":
        phi = rng.uniform(0.0, math.pi)
    elif mode == "uniform":
        phi = math.acos(rng.uniform(-1.0, 1.0))
    else:
        raise ValueError(f"start sampling mode must be 'thesis' or 'uniform', got {mode!r}")
    theta = rng.uniform(0.0, 2.0 * math.pi)
    offset = radius_m * np.array([math.sin(phi) * math.cos(theta),     # eq 3.1
                                  math.sin(phi) * math.sin(theta),
                                  math.cos(phi)])
    return np.asarray(target_ned, dtype=float) + offset


# Episode outcomes as small integers in the array forms: 0 = none (the episode goes on), else
# 1 + the index in REASONS; REASON_NAMES maps a code back to its name (None for 0).
REASON_NAMES = (None,) + REASONS
REASON_CODE = {name: code for code, name in enumerate(REASON_NAMES)}


def approach(ops, px, py, pz, vx, vy, vz, target_ned):
    """The approach to the target of one vehicle (floats, ``ops`` agent.mdp.rowmath.FLOATS) or of n
    (arrays of n, ARRAYS) from the NED position and velocity components: (distance (m), closing
    speed (m/s, > 0 toward the target, 0 at it), advance angle (degrees in [0, 180])).

    The advance angle is the angle between the velocity and the vector from the vehicle to the
    target. At zero velocity (below 1e-9 m/s) the direction of flight is undefined; we return 90°:
    neither toward nor away, the zero of reward models 2 and 3, and not "diverged" (> 90°).
    At the target itself (distance below 1e-9 m) we return 0° (any motion starts there).
    """
    tx, ty, tz = target_ned
    ex, ey, ez = tx - px, ty - py, tz - pz               # from the vehicle to the target
    dist = ops.sqrt(ex * ex + ey * ey + ez * ez)
    speed = ops.sqrt(vx * vx + vy * vy + vz * vz)
    dot = vx * ex + vy * ey + vz * ez
    near, still = dist < 1e-9, speed < 1e-9
    closing = ops.divide_where(dot, dist, dist > 1e-9)
    denominator = speed * dist
    angle = ops.degrees(ops.acos_clipped(ops.divide_where(dot, denominator, denominator > 0)))
    return dist, closing, ops.where(near, 0.0, ops.where(still, 90.0, angle))


def approach_rows(pos_ned, vel_ned, target_ned) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`approach` of n vehicles from positions and velocities (n × 3, NED) and the target (3,)."""
    pos, vel = np.asarray(pos_ned, dtype=np.float64), np.asarray(vel_ned, dtype=np.float64)
    return approach(ARRAYS, pos[:, 0], pos[:, 1], pos[:, 2], vel[:, 0], vel[:, 1], vel[:, 2],
                    [float(c) for c in target_ned])


def advance_angle_deg_rows(vel_ned, pos_ned, target_ned) -> np.ndarray:
    """The advance angle of each row, degrees in [0, 180] (:func:`approach`)."""
    return approach_rows(pos_ned, vel_ned, target_ned)[2]


def advance_angle_deg(vel_ned, pos_ned, target_ned) -> float:
    """The advance angle of one vehicle, degrees in [0, 180] (:func:`approach`)."""
    (px, py, pz), (vx, vy, vz) = (float(c) for c in pos_ned), (float(c) for c in vel_ned)
    return approach(FLOATS, px, py, pz, vx, vy, vz, [float(c) for c in target_ned])[2]


def tilt(ops, phi, theta):
    """Angle between the body z axis and the NED down axis, degrees: cos(tilt) = cos φ cos θ (eq 3.26),
    of roll ``phi`` and pitch ``theta`` (rad): floats or arrays (``ops``, :func:`approach`)."""
    return ops.degrees(ops.acos_clipped(ops.cos(phi) * ops.cos(theta)))


def tilt_deg_rows(phi, theta) -> np.ndarray:
    """:func:`tilt` of arrays."""
    return tilt(ARRAYS, np.asarray(phi, dtype=np.float64), np.asarray(theta, dtype=np.float64))


def tilt_deg(phi: float, theta: float) -> float:
    """:func:`tilt` of one vehicle."""
    return tilt(FLOATS, float(phi), float(theta))


def terminal_codes(ops, step, t_s, distance_m, advance_angle_deg, crashed, cfg: TaskConfig, tilt_deg=0.0):
    """Terminal rules of thesis §3.1 after a control step: ``(terminated, truncated, reason code)``
    (:data:`REASON_NAMES`) of one vehicle (floats, ``ops`` FLOATS) or of n (arrays, ARRAYS).

    ``step``: control steps taken in the episode (1 after the first); ``t_s``: episode time;
    ``tilt_deg``: degrees (:func:`tilt`). In priority order: ``crash`` (ground contact too fast,
    reported by the vehicle; terminated, failure), ``success`` (distance <= terminal distance;
    terminated), ``diverged`` (with ``divergence`` on, from step ``divergence_after_steps`` on,
    advance angle > ``divergence_angle_deg``; terminated, failure), and two rules of ours that
    only training turns on (0 = off): ``tilted`` (tilt above ``tilt_limit_deg``) and ``lost``
    (farther than ``max_distance_m``), both terminated failures; then ``timeout`` (t_s >= time
    limit; *truncated*: the state is not terminal, so the learner must keep bootstrapping from
    it). Otherwise code 0 (None).
    """
    c = REASON_CODE
    # lowest priority first: a higher rule writes over it; float-accumulated episode time:
    # 1500 x 0.02 s may be 29.999...
    reason = ops.where(t_s >= cfg.time_limit_s - 1e-9, c["timeout"], 0)
    if cfg.max_distance_m:
        reason = ops.where(distance_m > cfg.max_distance_m, c["lost"], reason)
    if cfg.tilt_limit_deg:
        reason = ops.where(tilt_deg > cfg.tilt_limit_deg, c["tilted"], reason)
    if cfg.divergence:
        reason = ops.where((step >= cfg.divergence_after_steps) & (advance_angle_deg > cfg.divergence_angle_deg),
                           c["diverged"], reason)
    reason = ops.code(ops.where(crashed, c["crash"], ops.where(distance_m <= cfg.terminal_distance_m,
                                                               c["success"], reason)))
    return (reason != 0) & (reason != c["timeout"]), reason == c["timeout"], reason


def terminal_rows(step, t_s, distance_m, advance_angle_deg, crashed, cfg: TaskConfig,
                  tilt=0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`terminal_codes` of n vehicles (arrays of n, or scalars for all): bool, bool, int8 arrays."""
    distance_m = np.asarray(distance_m, dtype=np.float64)
    return terminal_codes(ARRAYS, np.asarray(step), np.asarray(t_s), distance_m, np.asarray(advance_angle_deg),
                          np.asarray(crashed, dtype=bool), cfg, np.asarray(tilt))


def terminal(step: int, t_s: float, distance_m: float, advance_angle_deg: float,
             crashed: bool, cfg: TaskConfig, tilt: float = 0.0) -> tuple[bool, bool, str | None]:
    """:func:`terminal_codes` of one vehicle: ``(terminated, truncated, reason)``, reason a name or None."""
    terminated, truncated, reason = terminal_codes(FLOATS, int(step), float(t_s), float(distance_m),
                                                   float(advance_angle_deg), bool(crashed), cfg, float(tilt))
    return bool(terminated), bool(truncated), REASON_NAMES[reason]


class Motion(typing.NamedTuple):
    """The motion of a start (reset in motion, DESIGN §3): NED velocity (m/s), roll φ and pitch θ
    (rad), body roll and pitch rates P, Q (rad/s). All zero = at rest and level."""
    vel_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    phi: float = 0.0
    theta: float = 0.0
    P: float = 0.0
    Q: float = 0.0

    @property
    def at_rest(self) -> bool:
        return not any(self.vel_ned) and not (self.phi or self.theta or self.P or self.Q)


AT_REST = Motion()


def sample_motion(rng: np.random.Generator, velocity_std_mps: float, tilt_max_rad: float, rate_max_rad_s: float,
                  v_max_mps, toward=None, velocity_toward_mps: float = 0.0) -> Motion:
    """A random motion: velocity per axis N(0, σ²), plus U(0, velocity_toward_mps) along the unit
    vector ``toward`` if given, clipped inside the speed limits ``v_max_mps`` (3 values, m/s; 1 %
    inside, since the vehicle denies a velocity beyond them), roll and pitch U(±tilt_max), roll
    and pitch rates U(±rate_max)."""
    vmax = 0.99 * np.asarray(v_max_mps, dtype=float)
    vel = rng.normal(0.0, velocity_std_mps, 3)
    if toward is not None and velocity_toward_mps > 0:
        vel = vel + np.asarray(toward) * rng.uniform(0.0, velocity_toward_mps)
    vel = np.clip(vel, -vmax, vmax)
    phi, theta = rng.uniform(-tilt_max_rad, tilt_max_rad, 2)
    P, Q = rng.uniform(-rate_max_rad_s, rate_max_rad_s, 2)
    return Motion(tuple(float(v) for v in vel), float(phi), float(theta), float(P), float(Q))


def sample_training_start(rng: np.random.Generator, task: TaskConfig, v_max_mps) -> tuple[np.ndarray, Motion]:
    """A training start (position NED, m; :class:`Motion`) drawn from ``task.train`` (TrainConfig)."""
    tr = task.train
    target = np.asarray(task.target_ned, dtype=float)
    if tr.start == "task" or rng.random() < tr.eval_start_fraction:
        return sample_start(rng, target, task.radius_m, task.start_sampling), AT_REST
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)                         # uniform direction on the sphere
    start = target + rng.uniform(*tr.start_distance_m) * u
    start[2] = min(start[2], -0.5)                 # NED: keep it above the ground
    if rng.random() < tr.velocity_fraction:
        return start, sample_motion(rng, tr.velocity_std_mps, tr.tilt_max_rad, tr.rate_max_rad_s, v_max_mps,
                                    -u, tr.velocity_toward_mps)
    return start, sample_motion(rng, 0.0, tr.tilt_max_rad, tr.rate_max_rad_s, v_max_mps)
