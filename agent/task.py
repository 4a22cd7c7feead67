"""The thesis task: start on a sphere around the target (eq 3.1), terminal rules (§3.1).

Frames and units: NED world (z = 0 is the ground at home, z < 0 is up), metres, seconds,
degrees for the advance angle (as the thesis states it, §3.3.3).

Everything here is pure (numpy in, numbers out): the gymnasium env over the MAVLink link calls
:func:`sample_start` at reset, and :func:`advance_angle_deg` and :func:`terminal` after every
control step. The reward models live in agent/rewards.py, the observation in agent/observation.py.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from sitl import config
from sitl.config import require

REWARD_MODELS = ("model1", "model2", "model3", "progress")
REASONS = ("success", "timeout", "diverged", "crash")


@dataclass(frozen=True)
class TaskConfig:
    """The ``task:`` section of agent/configs/task.yaml (every key is explained there)."""
    radius_m: float = 10.0
    terminal_distance_m: float = 0.5
    time_limit_s: float = 30.0
    target_ned: tuple[float, float, float] = (0.0, 0.0, -30.0)
    start_sampling: Literal["thesis", "uniform"] = "thesis"
    divergence_after_steps: int = 50
    divergence_angle_deg: float = 90.0
    # reward (agent/rewards.py)
    reward_model: Literal["model1", "model2", "model3", "progress"] = "model1"
    model1_step_edges_deg: tuple[float, ...] = (90.0,)
    model1_step_values: tuple[float, ...] = (1.0, -1.0)
    success_reward_constant: float = 500.0
    failure_reward_constant: float = 10.0
    progress_gain: float = 10.0
    time_penalty_per_s: float = 1.0
    success_bonus: float = 10.0
    failure_penalty: float = 10.0
    smoothness_gain: float = 0.0
    # observation (agent/observation.py)
    obs_normalization: Literal["scale01", "scale11", "running"] = "scale11"
    obs_attitude: Literal["sincos", "euler"] = "sincos"
    obs_prev_action: bool = False
    obs_pos_bound_m: float = 15.0
    obs_vel_bound_mps: float = 12.0
    obs_rate_bound_rad_s: float = 10.0
    obs_running_clip: float = 10.0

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
                    "time_penalty_per_s", "success_bonus", "failure_penalty", "smoothness_gain"):
            require(getattr(self, key) >= 0, f"{where}.{key}", f"must be >= 0, got {getattr(self, key)}")
        for key in ("obs_pos_bound_m", "obs_vel_bound_mps", "obs_rate_bound_rad_s", "obs_running_clip"):
            require(getattr(self, key) > 0, f"{where}.{key}", f"must be > 0, got {getattr(self, key)}")


def load_task_config(user: dict | None = None, overrides: dict | None = None) -> TaskConfig:
    """Shipped task.yaml, then the user file's ``task:`` section, then ``overrides``."""
    return config.load(TaskConfig, "task", "agent", "task.yaml", user, overrides)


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


def advance_angle_deg(vel_ned, pos_ned, target_ned) -> float:
    """Angle between the velocity and the vector from the vehicle to the target, degrees in [0, 180].

    At zero velocity (below 1e-9 m/s) the direction of flight is undefined; we return 90°:
    neither toward nor away, the zero of reward models 2 and 3, and not "diverged" (> 90°).
    At the target itself (distance below 1e-9 m) we return 0° (any motion starts there).
    """
    v = np.asarray(vel_ned, dtype=float)
    d = np.asarray(target_ned, dtype=float) - np.asarray(pos_ned, dtype=float)
    speed, dist = float(np.linalg.norm(v)), float(np.linalg.norm(d))
    if dist < 1e-9:
        return 0.0
    if speed < 1e-9:
        return 90.0
    cos_angle = float(np.dot(v, d)) / (speed * dist)
    return math.degrees(math.acos(min(1.0, max(-1.0, cos_angle))))


def terminal(step: int, t_s: float, distance_m: float, advance_angle_deg: float,
             crashed: bool, cfg: TaskConfig) -> tuple[bool, bool, str | None]:
    """Terminal rules of thesis §3.1 after a control step: ``(terminated, truncated, reason)``.

    ``step``: control steps taken in this episode (1 after the first); ``t_s``: episode time.
    In priority order: ``crash`` (ground contact too fast, reported by the vehicle; terminated,
    failure), ``success`` (distance <= terminal distance; terminated), ``diverged`` (from step
    ``divergence_after_steps`` on, advance angle > ``divergence_angle_deg``; terminated, failure),
    ``timeout`` (t_s >= time limit; *truncated*: the state is not terminal, so the learner must
    keep bootstrapping from it). Otherwise ``(False, False, None)``.
    """
    if crashed:
        return True, False, "crash"
    if distance_m <= cfg.terminal_distance_m:
        return True, False, "success"
    if step >= cfg.divergence_after_steps and advance_angle_deg > cfg.divergence_angle_deg:
        return True, False, "diverged"
    if t_s >= cfg.time_limit_s - 1e-9:   # float-accumulated episode time: 1500 x 0.02 s may be 29.999...
        return False, True, "timeout"
    return False, False, None
