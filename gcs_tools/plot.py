"""log-plot: PNG figures of a recording (matplotlib, no display needed).

    log-plot logs/sitl-20250101-120000-i0.mcap                   # every flight, into ./plots
    log-plot logs/sitl-20250101-120000-i0.mcap --flight 3 --out figs/
    log-plot runs/train-20250101-120000.mcap --out figs/         # learning curves

Per flight (``<recording>-flight<N>-*.png``):

* ``trajectory``: the 3-D path from the start (green) to the target (red star) with the
  terminal sphere, axes north/east/altitude in metres (as thesis Figs 10-12);
* ``timeseries``: position (NED) and distance to the target, velocity (NED), attitude θ φ ψ
  (deg), applied coefficients c_T, c_My, c_Mx against sim time.

For a training log (``<log>-learning.png``): the 100-episode moving averages of the final score
(episode return, thesis Fig 8) and of the final distance to the target (Fig 9) against the
episode, and the evaluation success rate when the log has evaluations.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gcs_tools.curves import draw_learning_curves  # noqa: E402
from gcs_tools.recording import FlightWindow, Recording, file_stem  # noqa: E402
from sitl.recorder.reader import LogFileError  # noqa: E402

DPI = 110


def _columns(rows: list[dict], names: list[str]) -> dict[str, np.ndarray]:
    """Columns of state rows as float arrays (null, i.e. not finite, as NaN)."""
    return {n: np.array([math.nan if r.get(n) is None else float(r[n]) for r in rows]) for n in names}


def _terminal_radius(rec: Recording) -> float | None:
    """The task's terminal distance if the recording's config has it (sim target radius), else None."""
    for section in ("sim", "task"):
        text = rec.log.metadata.get("config", {}).get(section)
        if not text:
            continue
        try:
            cfg = json.loads(text)
        except ValueError:
            continue
        for key in ("target_radius_m", "terminal_distance_m"):
            if isinstance(cfg, dict) and isinstance(cfg.get(key), (int, float)):
                return float(cfg[key])
    return None


def plot_trajectory(rows: list[dict], flight: FlightWindow, path: Path, radius: float | None) -> Path:
    """3-D trajectory north/east/altitude with start and target (thesis Figs 10-12)."""
    c = _columns(rows, ["x", "y", "z"])
    n, e, alt = c["x"], c["y"], -c["z"]
    sx, sy, sz = flight.flight.start_ned
    tx, ty, tz = flight.target_ned
    fig = plt.figure(figsize=(7.5, 6.5))
    ax = fig.add_subplot(projection="3d")
    ax.plot(n, e, alt, color="tab:blue", lw=1.6, label="trajectory")
    ax.scatter([sx], [sy], [-sz], color="tab:green", s=50, label="start", depthshade=False)
    ax.scatter([tx], [ty], [-tz], color="tab:red", marker="*", s=160, label="target", depthshade=False)
    if len(n):
        ax.scatter([n[-1]], [e[-1]], [alt[-1]], color="tab:blue", marker="x", s=50, label="end", depthshade=False)
    if radius:
        u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, np.pi, 12))
        ax.plot_wireframe(tx + radius * np.cos(u) * np.sin(v), ty + radius * np.sin(u) * np.sin(v),
                          -tz + radius * np.cos(v), color="tab:red", lw=0.3, alpha=0.5)
    # equal scale on all axes, so the path's shape is true
    pts = np.array([[*p] for p in zip(n, e, alt)] + [[sx, sy, -sz], [tx, ty, -tz]])
    pts = pts[np.isfinite(pts).all(axis=1)]
    mid, half = (pts.max(0) + pts.min(0)) / 2, max(float((pts.max(0) - pts.min(0)).max()) / 2, 1.0)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(max(0.0, mid[2] - half), max(0.0, mid[2] - half) + 2 * half)
    ax.set_xlabel("north x [m]")
    ax.set_ylabel("east y [m]")
    ax.set_zlabel("altitude -z [m]")
    final = flight.flight.final_distance_m
    ax.set_title(f"Flight {flight.number}: {flight.outcome}"
                 + (f", final distance {final:.2f} m" if isinstance(final, (int, float)) else ""))
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_timeseries(rows: list[dict], flight: FlightWindow, path: Path) -> Path:
    """Position, velocity, attitude and coefficients against sim time (s since the flight start)."""
    names = ["t_s", "x", "y", "z", "x_dot", "y_dot", "z_dot", "theta", "phi", "psi", "c_T", "c_My", "c_Mx",
             "distance_to_target_m"]
    c = _columns(rows, names)
    t = c["t_s"] - flight.flight.start_t_s
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    panels = [
        (axes[0], [("x", "x north"), ("y", "y east"), ("z", "z down")], "position NED [m]", 1.0),
        (axes[1], [("x_dot", "ẋ north"), ("y_dot", "ẏ east"), ("z_dot", "ż down")], "velocity NED [m/s]", 1.0),
        (axes[2], [("theta", "θ pitch"), ("phi", "φ roll"), ("psi", "ψ yaw")], "attitude [deg]", 180 / math.pi),
        (axes[3], [("c_T", "c_T thrust"), ("c_My", "c_My pitch"), ("c_Mx", "c_Mx roll")], "coefficient", 1.0),
    ]
    for ax, series, ylabel, scale in panels:
        for key, label in series:
            ax.plot(t, c[key] * scale, label=label, lw=1.2)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    if np.isfinite(c["distance_to_target_m"]).any():
        axes[0].plot(t, c["distance_to_target_m"], "k--", lw=1.0, label="distance to target")
    axes[3].set_ylim(-1.1, 1.1)
    for ax in axes:
        ax.legend(loc="upper right", fontsize=8, ncol=4)
    axes[-1].set_xlabel("sim time since the flight start [s]")
    axes[0].set_title(f"Flight {flight.number}: {flight.outcome}")
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_learning(rec: Recording, path: Path) -> Path:
    """Moving averages of final score (thesis Fig 8) and final distance (Fig 9) per training episode."""
    eps = [m.value for m in rec.messages(["/train/episode"])]
    evals = [m.value for m in rec.messages(["/train/eval"])]
    if not eps:
        raise ValueError(f"{rec.path.name}: no training episodes recorded")
    return draw_learning_curves(eps, evals, Path(path))


def plot_recording(rec: Recording, out_dir: Path, flights: list[int] | None = None) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = file_stem(rec.path)
    if rec.kind == "training":
        return [plot_learning(rec, out_dir / f"{stem}-learning.png")]
    if rec.kind != "flight":
        raise ValueError(f"{rec.path.name}: neither a flight recording nor a training log")
    chosen = [rec.flight(n) for n in flights] if flights else rec.flights
    if not chosen:
        raise ValueError(f"{rec.path.name}: no flights recorded")
    radius = _terminal_radius(rec)
    done = []
    for f in chosen:
        rows = list(rec.states(f))
        if not rows:
            continue
        done.append(plot_trajectory(rows, f, out_dir / f"{stem}-flight{f.number}-trajectory.png", radius))
        done.append(plot_timeseries(rows, f, out_dir / f"{stem}-flight{f.number}-timeseries.png"))
    return done


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="log-plot", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recording", help="a flight recording or a training log (.mcap or .mcap.part)")
    ap.add_argument("--flight", type=int, action="append", metavar="N", help="plot only flight N (repeatable)")
    ap.add_argument("--out", default="plots", metavar="DIR", help="directory for the PNGs (default ./plots)")
    args = ap.parse_args(argv)
    try:
        rec = Recording(args.recording)
        paths = plot_recording(rec, Path(args.out), args.flight)
    except (OSError, LogFileError, ValueError) as e:
        print(f"log-plot: {e}", file=sys.stderr)
        return 2
    except KeyError as e:
        print(f"log-plot: {e.args[0]}", file=sys.stderr)
        return 2
    if rec.truncated:
        print(f"log-plot: {rec.path.name} is truncated; plotted what survived", file=sys.stderr)
    for p in paths:
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
