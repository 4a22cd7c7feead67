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

from gcs_tools.curves import draw_learning_curves  # the figure is the ground tools' (log-plot draws it too)

EPISODE_FIELDS = ["episode", "step", "return", "final_distance_m", "t_s", "reason", "success", "T_min_s"]
EVAL_FIELDS = ["episode", "step", "wall_s", "success_rate", "mean_return", "mean_final_distance_m",
               "mean_completion_time_s", "mean_time_over_tmin"]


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


def plot_curves(episodes_csv: Path, evals_csv: Path | None, png: Path) -> Path:
    """Learning curves of a run folder's ``episodes.csv`` (+ ``evals.csv``) into ``png``."""
    def num(v):
        return math.nan if v in (None, "") else float(v)
    episodes = [{"episode": int(r["episode"]), "return": num(r["return"]),
                 "final_distance_m": num(r["final_distance_m"])} for r in _read(Path(episodes_csv))]
    evals = [{"episode": int(r["episode"]), "success_rate": num(r["success_rate"])}
             for r in (_read(Path(evals_csv)) if evals_csv else [])]
    return draw_learning_curves(episodes, evals, Path(png))
