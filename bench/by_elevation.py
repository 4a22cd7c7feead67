"""Completion time / T_min by the elevation of the target, from `agent-fly --json` files.

    python bench/by_elevation.py A.json [B.json ...] [--bins 6]

Reads each file's ``per_episode`` rows (agent-fly writes them) and prints, per file: successes,
mean T/T_min of the successful episodes, and that mean in equal elevation bins from −90° (the
target straight below the start) to +90° (straight above) — the table docs/learning.md compares
pilots with (the same `--seed` flies the same starts for every pilot).
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def breakdown(summary: dict, bins: int) -> tuple[int, int, float | None, list[float | None]]:
    """(successes, episodes, mean T/T_min, the mean in each elevation bin) of one summary."""
    rows = summary["per_episode"]
    ok = [r for r in rows if r["success"] and r["time_over_tmin"] is not None]
    by_bin: list[list[float]] = [[] for _ in range(bins)]
    for r in ok:
        k = min(bins - 1, int((r["elevation_deg"] + 90.0) // (180.0 / bins)))
        by_bin[k].append(r["time_over_tmin"])
    mean = float(np.mean([r["time_over_tmin"] for r in ok])) if ok else None
    return (sum(r["success"] for r in rows), len(rows), mean,
            [float(np.mean(v)) if v else None for v in by_bin])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("files", nargs="+", help="agent-fly --json outputs")
    ap.add_argument("--bins", type=int, default=6, help="elevation bins over [-90, 90] degrees (default 6)")
    args = ap.parse_args(argv)
    width = 180.0 / args.bins
    edges = [f"{-90 + k * width:g}…{-90 + (k + 1) * width:g}" for k in range(args.bins)]
    print("| file | success | T/T_min | " + " | ".join(edges) + " |")
    print("|---|---:|---:|" + "---:|" * args.bins)
    for path in args.files:
        try:
            summary = json.loads(open(path).read())
            ok, n, mean, cols = breakdown(summary, args.bins)
        except (OSError, ValueError, KeyError) as e:
            print(f"by_elevation: {path}: {type(e).__name__}: {e} (an agent-fly --json file with per_episode rows?)",
                  file=sys.stderr)
            return 1
        fmt = lambda v: "-" if v is None else f"{v:.2f}"      # noqa: E731
        print(f"| {path} | {ok}/{n} | {fmt(mean)} | " + " | ".join(fmt(v) for v in cols) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
