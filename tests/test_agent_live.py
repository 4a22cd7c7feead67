"""agent-train --foxglove: the training live view (agent/training/live.py) with a real WebSocket client speaking
the Foxglove protocol (tests/foxglove_client.py), driven directly, then in a real agent-train run."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from agent.training.live import MAX_POSES, TrainingLiveView
from conftest import integration_fixture
from foxglove_client import FoxgloveClient
from sitl.live import LiveViewError

TOPICS = ["/train/episode", "/train/progress", "/train/evaluation", "/train/trajectory", "/train/scene"]
SCHEMAS = {"/train/episode": "agent.TrainEpisode", "/train/progress": "agent.TrainProgress",
           "/train/evaluation": "agent.TrainEvaluation", "/train/trajectory": "foxglove.PosesInFrame",
           "/train/scene": "foxglove.SceneUpdate"}
TINY = ("task:\n  reward_model: progress\n"
        "agent:\n  actor_hidden: [16, 16]\n  critic_hidden: [16, 16]\n  warmup_steps: 200\n"
        "  batch_size: 32\n  update_every: 4\n")


def episode(n: int, success: bool, ret: float, d: float) -> dict:
    return {"episode": n, "step": 100 * n, "return": ret, "final_distance_m": d, "t_s": 2.0, "reason":
            "success" if success else "timeout", "success": success, "T_min_s": 1.5, "steps_per_s": 400.0}


@integration_fixture
def view():
    """The training live view, serving on a free TCP port."""
    v = TrainingLiveView(port=0)
    yield v
    v.close()


def by_topic(got, topic):
    return [json.loads(data) for t, _, data in got if t == topic]


def test_topics_are_advertised_with_json_schemas_and_carry_what_the_trainer_gives(view):
    view.episode(episode(1, False, -3.0, 4.0))                  # before anyone watches: counted, not sent
    with FoxgloveClient(view.server.url) as c:
        advertised = c.wait_for_topics(TOPICS)
        assert {t: (a["schemaName"], a["encoding"], a["schemaEncoding"]) for t, a in advertised.items()} == \
               {t: (name, "json", "jsonschema") for t, name in SCHEMAS.items()}
        assert all(json.loads(a["schema"])["type"] == "object" for a in advertised.values())
        c.subscribe(TOPICS)
        c.collect(0.3)                                          # the subscription reached the server
        view.episode(episode(2, True, 5.0, 0.4))
        view.episode(episode(3, True, 7.0, 0.3))
        summary = {"episode": 3, "step": 300, "success_rate": 0.5, "mean_return": 2.0, "mean_final_distance_m": 0.7,
                   "mean_completion_time_s": 2.5, "mean_time_over_tmin": 1.4}
        view.evaluation(summary)
        path = [(0.1 * i, -0.05 * i, -30.0 + 0.01 * i) for i in range(2501)]
        view.trajectory(path, (3.0, 1.0, -12.0))
        got = c.collect(1.0)

    assert by_topic(got, "/train/episode") == [episode(2, True, 5.0, 0.4), episode(3, True, 7.0, 0.3)]
    progress = by_topic(got, "/train/progress")[-1]
    assert progress["window"] == 3 and progress["episode"] == 3
    assert progress["success_rate"] == pytest.approx(2 / 3)
    assert progress["mean_return"] == pytest.approx(3.0) and progress["mean_final_distance_m"] == pytest.approx(4.7 / 3)
    assert by_topic(got, "/train/evaluation") == [summary]

    (traj,) = by_topic(got, "/train/trajectory")
    assert traj["frame_id"] == "map"
    pts = [(p["position"]["x"], p["position"]["y"], p["position"]["z"]) for p in traj["poses"]]
    assert len(pts) <= MAX_POSES + 1
    # NED -> ENU: (N, E, D) -> (E, N, -D); first and last points kept
    for ned, enu in ((path[0], pts[0]), (path[-1], pts[-1])):
        assert enu == pytest.approx((ned[1], ned[0], -ned[2]))
    (scene,) = by_topic(got, "/train/scene")
    target, start = scene["entities"][0]["spheres"]
    assert (target["pose"]["position"]["x"], target["pose"]["position"]["y"], target["pose"]["position"]["z"]) == \
           pytest.approx((1.0, 3.0, 12.0))
    assert start["pose"]["position"] == traj["poses"][0]["position"]
    assert scene["entities"][0]["texts"][0]["text"] == "episode 3"


def test_a_busy_port_is_a_one_line_error(view):
    with pytest.raises(LiveViewError) as e:
        TrainingLiveView(port=view.server.port)
    assert str(e.value).count("\n") == 0 and f"ws://127.0.0.1:{view.server.port}" in str(e.value)


def test_agent_train_foxglove_serves_its_topics_while_training(sitl, processes, free_port, tmp_path):
    vehicle = sitl("--lockstep", "--no-record")
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    port = free_port("tcp")
    proc = processes.start(sys.executable, "-m", "agent.cli.train", "--udp", vehicle.port, "--config", cfg,
                           "--episodes", 40, "--eval-every", 500, "--eval-episodes", 1, "--seed", 3,
                           "--out", tmp_path / "run", "--foxglove", port, stderr=subprocess.PIPE, text=True)
    with FoxgloveClient(f"ws://127.0.0.1:{port}", timeout=60) as c:    # up once agent-train has started
        advertised = c.wait_for_topics(TOPICS, timeout=30)
        c.subscribe(TOPICS)
        got = c.collect(120)                                 # until agent-train ends and closes the server
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert {t: a["schemaName"] for t, a in advertised.items()} == SCHEMAS
    episodes = by_topic(got, "/train/episode")
    assert episodes and episodes[-1]["episode"] == 40
    assert len(by_topic(got, "/train/progress")) == len(by_topic(got, "/train/trajectory")) == len(episodes)
    assert all(math.isfinite(p["success_rate"]) for p in by_topic(got, "/train/progress"))
    evals = by_topic(got, "/train/evaluation")                   # one per 500 env steps passed
    assert evals and evals[0]["step"] >= 500 and evals[-1]["step"] <= episodes[-1]["step"]


def test_agent_train_on_a_busy_foxglove_port_is_a_one_line_error(processes, taken_tcp_port, tmp_path):
    port = taken_tcp_port
    r = processes.module("agent.cli.train", "--udp", 1, "--out", tmp_path / "run", "--foxglove", port)
    assert r.returncode == 1
    assert r.stderr.strip().count("\n") == 0 and f"cannot serve Foxglove on ws://127.0.0.1:{port}" in r.stderr, r.stderr
