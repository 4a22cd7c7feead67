"""Evaluation without exploration: episodes, thesis Table 1, the JSON summary.

A *policy* here is any callable ``policy(obs, env) -> action`` (c_T, c_My, c_Mx): the DDPG actor
without noise, or the classical PD baseline (which reads ``env.state`` and ``env.target``), so
both go through the same episodes and the same table.

Table 1 (thesis §4): min, max, mean and standard deviation of the final distance to the target
over all episodes, and of the completion time over the successful ones; plus the success rate
and the completion time over T_min (the point-mass time-optimal bound, agent/tmin.py) over the
successful ones. Standard deviations are sample standard deviations (n − 1); one value gives 0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agent.task import AT_REST, TaskConfig, sample_motion, sample_start

HELDOUT_STREAM = 0x5EED_E7A1   # seeds the held-out starts apart from the training starts
MOTION_STREAM = 0x0A71_0E      # seeds the motions of the "motion" scenario
# The "motion" scenario (thesis §5 future work: random initial attitude and velocity): each start
# of the sphere in motion, velocity per axis ~ N(0, (1 m/s)²) inside the speed limits, roll and
# pitch ~ U(±0.35 rad = ±20°), roll and pitch rates ~ U(±1 rad/s).
MOTION_SCENARIO = {"velocity_std_mps": 1.0, "tilt_max_rad": 0.35, "rate_max_rad_s": 1.0}


@dataclass
class EpisodeResult:
    start: tuple[float, float, float]
    final_distance_m: float
    t_s: float
    success: bool
    reason: str
    T_min_s: float
    ret: float
    steps: int
    path: list[tuple[float, float, float]] = field(default_factory=list)


def heldout_starts(task: TaskConfig, n: int, seed: int, stream: int = HELDOUT_STREAM) -> list[tuple[float, float, float]]:
    """``n`` fixed starts on the task's sphere from ``seed`` and ``stream`` — streams no training run draws from."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, stream]))
    return [tuple(float(c) for c in sample_start(rng, task.target_ned, task.radius_m, task.start_sampling))
            for _ in range(n)]


def scenario_motions(scenario: str, n: int, seed: int, v_max_mps) -> list:
    """The motion of each of ``n`` starts: all at rest for ``thesis``; drawn from ``seed`` (a
    stream of its own) with MOTION_SCENARIO for ``motion``."""
    if scenario == "thesis":
        return [AT_REST] * n
    if scenario != "motion":
        raise ValueError(f"scenario must be 'thesis' or 'motion', got {scenario!r}")
    rng = np.random.default_rng(np.random.SeedSequence([seed, MOTION_STREAM]))
    return [sample_motion(rng, v_max_mps=v_max_mps, **MOTION_SCENARIO) for _ in range(n)]


def run_episode(env, policy, start=None, motion=None) -> EpisodeResult:
    """Fly one episode to its end (terminated or truncated) from ``start`` (None: the env samples),
    in ``motion`` (an agent.task.Motion; None: at rest)."""
    options = {"start": start, "motion": motion} if start is not None else None
    obs, info = env.reset(options=options)
    ret = 0.0
    while True:
        obs, r, terminated, truncated, info = env.step(policy(obs, env))
        ret += r
        if terminated or truncated:
            break
    return episode_result(env, info, ret)


def episode_result(env, info: dict, ret: float) -> EpisodeResult:
    """The result of the episode ``env`` just ended with ``info``, its return ``ret``."""
    return EpisodeResult(tuple(float(c) for c in env.start), float(info["distance"]), float(info["t"]),
                         bool(info["success"]), str(info["reason"]), float(info.get("T_min", math.nan)), ret, int(info["steps"]),
                         list(env.path) if env.record_path else [])


def _stats(values) -> dict | None:
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {"min": None, "max": None, "mean": None, "std": None}
    return {"min": float(v.min()), "max": float(v.max()), "mean": float(v.mean()),
            "std": float(v.std(ddof=1)) if v.size > 1 else 0.0}


def elevation_deg(start, target) -> float:
    """The elevation of the target seen from ``start``, degrees (+90: straight up; NED, up is −z)."""
    d = np.asarray(target, dtype=float) - np.asarray(start, dtype=float)
    r = float(np.linalg.norm(d))
    return math.degrees(math.asin(max(-1.0, min(1.0, -d[2] / r)))) if r > 0 else 0.0


def episode_rows(results: list[EpisodeResult], task: TaskConfig) -> list[dict]:
    """One row per episode, in episode order (``agent-fly --json``'s ``per_episode``): where it
    started, how it ended, its completion time against T_min (null where T_min is not defined)."""
    rows = []
    for i, r in enumerate(results):
        t_min = r.T_min_s if math.isfinite(r.T_min_s) else None
        rows.append({"index": i, "start_ned": list(r.start), "elevation_deg": elevation_deg(r.start, task.target_ned),
                     "reason": r.reason, "success": r.success, "final_distance_m": r.final_distance_m,
                     "time_s": r.t_s, "T_min_s": t_min,
                     "time_over_tmin": r.t_s / t_min if r.success and t_min else None})
    return rows


def summarize(results: list[EpisodeResult], task: TaskConfig, scenario: str = "thesis") -> dict:
    """The evaluation summary: the keys of ``agent-fly --json`` (agent-fly adds ``policy``)."""
    ok = [r for r in results if r.success]
    ratio = [r.t_s / r.T_min_s for r in ok if r.T_min_s > 0]
    return {
        "episodes": len(results),
        "success_rate": len(ok) / len(results) if results else 0.0,
        "final_distance_m": _stats([r.final_distance_m for r in results]),
        "completion_time_s": _stats([r.t_s for r in ok]),
        "time_over_tmin": {"mean": float(np.mean(ratio)) if ratio else None,
                           "max": float(np.max(ratio)) if ratio else None},
        "scenario": {"name": scenario, "radius_m": task.radius_m, "terminal_distance_m": task.terminal_distance_m,
                     "time_limit_s": task.time_limit_s,
                     "motion": dict(MOTION_SCENARIO) if scenario == "motion" else None},
    }


def _fmt(v, digits=3) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def format_table(summary: dict, results: list[EpisodeResult] | None = None, title: str = "") -> str:
    """Thesis Table 1 layout, then success rate, outcome counts and completion time / T_min."""
    d, t = summary["final_distance_m"], summary["completion_time_s"]
    sc = summary["scenario"]
    lines = []
    if title:
        lines.append(title)
    lines.append(f"{summary['episodes']} episodes, start on a sphere of r = {sc['radius_m']:g} m "
                 + ("at rest" if not sc.get("motion") else
                    "in motion (velocity ~N(0, {velocity_std_mps:g} m/s) per axis, roll/pitch ~U(±{tilt_max_rad:g} rad), "
                    "rates ~U(±{rate_max_rad_s:g} rad/s))".format(**sc["motion"]))
                 + f", success within {sc['terminal_distance_m']:g} m, time limit {sc['time_limit_s']:g} s")
    lines.append(f"{'Aggregate function':<20}{'Target distance [m]':>22}{'Completion time [s]':>22}")
    for label, key in (("Minimum", "min"), ("Maximum", "max"), ("Average", "mean"), ("Standard deviation", "std")):
        lines.append(f"{label:<20}{_fmt(d[key]):>22}{_fmt(t[key]):>22}")
    n_ok = round(summary["success_rate"] * summary["episodes"])
    line = f"Success rate: {n_ok}/{summary['episodes']} ({100 * summary['success_rate']:.1f} %)"
    if results:
        counts: dict[str, int] = {}
        for r in results:
            counts[r.reason] = counts.get(r.reason, 0) + 1
        line += "   outcomes: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
    lines.append(line)
    tm = summary["time_over_tmin"]
    lines.append(f"Completion time / T_min (successful episodes): mean {_fmt(tm['mean'], 2)}, "
                 f"max {_fmt(tm['max'], 2)}")
    return "\n".join(lines)
