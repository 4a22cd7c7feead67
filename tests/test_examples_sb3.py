"""examples/train_sb3.py as a newcomer runs it: a subprocess against its own real ``sitl-run --lockstep``
on a free loopback port, judged by what it prints (a short step budget, a bounded wall clock)."""
from __future__ import annotations

import re
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "train_sb3.py"


def test_train_sb3_trains_td3_for_its_budget_then_flies_the_held_out_episodes(sitl, processes, tmp_path):
    vehicle = sitl("--lockstep", "--no-record")
    saved = tmp_path / "td3.zip"
    r = processes.run(sys.executable, SCRIPT, "--udp", vehicle.port, "--steps", 400, "--max-seconds", 60,
                      "--eval-episodes", 2, "--save", saved, timeout=240)
    assert r.returncode == 0, r.stderr
    trained = re.search(r"TD3 trained (\d+) steps in ([\d.]+) s", r.stdout)
    assert trained and int(trained.group(1)) == 400, r.stdout
    episodes = re.findall(r"episode (\d): (success|timeout|diverged|crash), ([\d.]+) s, final distance ([\d.]+) m, "
                          r"T_min ([\d.]+) s", r.stdout)
    assert [e[0] for e in episodes] == ["1", "2"], r.stdout
    wins = sum(e[1] == "success" for e in episodes)
    assert f"evaluation: {wins} of 2 held-out episodes reached the target" in r.stdout
    assert saved.stat().st_size > 0
