"""agent-fly and the demo over a real `sitl-run --lockstep`: Table 1, JSON, trajectory plots, pilots."""
from __future__ import annotations

import dataclasses
import json
import sys

import pytest

from agent.mdp import evaluate
from agent.cli import fly, train
from agent.learner.config import DDPGConfig
from agent.learner.ddpg import DDPG
from agent.mdp.observation import ObservationBuilder
from agent.mdp.task import load_task_config
from sitl import config
from sitl.recorder.reader import LogFile

SUMMARY_KEYS = {"episodes", "success_rate", "final_distance_m", "completion_time_s", "time_over_tmin", "scenario",
                "policy", "per_episode", "by_elevation"}


@pytest.fixture(scope="module")
def vehicle(sitl_module):
    return sitl_module("--lockstep", "--no-record")


@pytest.fixture
def untrained_policy(tmp_path):
    """A checkpoint in agent-train's format holding an untrained (random) actor."""
    task = load_task_config()
    builder = ObservationBuilder(task)
    agent = DDPG(builder.obs_dim, 3, dataclasses.replace(DDPGConfig(), actor_hidden=(8,), critic_hidden=(8, 8)))
    path = tmp_path / "untrained.pt"
    agent.save(path, extra={"kind": train.POLICY_KIND, "task": config.to_dict(task),
                            "observation": builder.state_dict()})
    return path


def test_fly_writes_table_json_and_trajectory_figures(vehicle, untrained_policy, tmp_path, run_fly):
    js, plots = tmp_path / "out" / "s.json", tmp_path / "plots"
    r = run_fly("--udp", vehicle.port, "--policy", untrained_policy, "--episodes", 3, "--seed", 5,
                "--json", js, "--plot", plots)
    assert r.returncode == 0, r.stderr
    for row in ("Minimum", "Maximum", "Average", "Standard deviation", "Success rate", "T_min"):
        assert row in r.stdout
    s = json.loads(js.read_text())
    assert set(s) == SUMMARY_KEYS and s["episodes"] == 3
    rows = s["per_episode"]
    assert [row["index"] for row in rows] == [0, 1, 2]
    assert [row["start_ned"] for row in rows] == [list(p) for p in evaluate.heldout_starts(
        load_task_config(), 3, 5, stream=fly.FLY_STREAM)]                 # the starts of --seed 5, in order
    assert min(row["final_distance_m"] for row in rows) == s["final_distance_m"]["min"]
    assert sum(row["success"] for row in rows) == round(3 * s["success_rate"])
    for row in rows:
        assert -90 <= row["elevation_deg"] <= 90 and row["T_min_s"] > 0
    assert sorted(p.name for p in plots.iterdir()) == ["trajectories.png", "trajectory-1.png", "trajectory-2.png",
                                                      "trajectory-3.png"]
    # the same seed flies the same starts: an untrained actor is deterministic too
    r2 = run_fly("--udp", vehicle.port, "--policy", untrained_policy, "--episodes", 3, "--seed", 5, "--json", js)
    assert json.loads(js.read_text()) == s and r2.returncode == 0


def test_fly_target_actor_flies_the_polyak_average(vehicle, tmp_path, run_fly):
    """fly_target_actor: agent-fly flies μ' (the target actor), not μ: the same summary as a
    checkpoint whose actor holds μ' itself, another than the actor's own."""
    import torch
    task = load_task_config()
    builder = ObservationBuilder(task)
    extra = {"kind": train.POLICY_KIND, "task": config.to_dict(task), "observation": builder.state_dict()}

    def checkpoint(name, flag, actor_from_target):
        agent = DDPG(builder.obs_dim, 3, dataclasses.replace(DDPGConfig(), actor_hidden=(8,), critic_hidden=(8, 8),
                                                              fly_target_actor=flag))
        with torch.no_grad():                               # μ moves away from μ' = the initial actor
            for p in agent.actor.parameters():
                p.add_(0.3 * torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())))
        if actor_from_target:
            agent.actor.load_state_dict(agent.actor_target.state_dict())
        agent.save(tmp_path / name, extra=extra)
        return tmp_path / name

    def summary(path):
        js = tmp_path / f"{path.stem}.json"
        r = run_fly("--udp", vehicle.port, "--policy", path, "--episodes", 3, "--seed", 8, "--json", js)
        assert r.returncode == 0, r.stderr
        return {k: v for k, v in json.loads(js.read_text()).items() if k != "policy"}
    flag_on = summary(checkpoint("target.pt", True, False))
    assert flag_on == summary(checkpoint("copied.pt", False, True))
    assert flag_on != summary(checkpoint("actor.pt", False, False))


def test_scenario_keys_can_change_but_not_what_the_policy_sees(vehicle, untrained_policy, tmp_path, run_fly):
    cfg = tmp_path / "scn.yaml"
    cfg.write_text("task:\n  radius_m: 4.0\n  time_limit_s: 5.0\n")
    js = tmp_path / "s.json"
    r = run_fly("--udp", vehicle.port, "--policy", untrained_policy, "--episodes", 1, "--config", cfg, "--json", js)
    assert r.returncode == 0, r.stderr
    assert json.loads(js.read_text())["scenario"] == {"name": "thesis", "radius_m": 4.0, "terminal_distance_m": 0.5,
                                                      "time_limit_s": 5.0, "motion": None}
    cfg.write_text("task:\n  obs_pos_bound_m: 3.0\n")
    r = run_fly("--udp", vehicle.port, "--policy", untrained_policy, "--episodes", 1, "--config", cfg)
    assert r.returncode == 2 and "task.obs_pos_bound_m" in r.stderr


def test_flying_a_policy_never_imports_torch(vehicle, tmp_path, processes):
    """agent-fly reads the checkpoint and flies its actor in numpy (agent/pilots/policy.py): torch's
    import (seconds on a small machine) is not part of flying."""
    js = tmp_path / "s.json"
    code = ("import sys; from agent.cli import fly; rc = fly.main(sys.argv[1:]); "
            "print('torch imported:', 'torch' in sys.modules); sys.exit(rc)")
    r = processes.run(sys.executable, "-c", code, "--udp", vehicle.port, "--episodes", 2, "--json", js, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "torch imported: False" in r.stdout
    assert json.loads(js.read_text())["policy"]["algorithm"] == "td3"


def test_missing_policy_is_a_clear_error(vehicle, tmp_path, run_fly):
    r = run_fly("--udp", vehicle.port, "--policy", tmp_path / "nope.pt")
    assert r.returncode == 1 and "nope.pt" in r.stderr and "Traceback" not in r.stderr


def test_pd_baseline_flies_the_same_evaluation(vehicle, tmp_path, run_fly):
    js = tmp_path / "pd.json"
    r = run_fly("--udp", vehicle.port, "--pilot", "pd", "--episodes", 5, "--json", js)
    assert r.returncode == 0, r.stderr
    s = json.loads(js.read_text())
    assert set(s) == SUMMARY_KEYS and "PD baseline" in r.stdout
    assert s["success_rate"] >= 0.8          # a tuned classical pilot reaches the target
    assert s["policy"] == {"algorithm": "pd", "preset": None, "env_steps": 0, "demonstrations": 0,
                           "observation": None}


def test_motion_scenario_starts_each_flight_in_motion_and_says_so(vehicle, tmp_path, run_fly):
    js = tmp_path / "motion.json"
    r = run_fly("--udp", vehicle.port, "--pilot", "pd", "--episodes", 4, "--scenario", "motion", "--json", js)
    assert r.returncode == 0, r.stderr
    s = json.loads(js.read_text())
    assert s["scenario"]["name"] == "motion" and s["scenario"]["motion"] == evaluate.MOTION_SCENARIO
    assert "in motion" in r.stdout
    assert s["time_over_tmin"] == {"mean": None, "max": None}        # T_min bounds a start at rest
    assert all(row["T_min_s"] is None and row["time_over_tmin"] is None for row in s["per_episode"])
    # the same seed at rest is another evaluation: the starts are the same, the flights are not
    js0 = tmp_path / "rest.json"
    assert run_fly("--udp", vehicle.port, "--pilot", "pd", "--episodes", 4, "--json", js0).returncode == 0
    assert json.loads(js0.read_text())["final_distance_m"] != s["final_distance_m"]


def test_a_checkpoint_from_before_the_train_part_flies_as_it_was_trained(vehicle, tmp_path, run_fly):
    """Checkpoints written before this task layout lack its new keys: they fly with the values
    they were trained with (full moments, no near-field copy), not with today's defaults."""
    old_task = dataclasses.replace(load_task_config(), obs_attitude="sincos", obs_prev_action=False,
                                   obs_near_field_m=0.0, obs_pos_bound_m=15.0, action_moment_scale=1.0)
    builder = ObservationBuilder(old_task)
    agent = DDPG(builder.obs_dim, 3, dataclasses.replace(DDPGConfig(), actor_hidden=(8,), critic_hidden=(8, 8)))
    stored = {k: v for k, v in config.to_dict(old_task).items()
              if k not in ("action_moment_scale", "obs_near_field_m", "action_repeat", "train", "divergence",
                           "tilt_limit_deg", "max_distance_m", "progress_per_m", "rate_cost")}
    path = tmp_path / "old.pt"
    agent.save(path, extra={"kind": train.POLICY_KIND, "task": stored, "observation": builder.state_dict(),
                            "env": {"action_repeat": 1}})
    task, _, _, _ = fly.load_pilot(fly.build_parser().parse_args(["--udp", "1", "--policy", str(path)]), None)
    assert (task.action_moment_scale, task.obs_near_field_m, task.action_repeat) == (1.0, 0.0, 1)
    assert ObservationBuilder(task).obs_dim == builder.obs_dim == 15
    r = run_fly("--udp", vehicle.port, "--policy", path, "--episodes", 1)
    assert r.returncode == 0, r.stderr


@pytest.mark.skipif(not fly.default_policy_path().exists(), reason="no shipped policy yet")
def test_the_shipped_policy_reaches_the_target(vehicle, tmp_path, run_fly):
    js = tmp_path / "default.json"
    # 30 starts: the card's policy succeeds on ~98 % of starts, so 10 would fail one seed in ~50
    r = run_fly("--udp", vehicle.port, "--episodes", 30, "--seed", 11, "--json", js)
    assert r.returncode == 0, r.stderr
    s = json.loads(js.read_text())
    assert s["success_rate"] >= 0.9 and s["completion_time_s"]["mean"] < 13.8     # the thesis's mean: 13.8 s


def test_demo_flies_and_leaves_a_finished_recording(tmp_path, processes):
    logs = tmp_path / "logs"
    r = processes.module("agent.cli.demo", "--episodes", 2, "--log-dir", logs, timeout=180)
    assert r.returncode == 0, r.stderr
    assert "Aggregate function" in r.stdout and "recording" in r.stdout
    mcaps = list(logs.glob("*.mcap"))
    assert len(mcaps) == 1 and not list(logs.glob("*.part"))
    log = LogFile(mcaps[0])
    assert log.indexed and len(log.flights()) >= 2
