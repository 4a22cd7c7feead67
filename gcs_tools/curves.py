"""The training-curve figure (thesis Figs 8–9), drawn for agent-train's ``curves.png`` and for
``log-plot`` of a training log: plotting only, no learning code."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

MOVING_AVERAGE = 100   # episodes, as in the thesis (§4: "100-episode moving average")


def moving_average(values: np.ndarray, window: int = MOVING_AVERAGE) -> np.ndarray:
    """Trailing mean over up to ``window`` values (shorter at the start, so the curve starts at episode 1)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return values
    c = np.cumsum(np.insert(values, 0, 0.0))
    n = np.minimum(np.arange(1, values.size + 1), window)
    return (c[1:] - c[np.arange(1, values.size + 1) - n]) / n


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
