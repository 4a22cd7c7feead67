"""Training curves: one CSV row per training episode, and the thesis's Figs 8–9 as a PNG.

``episodes.csv`` is appended as training goes (so a killed run keeps its history);
``curves.png`` shows the moving average of the final score (episode return, Fig 8) and of the
final distance to the target (Fig 9) against the episode number, plus the held-out evaluation
success rate when there is one (``evals.csv``).
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

EPISODE_FIELDS = ["episode", "step", "return", "final_distance_m", "t_s", "reason", "success", "T_min_s"]
EVAL_FIELDS = ["episode", "step", "wall_s", "success_rate", "mean_return", "mean_final_distance_m",
               "mean_completion_time_s", "mean_time_over_tmin"]
MOVING_AVERAGE = 100   # episodes, as in the thesis (§4: "100-episode moving average")


class CurveWriter:
    """Appends rows to ``episodes.csv``/``evals.csv`` under ``out_dir``; ``keep_until`` trims a resumed run."""

    def __init__(self, out_dir: str | Path, keep_until_episode: int | None = None):
        self.out_dir = Path(out_dir)
        self.episodes_path = self.out_dir / "episodes.csv"
        self.evals_path = self.out_dir / "evals.csv"
        for path, fields in ((self.episodes_path, EPISODE_FIELDS), (self.evals_path, EVAL_FIELDS)):
            rows = _read(path) if keep_until_episode is not None else []
            # a run killed after its last checkpoint logged episodes the resumed run will fly again
            rows = [r for r in rows if int(r["episode"]) <= (keep_until_episode or 0)]
            with open(path, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=fields)
                w.writeheader()
                w.writerows(rows)
        self._episodes = open(self.episodes_path, "a", newline="")
        self._evals = open(self.evals_path, "a", newline="")

    def episode(self, record: dict) -> None:
        csv.DictWriter(self._episodes, fieldnames=EPISODE_FIELDS, extrasaction="ignore").writerow(record)
        self._episodes.flush()

    def evaluation(self, record: dict) -> None:
        csv.DictWriter(self._evals, fieldnames=EVAL_FIELDS, extrasaction="ignore").writerow(record)
        self._evals.flush()

    def plot(self) -> Path:
        return plot_curves(self.episodes_path, self.evals_path, self.out_dir / "curves.png")

    def close(self) -> None:
        self._episodes.close()
        self._evals.close()


def _read(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def moving_average(values: np.ndarray, window: int = MOVING_AVERAGE) -> np.ndarray:
    """Trailing mean over up to ``window`` values (shorter at the start, so the curve starts at episode 1)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return values
    c = np.cumsum(np.insert(values, 0, 0.0))
    n = np.minimum(np.arange(1, values.size + 1), window)
    return (c[1:] - c[np.arange(1, values.size + 1) - n]) / n


def plot_curves(episodes_csv: Path, evals_csv: Path | None, png: Path) -> Path:
    """Learning curves of a run folder's ``episodes.csv`` (+ ``evals.csv``) into ``png``."""
    def num(v):
        return math.nan if v in (None, "") else float(v)
    episodes = [{"episode": int(r["episode"]), "return": num(r["return"]),
                 "final_distance_m": num(r["final_distance_m"])} for r in _read(Path(episodes_csv))]
    evals = [{"episode": int(r["episode"]), "success_rate": num(r["success_rate"])}
             for r in (_read(Path(evals_csv)) if evals_csv else [])]
    return draw_learning_curves(episodes, evals, Path(png))


def draw_learning_curves(episodes: list[dict], evals: list[dict], png: Path) -> Path:
    """Thesis Figs 8–9: per training episode the final score and final distance (faint) with their
    moving averages, and the held-out success rate of the evaluations; written atomically.

    ``episodes``: dicts with ``episode``, ``return``, ``final_distance_m`` (None = missing);
    ``evals``: dicts with ``episode``, ``success_rate``. Shared by agent-train and log-plot.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def column(key):
        return np.array([math.nan if e.get(key) is None else e[key] for e in episodes], dtype=float)
    ep, ret, dist = column("episode"), column("return"), column("final_distance_m")
    n_axes = 3 if evals else 2
    fig, axes = plt.subplots(n_axes, 1, figsize=(8, 2.7 * n_axes), sharex=True)
    axes[0].plot(ep, ret, color="tab:blue", alpha=0.15, lw=0.6)
    axes[0].plot(ep, moving_average(ret), color="tab:blue")
    axes[0].set_ylabel(f"final score\n({MOVING_AVERAGE}-ep. mean)")
    axes[0].set_title("Training (cf. thesis Figs 8-9)")
    axes[1].plot(ep, dist, color="tab:red", alpha=0.15, lw=0.6)
    axes[1].plot(ep, moving_average(dist), color="tab:red")
    axes[1].set_ylabel(f"final distance [m]\n({MOVING_AVERAGE}-ep. mean)")
    if dist.size and np.nanmin(dist) > 0:
        axes[1].set_yscale("log")
    if evals:
        axes[2].plot([e["episode"] for e in evals], [100 * (e.get("success_rate") or 0.0) for e in evals],
                     "o-", color="tab:green")
        axes[2].set_ylabel("held-out\nsuccess [%]")
        axes[2].set_ylim(-5, 105)
    axes[-1].set_xlabel("training episode")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = png.with_name(png.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(png)
    return png
