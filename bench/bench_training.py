"""`agent-train`'s env steps/s, learning included: this tree against an older commit, side by side.

    python bench/bench_training.py [--old HEAD~1] [--vehicles 16 64] [--steps 50000] [--repeats 2]
                                   [--config FILE ...]

Each row is a whole ``agent-train --spawn N --steps S --eval-every 0`` (the defaults, or each
``--config`` file), run from this tree and from a git worktree of ``--old`` (made for the run,
removed after), the two alternating so that both see the same load. The rate is the one
agent-train prints (env steps over the wall clock of its training loop: spawn, connect and
imports left out). Prints the CPU model, the median of the repeats (min-max) per
row and the ratio this tree / old. ``--old ''`` runs this tree only (e.g. to compare configs).
"""
from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from machine import cpu_model   # bench/machine.py

ROOT = Path(__file__).resolve().parents[1]
RATE = re.compile(r"in (\d+) s of wall clock \((\d+) steps/s\)")


def train_rate(root: Path, n: int, steps: int, config: str | None, out: Path) -> float:
    """The env steps/s ``agent-train`` of the tree at ``root`` reports for one run."""
    cmd = [sys.executable, "-m", "agent.cli.train", "--spawn", str(n), "--steps", str(steps), "--eval-every", "0",
           "--seed", "5", "--out", str(out), "--spawn-log-dir", str(out / "logs"), "--no-save-replay"]
    if config:
        cmd += ["--config", str(Path(config).resolve())]
    env = {**os.environ, "PYTHONPATH": str(root)}
    done = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True, timeout=3600)
    m = RATE.search(done.stderr + done.stdout)
    if done.returncode != 0 or m is None:
        raise SystemExit(f"{' '.join(cmd)} (in {root}) failed:\n{done.stderr[-2000:]}")
    return float(m.group(2))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--old", default="HEAD", help="commit to compare with ('' : none; default HEAD, the last commit)")
    ap.add_argument("--vehicles", type=int, nargs="+", default=[16, 64])
    ap.add_argument("--steps", type=int, default=50_000)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--config", nargs="+", default=[None], help="agent-train --config files (default: the defaults)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-training-") as tmp:
        tmp = Path(tmp)
        trees = {"this tree": ROOT}
        if args.old:
            old = tmp / "old"
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(old), args.old],
                           check=True, capture_output=True)
            trees[f"old ({args.old})"] = old
        try:
            rates: dict[tuple, list] = {}
            for _ in range(args.repeats):
                for n in args.vehicles:
                    for config in args.config:
                        for name, root in trees.items():
                            out = tmp / f"run-{len(rates)}-{n}"
                            rates.setdefault((n, config, name), []).append(
                                train_rate(root, n, args.steps, config, out))
        finally:
            if args.old:
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], capture_output=True)
    load = os.getloadavg()[0]
    print(f"CPU: {cpu_model()}, {os.cpu_count()} cores; load average after {load:.1f}; "
          f"agent-train --spawn N --steps {args.steps} --eval-every 0, {args.repeats} interleaved runs each")
    print(f"{'N':>4}  {'config':<28} {'tree':<22} {'env steps/s (min-max)':>24} {'vs old':>8}")
    for n in args.vehicles:
        for config in args.config:
            base = None
            for name in reversed(list(trees)):
                r = rates[(n, config, name)]
                med = statistics.median(r)
                base = med if name != "this tree" else base
                ratio = f"{med / base:.2f}x" if name == "this tree" and base else ""
                label = Path(config).name if config else "(defaults)"
                print(f"{n:>4}  {label:<28} {name:<22} {med:>10.0f} ({min(r):.0f}-{max(r):.0f}){'':>4} {ratio:>8}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
