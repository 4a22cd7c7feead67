"""The main job (`python -m agent.cli.demo`, `make fly`): the shipped pilot flies the thesis task.

``agent-fly --spawn 1``: starts `sitl-run --lockstep` on a free UDP port, recording into ``logs/``;
flies the shipped default policy (agent/policies/default.pt) for 100 episodes (the PD baseline,
announced as such, if no trained policy is shipped); prints thesis Table 1; stops the vehicle
with SIGINT so that it finishes its recording (``logs/sitl-*.mcap``, open it in Foxglove or with
``log-info``).

    python -m agent.cli.demo [--episodes N] [--seed S] [--pilot ddpg|pd] [--log-dir DIR] [--json PATH] [--plot DIR]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from agent.cli import fly


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m agent.cli.demo", description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pilot", choices=("ddpg", "pd"), help="default: the shipped policy, else the PD baseline")
    ap.add_argument("--log-dir", default="logs", help="where the vehicle records (default logs/)")
    ap.add_argument("--json", metavar="PATH")
    ap.add_argument("--plot", metavar="DIR")
    args = ap.parse_args(argv)

    pilot = args.pilot
    if pilot is None:
        pilot = "ddpg" if fly.default_policy_path().exists() else "pd"
        if pilot == "pd":
            print("demo: no trained policy is shipped yet (agent/policies/default.pt): flying the PD baseline",
                  file=sys.stderr)
    log_dir = Path(args.log_dir)
    before = set(log_dir.glob("*.mcap"))
    fly_args = ["--spawn", "1", "--spawn-log-dir", str(log_dir), "--pilot", pilot,
                "--episodes", str(args.episodes), "--seed", str(args.seed)]
    if args.json:
        fly_args += ["--json", args.json]
    if args.plot:
        fly_args += ["--plot", args.plot]
    rc = fly.main(fly_args)
    new = sorted(set(log_dir.glob("*.mcap")) - before)
    if new:
        print(f"demo: recording {new[-1]} (log-info {new[-1]}; or open it in Foxglove)")
    return rc


if __name__ == "__main__":
    sys.exit(main())
