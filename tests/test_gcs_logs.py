"""Ground tools on real recordings of a real sitl-run: log-info, log-export, log-plot, log-recover, layout.

The recordings come from `sitl-run --lockstep` flown over the link by a pymavlink client (the
`sitl` fixtures of conftest.py); the expected values come from what the client sent and received
and from an independent read of the file with the plain `mcap` reader, never from the tools.
"""
from __future__ import annotations

import csv
import json
import math
import os
import shutil
import signal
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

TARGETS = [(4.0, 2.0, -12.0), (-3.0, 5.0, -8.0), (0.0, -4.0, -11.0)]
STARTS = [(0.0, 0.0, -10.0), (1.0, 1.0, -9.0), (-2.0, 0.0, -10.0)]
STEPS = 60                       # control steps per flight (1.2 s of sim time)
COMMAND = (0.12, -0.03, 0.02)    # (c_T, c_My, c_Mx)


def fly(client, start, target, steps) -> list:
    """From ``start`` (yaw 0.3 rad) toward ``target``, ``steps`` lockstep COMMANDs; the LOCAL_POSITION_NED replies."""
    return client.fly(start, 0.3, target, [COMMAND] * steps)


def only_file(log_dir: Path, suffix: str) -> Path:
    files = [p for p in log_dir.iterdir() if p.name.endswith(suffix)]
    assert len(files) == 1, files
    return files[0]


@pytest.fixture(scope="module")
def flown(sitl_module):
    """A finished recording of three flights (the last one ended by the shutdown)."""
    vehicle = sitl_module("--lockstep")
    link = vehicle.link()
    replies = [fly(link, s, t, STEPS) for s, t in zip(STARTS, TARGETS)]
    assert vehicle.stop() == 0
    return only_file(vehicle.log_dir, ".mcap"), replies


def mcap_states(path: Path) -> list[dict]:
    with open(path, "rb") as f:
        return [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/vehicle/state"])]


def test_info_shows_flights_topics_and_config(flown, processes):
    path, _ = flown
    r = processes.tool("log-info", path)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "flight recording" in out and "finished" in out and "TRUNCATED" not in out
    assert "flights: 3   ended: 3" in out
    rows = [ln.split() for ln in out.splitlines() if ln.strip()[:1].isdigit() and "(" in ln]
    assert [int(r[0]) for r in rows] == [1, 2, 3]
    for row, target in zip(rows, TARGETS):
        assert f"({target[0]:.2f}, {target[1]:.2f}, {target[2]:.2f})" in " ".join(row)
    assert [row[-1] for row in rows] == ["reset", "reset", "shutdown"]
    # topic counts agree with the file's own statistics
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    for cid, n in summary.statistics.channel_message_counts.items():
        topic = summary.channels[cid].topic
        if topic != "/mavlink/out" and topic != "/mavlink/in":
            assert any(ln.split()[:2] == [topic, str(n)] for ln in out.splitlines()), topic
    assert "config:" in out and "vehicle:" in out and "mass_kg" in out


def test_export_csv_matches_the_recorded_state(flown, tmp_path, processes):
    path, replies = flown
    r = processes.tool("log-export", path, "--csv", tmp_path)
    assert r.returncode == 0, r.stderr
    states = mcap_states(path)
    for n in (1, 2, 3):
        with open(tmp_path / f"{path.name[:-5]}-flight{n}.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        expected = [s for s in states if s["flight"] == n]
        # a flight holds its reset state and one row per lockstep step
        assert len(rows) in (STEPS, STEPS + 1)
        assert list(rows[0])[0] == "t_s"
        by_t = {s["t_s"]: s for s in expected}
        for row in rows:
            s = by_t[float(row["t_s"])]
            for k, v in s.items():
                assert (row[k] == "" if v is None else float(row[k]) == float(v)), (n, k)
        # and the positions are the ones the pilot was sent (float32 on the wire)
        sent = {p.time_boot_ms: p for p in replies[n - 1]}
        matched = 0
        for row in rows:
            p = sent.get(round(float(row["t_s"]) * 1000))
            if p is not None:
                matched += 1
                assert abs(float(row["x"]) - p.x) < 1e-4 and abs(float(row["z"]) - p.z) < 1e-4
        assert matched >= STEPS - 1


def test_plots_of_a_real_flight(flown, tmp_path, processes):
    path, _ = flown
    r = processes.tool("log-plot", path, "--flight", "2", "--out", tmp_path)
    assert r.returncode == 0, r.stderr
    pngs = sorted(tmp_path.glob("*.png"))
    assert [p.name.split("-flight2-")[1] for p in pngs] == ["timeseries.png", "trajectory.png"]
    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert p.stat().st_size > 30_000
    assert processes.tool("log-plot", path, "--flight", "9", "--out", tmp_path).returncode == 2


def test_training_log_is_recognised_and_plotted(tmp_path, processes):
    from agent.training.trainlog import TrainLog

    log = TrainLog(tmp_path, {"agent": {"preset": "test"}}, name="train-test")
    for ep in range(1, 251):
        d = 10.0 * math.exp(-ep / 60)
        log.episode(episode=ep, step=ep * 100, **{"return": -d}, final_distance_m=d, t_s=5.0,
                    reason="success" if d < 0.5 else "time_limit", success=d < 0.5, T_min_s=2.0)
        if ep % 50 == 0:
            log.evaluation(episode=ep, step=ep * 100, episodes=10, success_rate=min(1.0, ep / 200),
                           mean_return=-d, final_distance_m={"min": d, "max": d, "mean": d, "std": 0.0},
                           completion_time_s=None, time_over_tmin_mean=None)
    log.close()
    r = processes.tool("log-info", log.path)
    assert r.returncode == 0, r.stderr
    assert "training recording" in r.stdout and "episodes: 250" in r.stdout
    assert "last 100 episodes" in r.stdout
    r = processes.tool("log-plot", log.path, "--out", tmp_path / "figs")
    assert r.returncode == 0, r.stderr
    png = tmp_path / "figs" / "train-test-learning.png"
    assert png.stat().st_size > 30_000


def test_truncated_by_kill9_info_and_recover(sitl, tmp_path, processes):
    vehicle = sitl("--lockstep")
    link = vehicle.link()
    fly(link, STARTS[0], TARGETS[0], STEPS)
    fly(link, STARTS[1], TARGETS[1], STEPS)
    time.sleep(1.5)                                # past the recorder's 1 s flush period: flights 1-2 on disk
    fly(link, STARTS[2], TARGETS[2], 10)
    os.kill(vehicle.proc.pid, signal.SIGKILL)
    vehicle.proc.wait(5)
    part = only_file(vehicle.log_dir, ".mcap.part")

    r = processes.tool("log-info", part)
    assert r.returncode == 0, r.stderr
    assert "TRUNCATED" in r.stdout
    rows = [ln.split() for ln in r.stdout.splitlines() if ln.strip()[:1].isdigit() and "(" in ln]
    assert [int(r[0]) for r in rows][:2] == [1, 2]
    assert rows[0][-1] == "reset"
    # flight 2 ends when flight 3's reset arrives, after the last flush: its states survived, its end did not
    assert rows[1][-1] == "reset" or "truncated" in " ".join(rows[1])

    out = tmp_path / "saved.mcap"
    r = processes.tool("log-recover", part, "-o", out)
    assert r.returncode == 3, r.stdout + r.stderr       # saved, but the source was truncated
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        n_state = sum(n for cid, n in summary.statistics.channel_message_counts.items()
                      if summary.channels[cid].topic == "/vehicle/state")
        flights = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/flight"])]
        assert {m.name for m in reader.iter_metadata()} >= {"config", "run"}
    assert n_state >= 2 * STEPS
    assert [f["flight"] for f in flights if f["event"] == "start"][:2] == [1, 2]
    assert processes.tool("log-recover", part, "-o", out).returncode == 2      # never overwrites

    # a directory: one summary per file, oldest first
    both = tmp_path / "both"
    both.mkdir()
    shutil.copy(out, both / "b-later.mcap")
    shutil.copy(part, both / "a-truncated.mcap.part")
    r = processes.tool("log-info", both)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("flight recording") == 2


def test_layout_matches_the_recording(flown):
    path, _ = flown
    layout = json.loads((Path(__file__).parents[1] / "gcs_tools" / "layouts" / "quadsitl.json").read_text())

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    panels = leaves(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])
    kinds = {p.split("!")[0] for p in panels}
    assert kinds <= {"3D", "Plot", "map", "RosOut", "RawMessages", "StateTransitions", "Table"}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schema_of = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values() if c.schema_id}
        state_schema = next(json.loads(s.data) for s in summary.schemas.values() if s.name == "quadsitl.VehicleState")
        tf = next(json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/tf"]))
    cfg = layout["configById"]
    three = cfg["3D!quadsitl"]
    assert three["followTf"] == tf["child_frame_id"]
    wanted = {"/scene": "foxglove.SceneUpdate", "/vehicle/path": "foxglove.PosesInFrame",
              "/vehicle/pose": "foxglove.PoseInFrame"}
    for topic in three["topics"]:
        assert schema_of[topic] == wanted[topic]
    assert three["topics"]["/vehicle/path"]["type"] == "line"
    assert schema_of[cfg["map!gps"]["followTopic"]] == "foxglove.LocationFix"
    assert schema_of[cfg["RosOut!log"]["topicToRender"]] == "foxglove.Log"
    assert cfg["RawMessages!flight"]["topicPath"] in schema_of
    fields = state_schema["properties"]
    for pid in panels:
        for series in cfg[pid].get("paths", []):
            topic, _, field = series["value"].partition(".")
            assert topic == "/vehicle/state" and field.split(".")[0] in fields, series["value"]
