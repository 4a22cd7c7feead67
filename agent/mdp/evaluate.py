"""Evaluation without exploration: episodes, thesis Table 1, the JSON summary.

A *policy* here is any callable ``policy(obs, env) -> action`` (c_T, c_My, c_Mx): the DDPG actor
without noise, or the classical PD baseline (which reads ``env.state`` and ``env.target``), so
both go through the same episodes and the same table.

Table 1 (thesis §4): min, max, mean and standard deviation of the final distance to the target
over all episodes, and of the completion time over the successful ones; plus the success rate
and the completion time over T_min (the point-mass time-optimal bound, agent/mdp/tmin.py) over the
successful ones. Standard deviations are sample standard deviations (n − 1); one value gives 0.

Where the time goes (:func:`elevation_bands`): T/T_min in equal bands of the target's elevation
seen from the start, and, where the fastest flight the vehicle itself flies from a start is known
(``bench/optimal_flight.py --json``: open-loop flights searched on the full dynamics and replayed on
the vehicle's code, :func:`read_optima`), the vehicle's own T_opt/T_min and the pilot's T/T_opt.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agent.mdp.task import AT_REST, TaskConfig, sample_motion, sample_start
from sitl.config import ConfigError

HELDOUT_STREAM = 0x5EED_E7A1   # seeds the held-out starts apart from the training starts
MOTION_STREAM = 0x0A71_0E      # seeds the motions of the "motion" scenario
# The "motion" scenario (thesis §5 future work: random initial attitude and velocity): each start
# of the sphere in motion, velocity per axis ~ N(0, (1 m/s)²) inside the speed limits, roll and
# pitch ~ U(±0.35 rad = ±20°), roll and pitch rates ~ U(±1 rad/s).
MOTION_SCENARIO = {"velocity_std_mps": 1.0, "tilt_max_rad": 0.35, "rate_max_rad_s": 1.0}
ELEVATION_BANDS = 6            # equal bands of the target's elevation over [−90°, 90°]: 30° each
OPTIMA_KIND = "quadsitl.optimal_flights"   # the "kind" of bench/optimal_flight.py's --json files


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
    in ``motion`` (an agent.mdp.task.Motion; None: at rest)."""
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


# -- where the time goes: by elevation, against the vehicle's own fastest flights ----------------

@dataclass(frozen=True)
class Optima:
    """The fastest known flight of the vehicle from each start at rest (s, by start NED; only
    starts with a flight found), and what they were searched under (shown beside them)."""
    T_opt_s: dict[tuple[float, float, float], float]
    note: str


def _mean(values) -> float | None:
    return float(np.mean(values)) if values else None


def _band(rows: list[dict], edges: tuple[float, float], optima: Optima | None) -> dict:
    """One band's figures over ``rows`` (per_episode rows, module docstring)."""
    ok = [r for r in rows if r["success"] and r["time_over_tmin"] is not None]
    opt = optima.T_opt_s if optima is not None else {}
    known = [(r, opt[tuple(r["start_ned"])]) for r in rows if tuple(r["start_ned"]) in opt]
    return {"elevation_deg": list(edges), "episodes": len(rows), "successes": sum(bool(r["success"]) for r in rows),
            "time_over_tmin": _mean([r["time_over_tmin"] for r in ok]),
            "optimal_known": len(known),
            "optimal_over_tmin": _mean([t / r["T_min_s"] for r, t in known if r["T_min_s"]]),
            "time_over_optimal": _mean([r["time_s"] / t for r, t in known if r["success"]])}


def elevation_bands(rows: list[dict], bins: int = ELEVATION_BANDS, optima: Optima | None = None) -> dict:
    """``agent-fly --json``'s ``by_elevation``, from its ``per_episode`` rows: the episodes in ``bins``
    equal bands of the target's elevation from −90° (straight below the start) to +90° (above),
    and all of them. Each band: episodes, successes, mean T/T_min of the successful ones; where
    ``optima`` knows the start, how many (``optimal_known``), the vehicle's own mean T_opt/T_min
    over them and the pilot's mean T/T_opt over those it flew successfully (null where none)."""
    if bins < 1:
        raise ValueError(f"bins must be >= 1, got {bins}")
    width = 180.0 / bins
    members: list[list[dict]] = [[] for _ in range(bins)]
    for r in rows:
        members[min(bins - 1, int((r["elevation_deg"] + 90.0) // width))].append(r)
    return {"bands": [_band(m, (-90 + k * width, -90 + (k + 1) * width), optima) for k, m in enumerate(members)],
            "all": _band(list(rows), (-90.0, 90.0), optima),
            "optimal": None if optima is None else optima.note}


def format_bands(by_elevation: dict) -> str:
    """The printed form of :func:`elevation_bands`: a column per band and one for all episodes."""
    cols = by_elevation["bands"] + [by_elevation["all"]]
    heads = [f"{b['elevation_deg'][0]:g}…{b['elevation_deg'][1]:g}" for b in by_elevation["bands"]] + ["all"]
    width = max(9, *(len(h) + 2 for h in heads))

    def line(label: str, values) -> str:
        return f"{label:<26}" + "".join(f"{v:>{width}}" for v in values)
    lines = ["By elevation of the target seen from the start (deg; −90: straight below, +90: straight above):",
             line("", heads),
             line("successes / episodes", [f"{b['successes']}/{b['episodes']}" for b in cols]),
             line("T / T_min (successful)", [_fmt(b["time_over_tmin"], 2) for b in cols])]
    if by_elevation.get("optimal") is not None:
        lines += [line("starts with T_opt known", [str(b["optimal_known"]) for b in cols]),
                  line("  T_opt / T_min (vehicle)", [_fmt(b["optimal_over_tmin"], 2) for b in cols]),
                  line("  T / T_opt (successful)", [_fmt(b["time_over_optimal"], 2) for b in cols]),
                  f"T_opt: {by_elevation['optimal']}"]
    return "\n".join(lines)


def optima_json(task: TaskConfig, starts, T_min_s, T_opt_s, *, moment_scale: float, action_repeat: int,
                control_period_s: float, command: str) -> dict:
    """What ``bench/optimal_flight.py --json`` writes: the task it searched for, under which
    decisions, and per start its T_min and the replayed flight's time (null: none found)."""
    fin = lambda v: float(v) if math.isfinite(v) else None       # noqa: E731
    return {"kind": OPTIMA_KIND, "command": command, "target_ned": list(task.target_ned),
            "terminal_distance_m": task.terminal_distance_m, "moment_scale": moment_scale,
            "action_repeat": action_repeat, "control_period_s": control_period_s,
            "starts": [{"start_ned": [float(c) for c in st], "T_min_s": fin(tm), "T_opt_s": fin(to)}
                       for st, tm, to in zip(starts, T_min_s, T_opt_s)]}


def read_optima(paths, task: TaskConfig, scenario: str = "thesis") -> Optima:
    """The fastest known flights from ``bench/optimal_flight.py --json`` files (of several, the
    fastest per start); ConfigError unless each searched for this task's target and terminal
    distance, or when the flights start in motion (the optima are from rest)."""
    if scenario != "thesis":
        raise ConfigError(f"--optimal: the fastest known flights start at rest; scenario {scenario!r} does not")
    best: dict[tuple[float, float, float], float] = {}
    searched = set()
    for path in paths:
        try:
            data = json.loads(Path(path).read_text())
            if data.get("kind") != OPTIMA_KIND:
                raise ValueError(f"not a bench/optimal_flight.py --json file (kind {data.get('kind')!r})")
            if (list(data["target_ned"]) != list(task.target_ned)
                    or data["terminal_distance_m"] != task.terminal_distance_m):
                raise ValueError(f"searched for target {data['target_ned']} within {data['terminal_distance_m']} m, "
                                 f"this evaluation flies to {list(task.target_ned)} within {task.terminal_distance_m} m")
            for row in data["starts"]:
                if row["T_opt_s"] is not None:
                    key = tuple(float(c) for c in row["start_ned"])
                    best[key] = min(best.get(key, math.inf), float(row["T_opt_s"]))
            searched.add(f"moment scale {data['moment_scale']:g}, a decision every {data['action_repeat']} "
                         f"x {1000 * data['control_period_s']:g} ms")
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
            raise ConfigError(f"--optimal {path}: {type(e).__name__}: {e}") from None
    note = (f"the fastest open-loop flight found on the full dynamics (bench/optimal_flight.py, "
            f"{'; '.join(sorted(searched))}), replayed on the vehicle's code; {len(best)} starts known")
    return Optima(best, note)
