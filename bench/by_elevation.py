"""Completion time / T_min by the elevation of the target, from `agent-fly --json` files.

    python bench/by_elevation.py A.json [B.json ...] [--bins 6]

Reads each file's ``per_episode`` rows (agent-fly writes them) and prints, per file: successes,
mean T/T_min of the successful episodes, and that mean in equal elevation bins from −90° (the
target straight below the start) to +90° (straight above) — the table docs/learning.md compares
pilots with (the same `--seed` flies the same starts for every pilot). The bands are agent-fly's
own (agent.mdp.evaluate.elevation_bands, printed beside Table 1); this puts several files side by side.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.mdp.evaluate import elevation_bands               # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("files", nargs="+", help="agent-fly --json outputs")
    ap.add_argument("--bins", type=int, default=6, help="elevation bins over [-90, 90] degrees (default 6)")
    args = ap.parse_args(argv)
    if args.bins < 1:
        ap.error(f"--bins: must be >= 1, got {args.bins}")
    width = 180.0 / args.bins
    edges = [f"{-90 + k * width:g}…{-90 + (k + 1) * width:g}" for k in range(args.bins)]
    print("| file | success | T/T_min | " + " | ".join(edges) + " |")
    print("|---|---:|---:|" + "---:|" * args.bins)
    for path in args.files:
        try:
            by = elevation_bands(json.loads(open(path).read())["per_episode"], args.bins)
        except (OSError, ValueError, KeyError, TypeError) as e:
            print(f"by_elevation: {path}: {type(e).__name__}: {e} (an agent-fly --json file with per_episode rows?)",
                  file=sys.stderr)
            return 1
        fmt = lambda v: "-" if v is None else f"{v:.2f}"      # noqa: E731
        print(f"| {path} | {by['all']['successes']}/{by['all']['episodes']} | {fmt(by['all']['time_over_tmin'])} | "
              + " | ".join(fmt(b["time_over_tmin"]) for b in by["bands"]) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
