"""examples/train_sb3.py as a newcomer runs it: a subprocess against its own real ``sitl-run --lockstep``
on a free loopback port, judged by what it prints (a short step budget, a bounded wall clock)."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from sitl.launch import free_udp_port, sitl_command, wait_listening

pytestmark = pytest.mark.integration

SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "train_sb3.py"


@pytest.fixture
def vehicle_port(tmp_path):
    proc = None
    for _ in range(5):                                   # a free port can be taken before sitl-run binds it
        port = free_udp_port()
        err = tmp_path / f"sitl-{port}.err"
        with open(err, "w") as err_file:
            proc = subprocess.Popen(sitl_command() + ["--lockstep", "--no-record", "--port", str(port)],
                                    stdout=subprocess.DEVNULL, stderr=err_file)
        state = wait_listening(proc, err.read_text, 20.0)
        if state == "listening":
            break
        assert state == "port taken", f"sitl-run did not start ({state}): {err.read_text()}"
    else:
        pytest.fail("no free port for sitl-run in 5 tries")
    yield port
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


def test_train_sb3_trains_td3_for_its_budget_then_flies_the_held_out_episodes(vehicle_port, tmp_path):
    saved = tmp_path / "td3.zip"
    r = subprocess.run([sys.executable, str(SCRIPT), "--udp", str(vehicle_port), "--steps", "400",
                        "--max-seconds", "60", "--eval-episodes", "2", "--save", str(saved)],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr
    trained = re.search(r"TD3 trained (\d+) steps in ([\d.]+) s", r.stdout)
    assert trained and int(trained.group(1)) == 400, r.stdout
    episodes = re.findall(r"episode (\d): (success|timeout|diverged|crash), ([\d.]+) s, final distance ([\d.]+) m, "
                          r"T_min ([\d.]+) s", r.stdout)
    assert [e[0] for e in episodes] == ["1", "2"], r.stdout
    wins = sum(e[1] == "success" for e in episodes)
    assert f"evaluation: {wins} of 2 held-out episodes reached the target" in r.stdout
    assert saved.stat().st_size > 0
