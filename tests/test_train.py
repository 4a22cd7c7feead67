"""agent-train over a real `sitl-run --lockstep`: learning, checkpoints, resume after kill -9, errors.

One short real training run (module fixture, ~2 k steps, tiny networks) feeds several tests.
"""
from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time

import numpy as np
import orjson
import pytest

from agent.cli import train
from agent.learner import checkpoint
from agent.learner.ddpg import DDPG
from agent.learner.make import from_checkpoint
from conftest import td_error
from sitl.recorder.reader import LogFile

TINY = ("task:\n  reward_model: progress\n"
        "agent:\n  actor_hidden: [32, 32]\n  critic_hidden: [32, 32]\n  warmup_steps: 300\n"
        "  batch_size: 64\n  update_every: 1\n")


@pytest.fixture(scope="module")
def vehicle(sitl_module):
    return sitl_module("--lockstep", "--no-record")


@pytest.fixture(scope="module")
def trained(vehicle, tmp_path_factory, processes_module):
    """A 2,000-step run (3 PD demonstration episodes first) with evaluations: folder, config, result."""
    d = tmp_path_factory.mktemp("train")
    cfg = d / "tiny.yaml"
    cfg.write_text(TINY)
    out = d / "run"
    r = processes_module.module("agent.cli.train", "--udp", vehicle.port, "--config", cfg, "--steps", 2000, "--seed", 7,
                                "--out", out, "--eval-every", 500, "--eval-episodes", 2, "--demo-episodes", 3)
    assert r.returncode == 0, r.stderr
    return out, cfg, r


def test_training_writes_checkpoints_curves_and_log(trained):
    out, _, r = trained
    for name in ("last.pt", "best.pt", "episodes.csv", "evals.csv", "curves.png"):
        assert (out / name).exists(), name
    agent, extra = from_checkpoint(out / "last.pt")
    assert agent.env_steps >= 2000 and agent.updates > 1000 and extra["kind"] == train.POLICY_KIND
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    assert [int(x["episode"]) for x in rows] == list(range(1, len(rows) + 1))
    assert 2000 <= agent.env_steps and int(rows[-1]["step"]) <= agent.env_steps
    assert extra["progress"]["episodes"] == len(rows)
    evals = list(csv.DictReader(open(out / "evals.csv")))
    assert len(evals) == agent.env_steps // 500                        # one per 500 env steps passed
    assert extra["policy"] == {"algorithm": "td3", "preset": "td3", "env_steps": agent.env_steps,
                               "demonstrations": 3, "observation": extra["policy"]["observation"]}
    assert extra["policy"]["observation"]["dim"] == agent.obs_dim == 24
    mcaps = list(out.glob("train-*.mcap"))
    assert len(mcaps) == 1 and not list(out.glob("*.part"))
    log = LogFile(mcaps[0])
    assert log.indexed and not log.truncated and "config" in log.metadata
    counts = log.message_counts
    assert counts["/train/episode"] == len(rows) and counts["/train/eval"] == len(evals)
    assert counts["/train/loss"] > 0
    first = next(log.messages("/train/episode")).value
    assert first["episode"] == 1 and first["reason"] in ("success", "timeout", "diverged", "crash", "tilted", "lost")
    assert orjson.loads(log.metadata["config"]["policy"])["demonstrations"] == 3
    assert "steps/s" in r.stderr
    assert "replay seeded with 3 PD-baseline episodes" in r.stderr       # not counted as training episodes


def test_training_reduces_the_critic_loss(trained):
    """On the same fixed rows of the collected data, the critic's TD error against its own target
    networks fell: the untrained agent (same seed = the very same initial weights) against its own
    targets before, the checkpointed agent against its own after."""
    out, cfg, _ = trained
    agent, _ = from_checkpoint(out / "last.pt")
    initial = DDPG(agent.obs_dim, agent.act_dim, agent.cfg, seed=7)
    batch = agent.replay.sample(min(len(agent.replay), 2000), np.random.default_rng(0))
    assert len(agent.replay) == agent.env_steps           # the replay buffer was checkpointed too
    before, after = td_error(initial, batch), td_error(agent, batch)
    assert after < 0.2 * before, (before, after)


def test_agent_fly_flies_the_checkpoint_with_the_exact_json_schema(trained, vehicle, tmp_path, run_fly):
    out, _, _ = trained
    js = tmp_path / "fly.json"
    r = run_fly("--udp", vehicle.port, "--policy", out / "best.pt", "--episodes", 3, "--json", js)
    assert r.returncode == 0, r.stderr
    assert "Aggregate function" in r.stdout and "Standard deviation" in r.stdout
    s = json.loads(js.read_text())
    assert set(s) == {"episodes", "success_rate", "final_distance_m", "completion_time_s", "time_over_tmin", "scenario",
                      "policy", "per_episode", "by_elevation"}
    assert [row["index"] for row in s["per_episode"]] == [0, 1, 2]
    assert set(s["final_distance_m"]) == set(s["completion_time_s"]) == {"min", "max", "mean", "std"}
    assert set(s["time_over_tmin"]) == {"mean", "max"}
    assert s["scenario"] == {"name": "thesis", "radius_m": 10.0, "terminal_distance_m": 0.5, "time_limit_s": 30.0,
                             "motion": None}
    # what flew: the trainer's facts, stored in the checkpoint (3 PD demonstration episodes went in)
    assert s["policy"]["algorithm"] == "td3" and s["policy"]["demonstrations"] == 3
    assert s["policy"]["preset"] == "td3" and s["policy"]["env_steps"] > 0
    assert set(s["policy"]) == {"algorithm", "preset", "env_steps", "demonstrations", "observation"}
    assert s["episodes"] == 3 and 0.0 <= s["success_rate"] <= 1.0
    assert s["final_distance_m"]["min"] <= s["final_distance_m"]["mean"] <= s["final_distance_m"]["max"]


def test_resume_after_kill_9_continues_the_counters(vehicle, tmp_path, processes):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    out = tmp_path / "run"
    proc = processes.start(sys.executable, "-m", "agent.cli.train", "--udp", vehicle.port, "--config", cfg,
                           "--steps", 100000, "--out", out, "--eval-every", 0, "--checkpoint-every", 0.5,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if (out / "last.pt").exists() and checkpoint.read(out / "last.pt")["env_steps"] >= 800:
            break
        time.sleep(0.3)
    time.sleep(0.7)
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    killed = checkpoint.read(out / "last.pt")
    steps0, episodes0 = killed["env_steps"], killed["extra"]["progress"]["episodes"]
    assert steps0 >= 800 and list(out.glob("*.mcap.part"))          # the killed run's log stayed a .part
    r = processes.module("agent.cli.train", "--udp", vehicle.port, "--out", out, "--resume", "--steps", steps0 + 500)
    assert r.returncode == 0, r.stderr
    assert f"resumed from {out / 'last.pt'} at step {steps0}, episode {episodes0}" in r.stderr
    resumed, extra = from_checkpoint(out / "last.pt")
    assert resumed.env_steps >= steps0 + 500 and resumed.updates > killed["updates"]
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    assert [int(x["episode"]) for x in rows] == list(range(1, extra["progress"]["episodes"] + 1))
    assert int(rows[episodes0]["step"]) > steps0                    # the first episode after the resume


def test_sigterm_mid_run_still_flies_the_final_evaluation_and_finishes_the_log(vehicle, tmp_path, processes):
    """SIGTERM lands while a decision's steps are in flight (where a training run spends its time):
    their replies are waited out, last.pt written, best.pt flown on the final starts, the log finished."""
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    out = tmp_path / "run"
    proc = processes.start(sys.executable, "-m", "agent.cli.train", "--udp", vehicle.port, "--config", cfg,
                           "--steps", 100000, "--out", out, "--eval-every", 0, "--final-episodes", 2,
                           "--checkpoint-every", 0.5, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if (out / "last.pt").exists() and checkpoint.read(out / "last.pt")["env_steps"] >= 500:
            break
        time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "best.pt on 2 fresh starts: success" in err
    assert list(out.glob("train-*.mcap")) and not list(out.glob("*.mcap.part"))
    assert checkpoint.read(out / "last.pt")["env_steps"] >= 500


def test_minutes_stop_the_run_on_the_wall_clock(vehicle, tmp_path, processes):
    """--minutes alone: no step limit, the run stops on time (evaluations count), and writes its checkpoints."""
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    out = tmp_path / "run"
    t0 = time.monotonic()
    r = processes.module("agent.cli.train", "--udp", vehicle.port, "--config", cfg, "--minutes", 0.1, "--out", out,
                         "--eval-every", 400, "--eval-episodes", 1, timeout=120)
    assert r.returncode == 0, r.stderr
    ckpt = checkpoint.read(out / "last.pt")
    wall = ckpt["extra"]["progress"]["wall_s"]
    assert 6.0 <= wall < 20.0 and time.monotonic() - t0 < 60, wall
    assert 400 <= ckpt["env_steps"] < 300_000 and (out / "best.pt").exists()
    # with a step limit too, whichever comes first: here the steps
    r = processes.module("agent.cli.train", "--udp", vehicle.port, "--config", cfg, "--minutes", 10, "--steps", 300,
                         "--out", tmp_path / "steps", "--eval-every", 0, timeout=120)
    assert r.returncode == 0, r.stderr
    assert 300 <= checkpoint.read(tmp_path / "steps" / "last.pt")["env_steps"] < 400


@pytest.mark.parametrize("value", ["0", "-1", "nan"])
def test_minutes_must_be_positive(value, tmp_path, processes):
    r = processes.module("agent.cli.train", "--udp", 9, "--minutes", value, "--out", tmp_path / "run")
    assert r.returncode == 2 and "--minutes" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_corrupt_checkpoint_is_a_clear_error_naming_the_file(vehicle, tmp_path, processes, run_fly):
    out = tmp_path / "run"
    out.mkdir()
    (out / "last.pt").write_bytes(b"PK\x03\x04 not a checkpoint" * 10)
    r = processes.module("agent.cli.train", "--udp", vehicle.port, "--out", out, "--resume")
    assert r.returncode == 1 and str(out / "last.pt") in r.stderr and "Traceback" not in r.stderr
    r = run_fly("--udp", vehicle.port, "--policy", out / "last.pt", timeout=60)
    assert r.returncode == 1 and str(out / "last.pt") in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("text, key", [
    ("agent:\n  batch_size: -4\n", "agent.batch_size"),
    ("task:\n  radius_mm: 3\n", "task.radius_mm"),
    ("agent:\n  gamma: 1.5\n", "agent.gamma"),
    ("trainer:\n  x: 1\n", "trainer"),
])
def test_bad_config_exits_2_naming_the_key(text, key, tmp_path, processes):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    # the config is checked before any vehicle is contacted: no sitl-run needed
    r = processes.module("agent.cli.train", "--udp", 9, "--config", cfg, "--out", tmp_path / "run")
    assert r.returncode == 2, r.stderr
    assert key in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_unknown_preset_exits_2(tmp_path, processes):
    r = processes.module("agent.cli.train", "--udp", 9, "--preset", "nonesuch", "--out", tmp_path / "run")
    assert r.returncode == 2 and "nonesuch" in r.stderr
