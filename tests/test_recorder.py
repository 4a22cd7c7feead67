"""Flight recorder: real MCAP files read back with the mcap library (and a structural check of the indexes)."""
from __future__ import annotations

import json
import math
import os
import random
import signal
import struct
import subprocess
import sys
import textwrap
import time
import zlib
from pathlib import Path

import pytest
import zstandard
from mcap.reader import make_reader
from mcap.records import Chunk, Footer, Message, MessageIndex
from mcap.stream_reader import StreamReader, breakup_chunk

from sitl import frames
from sitl.recorder import STATE_SCHEMA, Recorder, RecorderError, make_run_name
from sitl.recorder.reader import LogFile, recover
from sitl.vehicle import PhysicsSettings, Vehicle, load_vehicle_params

WALL0 = 1_765_000_000_123_456_789          # ns since the epoch: 2025-12-06 05:46:40.123 UTC
ORIGIN = (47.397742, 8.545594, 488.0)
STEP_US = 20_000
FLAGS = ("armed", "on_ground", "crashed", "saturated")
FIELDS = ("t_s x y z u v w theta phi psi P Q R x_dot y_dot z_dot omega1 omega2 omega3 omega4 "
          "c_T c_My c_Mx T_N M_x_Nm M_y_Nm M_z_Nm").split()


def state(t_us: int, **values) -> dict:
    """A flat state dict like VehicleState.to_dict(), distinct values per field, overridable."""
    d = {k: round(0.001 * t_us / 1000 + i * 0.25, 6) for i, k in enumerate(FIELDS)}
    d.update(t_s=t_us / 1e6, x=1.0, y=2.0, z=-3.0, theta=0.0, phi=0.0, psi=0.0)
    d.update({f: 0 for f in FLAGS}, armed=1)
    d.update(values)
    return d


def read_all(path: Path):
    """(channels by topic, schemas by topic, messages as (topic, log_time, publish_time, data)) via mcap."""
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        msgs = [(c.topic, m.log_time, m.publish_time, m.data) for _, c, m in reader.iter_messages()]
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return summary, msgs, meta


def topic(msgs, name):
    return [(lt, pt, d) for t, lt, pt, d in msgs if t == name]


def decoded(msgs, name):
    return [json.loads(d, parse_constant=_reject) for _, _, d in topic(msgs, name)]


_TYPES = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}


def validate(value, schema: dict, where: str) -> None:
    """The jsonschema subset the recorder's schemas use: type(s), properties, required, items, enum, bounds."""
    types = schema.get("type")
    if types is not None:
        types = [types] if isinstance(types, str) else types
        ok = any(isinstance(value, (int, float)) and not isinstance(value, bool) if t == "number"
                 else isinstance(value, int) and not isinstance(value, bool) if t == "integer"
                 else isinstance(value, _TYPES[t]) for t in types)
        assert ok, f"{where}: {value!r} is not {types}"
    if "enum" in schema:
        assert value in schema["enum"], where
    if "minimum" in schema:
        assert value >= schema["minimum"], where
    if "maximum" in schema:
        assert value <= schema["maximum"], where
    if isinstance(value, dict):
        for key in schema.get("required", []):
            assert key in value, f"{where}: missing {key}"
        for key, sub in schema.get("properties", {}).items():
            if key in value:
                validate(value[key], sub, f"{where}.{key}")
    if isinstance(value, list) and "items" in schema:
        for i, item in enumerate(value):
            validate(item, schema["items"], f"{where}[{i}]")


def _reject(token):
    raise ValueError(f"invalid JSON constant {token}")


@pytest.fixture
def rec(tmp_path):
    r = Recorder(tmp_path, "run", {"vehicle": {"arm_length_m": 0.25, "mass_kg": 1.5}, "sim": {"lockstep": True}},
                 WALL0, origin=ORIGIN, instance=3, run_info={"lockstep": True, "port": 14580})
    yield r
    r.close()


def fly(rec, steps, t0_us=0, step_us=STEP_US, **values):
    for i in range(1, steps + 1):
        t_us = t0_us + i * step_us
        rec.mavlink_in(t_us, b"\xfd\x09in%d" % i, ("127.0.0.1", 14551))
        rec.state(t_us, state(t_us, **values))
        rec.mavlink_out(t_us, b"\xfd\x09out%d" % i, ("127.0.0.1", 14551))
    return t0_us + steps * step_us


# ---------------------------------------------------------------------------------------------

def test_topics_schemas_and_encodings(rec, tmp_path):
    rec.flight_start(0, 1, (0, 0, -10), 0.0, (5, 5, -12))
    rec.log(0, "info", "hello")
    fly(rec, 60)
    rec.target(60 * STEP_US, (1, 2, -3))
    rec.flight_end(60 * STEP_US, 1, "success", 0.4, 0.3, True)
    path = rec.close()
    assert path == tmp_path / "run.mcap"
    summary, msgs, _ = read_all(path)
    by_topic = {}
    for c in summary.channels.values():
        by_topic.setdefault(c.topic, []).append(c)
    expected_schema = {"/vehicle/state": "quadsitl.VehicleState", "/flight": "quadsitl.FlightEvent",
                       "/tf": "foxglove.FrameTransform", "/vehicle/pose": "foxglove.PoseInFrame",
                       "/vehicle/path": "foxglove.PosesInFrame", "/scene": "foxglove.SceneUpdate",
                       "/log": "foxglove.Log", "/vehicle/gps": "foxglove.LocationFix",
                       "/mavlink/in": "mavlink.v2.common", "/mavlink/out": "mavlink.v2.common"}
    assert set(by_topic) == set(expected_schema)
    for name, (channel,) in by_topic.items():
        schema = summary.schemas[channel.schema_id]
        assert schema.name == expected_schema[name]
        if name.startswith("/mavlink/"):
            assert channel.message_encoding == "mavlink" and schema.encoding == "" and schema.data == b""
            assert channel.metadata == {"dialect": "common", "wire": "v2", "direction": name[9:],
                                        "peer": "127.0.0.1:14551"}
        else:
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            js = json.loads(schema.data)
            assert js["type"] == "object" and js["title"] == schema.name and js["properties"]
            for _, _, data in topic(msgs, name):      # every message validates against its schema
                validate(json.loads(data, parse_constant=_reject), js, name)


def test_state_every_step_with_log_time_from_sim_time(rec):
    rec.flight_start(0, 1, (0, 0, -10), 0.0, (4.0, 6.0, -3.0))
    rows = [state(i * STEP_US, x=1.0 + i, y=2.0, z=-3.0) for i in range(1, 201)]
    for i, row in enumerate(rows, 1):
        rec.state(i * STEP_US, row)
    summary, msgs, _ = read_all(rec.close())
    got = topic(msgs, "/vehicle/state")
    assert len(got) == 200
    for i, ((lt, pt, data), row) in enumerate(zip(got, rows), 1):
        assert lt == pt == WALL0 + i * STEP_US * 1000
        value = json.loads(data)
        assert {k: value[k] for k in row} == row
        assert value["flight"] == 1
        assert value["distance_to_target_m"] == pytest.approx(math.dist((row["x"], 2.0, -3.0), (4.0, 6.0, -3.0)))
    assert summary.statistics.message_start_time == WALL0           # the flight start at sim time 0
    assert summary.statistics.message_end_time == WALL0 + 200 * STEP_US * 1000


def test_state_schema_covers_every_vehicle_state_field():
    veh = Vehicle(load_vehicle_params(), PhysicsSettings())
    veh.reset((0.0, 0.0, -5.0), 0.0)
    veh.step_control()
    props = STATE_SCHEMA["properties"]
    for key, value in veh.snapshot().to_dict().items():
        assert key in props, key
        assert "[" in props[key]["description"] or key in FLAGS, f"{key}: no unit"


def test_viz_topics_are_decimated_by_sim_time(rec):
    rec.flight_start(0, 1, (0, 0, -10), 0.0, (5, 5, -12))
    end_us = fly(rec, 2000, step_us=5_000)          # 200 Hz control for 10 s of sim time
    _, msgs, _ = read_all(rec.close())
    assert len(topic(msgs, "/vehicle/state")) == 2000
    for name, hz in (("/tf", 50), ("/vehicle/pose", 50), ("/vehicle/path", 2), ("/vehicle/gps", 5)):
        times = [lt for lt, _, _ in topic(msgs, name)]
        gaps = [b - a for a, b in zip(times, times[1:])]
        assert len(times) == 10 * hz + 1, name       # t = 0 (flight start) .. 10 s
        assert min(gaps) >= 1e9 / hz - 1, name
    scene = topic(msgs, "/scene")
    assert 10 <= len(scene) <= 12                    # start + once per second of sim time
    assert topic(msgs, "/tf")[-1][0] == WALL0 + end_us * 1000


def test_viz_topics_in_lockstep_are_bounded_by_the_wall_clock_and_every_state_stays(tmp_path):
    """viz_wall_hz (sitl-run --lockstep): /tf, /vehicle/pose, /vehicle/path, /vehicle/gps at most that
    often per second of wall clock; every state and datagram still recorded; trail points at 5 Hz of sim time."""
    wall = [100.0]
    r = Recorder(tmp_path, "run", {}, WALL0, origin=ORIGIN, viz_wall_hz=50.0, clock=lambda: wall[0])
    r.flight_start(0, 1, (0, 0, -10), 0.0, (5, 5, -12))
    for i in range(1, 2001):                         # 40 s of sim time in 2 s of wall clock (20x real time)
        wall[0] += 0.001
        t_us = i * STEP_US
        r.mavlink_in(t_us, b"\xfd\x09in%d" % i, ("127.0.0.1", 14551))
        r.state(t_us, state(t_us))
        r.mavlink_out(t_us, b"\xfd\x09out%d" % i, ("127.0.0.1", 14551))
    _, msgs, _ = read_all(r.close())
    assert [s["t_s"] for s in decoded(msgs, "/vehicle/state")] == [i * STEP_US / 1e6 for i in range(1, 2001)]
    assert len(topic(msgs, "/mavlink/in")) == len(topic(msgs, "/mavlink/out")) == 2000
    for name in ("/tf", "/vehicle/pose"):
        assert 95 <= len(topic(msgs, name)) <= 102, name     # 2 s x 50 Hz (+ the flight start), not 2000
    assert len(topic(msgs, "/vehicle/gps")) <= 102           # 5 Hz of sim time alone would be 200
    assert len(topic(msgs, "/vehicle/path")) <= 81           # 2 Hz of sim time: below the wall bound here
    lt, _, data = topic(msgs, "/vehicle/path")[-1]
    poses = json.loads(data)["poses"]
    sim_s = (lt - WALL0) / 1e9
    assert len(poses) == pytest.approx(5 * sim_s, abs=2)      # trail points kept at 5 Hz of sim time


def test_viz_wall_hz_none_keeps_the_sim_time_rates(tmp_path):
    r = Recorder(tmp_path, "run", {}, WALL0, viz_wall_hz=None, clock=lambda: 0.0)   # the wall clock stands still
    r.flight_start(0, 1, (0, 0, -10), 0.0, (5, 5, -12))
    fly(r, 100)
    _, msgs, _ = read_all(r.close())
    assert len(topic(msgs, "/tf")) == 101                    # every 20 ms step (50 Hz of sim time) + the start


def test_tf_and_pose_are_enu_flu(rec):
    cases = [(0.0, 0.0, 0.0), (0.0, 0.0, math.pi / 2), (math.radians(30), 0.0, 0.0), (0.0, math.radians(30), 0.0)]
    rng = random.Random(3)
    cases += [(rng.uniform(-1.4, 1.4), rng.uniform(-3, 3), rng.uniform(-3, 3)) for _ in range(20)]
    for i, (theta, phi, psi) in enumerate(cases):
        rec.state(i * STEP_US, state(i * STEP_US, x=1.0, y=2.0, z=-3.0, theta=theta, phi=phi, psi=psi))
    _, msgs, _ = read_all(rec.close())
    tfs, poses = decoded(msgs, "/tf"), decoded(msgs, "/vehicle/pose")
    assert len(tfs) == len(poses) == len(cases)

    def axes(q):      # FLU body axes expressed in ENU
        R = frames.rotation_from_quaternion((q["w"], q["x"], q["y"], q["z"]))
        return [tuple(R[r][c] for r in range(3)) for c in range(3)]

    for tf, pose, (theta, phi, psi) in zip(tfs, poses, cases):
        assert tf["parent_frame_id"] == "map" and tf["child_frame_id"] == "base_link"
        assert pose["frame_id"] == "map"
        assert tf["translation"] == pose["pose"]["position"] == {"x": 2.0, "y": 1.0, "z": 3.0}   # E, N, U
        assert tf["rotation"] == pose["pose"]["orientation"]
        # independent: the FRD body axes in NED (eq 3.25) mapped axis by axis to FLU in ENU
        R = frames.body_to_ned(frames.Euler(phi=phi, theta=theta, psi=psi))
        frd = [tuple(R[r][c] for r in range(3)) for c in range(3)]
        enu = lambda v: (v[1], v[0], -v[2])                          # noqa: E731
        expected = [enu(frd[0]), tuple(-c for c in enu(frd[1])), tuple(-c for c in enu(frd[2]))]
        for got, want in zip(axes(tf["rotation"]), expected):
            assert got == pytest.approx(want, abs=1e-12)
    # analytic spot checks: nose north, nose east, nose up, right side down
    assert axes(tfs[0]["rotation"])[0] == pytest.approx((0, 1, 0), abs=1e-12)
    assert axes(tfs[1]["rotation"])[0] == pytest.approx((1, 0, 0), abs=1e-12)
    assert axes(tfs[2]["rotation"])[0] == pytest.approx((0, math.cos(math.radians(30)), 0.5), abs=1e-12)
    assert axes(tfs[3]["rotation"])[1][2] == pytest.approx(0.5, abs=1e-12)           # left side up


def test_timestamps_in_foxglove_messages_equal_log_time(rec):
    rec.flight_start(0, 1, (0, 0, -10), 0.0, (5, 5, -12))
    rec.log(3 * STEP_US, "warning", "w")
    fly(rec, 60)
    _, msgs, _ = read_all(rec.close())
    for name in ("/tf", "/vehicle/pose", "/vehicle/path", "/vehicle/gps", "/log"):
        for lt, _, data in topic(msgs, name):
            ts = json.loads(data)["timestamp"]
            assert ts["sec"] * 10**9 + ts["nsec"] == lt and 0 <= ts["nsec"] < 10**9, name
    for lt, _, data in topic(msgs, "/scene"):
        for entity in json.loads(data)["entities"]:
            assert entity["timestamp"]["sec"] * 10**9 + entity["timestamp"]["nsec"] == lt


def test_gps_from_the_geodetic_origin(rec):
    rec.state(0, state(0, x=1000.0, y=0.0, z=-3.0))
    rec.state(10**6, state(10**6, x=0.0, y=1000.0, z=0.0))
    _, msgs, _ = read_all(rec.close())
    north, east = decoded(msgs, "/vehicle/gps")
    deg_per_m = 360.0 / (2 * math.pi * 6378137.0)                 # the sphere of frames.ned_to_geodetic
    assert north["latitude"] - ORIGIN[0] == pytest.approx(1000 * deg_per_m, rel=1e-9)
    assert north["longitude"] == pytest.approx(ORIGIN[1], abs=1e-12)
    assert north["altitude"] == pytest.approx(ORIGIN[2] + 3.0)
    assert east["longitude"] - ORIGIN[1] == pytest.approx(1000 * deg_per_m / math.cos(math.radians(ORIGIN[0])),
                                                          rel=1e-9)
    assert len(north["position_covariance"]) == 9


def test_no_gps_without_origin(tmp_path):
    r = Recorder(tmp_path, "nogps", {}, WALL0)
    r.state(0, state(0))
    summary, _, _ = read_all(r.close())
    assert "/vehicle/gps" not in {c.topic for c in summary.channels.values()}


def test_path_is_the_trail_of_the_current_flight(rec):
    rec.flight_start(0, 1, (0, 0, -10), 0.0, (5, 5, -12))
    for i in range(1, 101):                                       # 2 s at 50 Hz, x grows 1 m per step
        rec.state(i * STEP_US, state(i * STEP_US, x=float(i), y=0.0, z=-10.0))
    t = 101 * STEP_US
    rec.flight_start(t, 2, (0, 0, -10), 0.0, (5, 5, -12))
    rec.state(t, state(t, x=0.0, y=0.0, z=-10.0))
    _, msgs, _ = read_all(rec.close())
    paths = decoded(msgs, "/vehicle/path")
    trail = [p["position"] for p in paths[-2]["poses"]]           # last path of flight 1, at t = 1.5 s or 2 s
    assert [q["y"] for q in trail] == sorted(q["y"] for q in trail)          # north grows along the trail
    assert all(q["z"] == 10.0 and q["x"] == 0.0 for q in trail)
    assert len(trail) >= 8                                        # 5 Hz points
    assert len(paths[-1]["poses"]) == 1                           # a new flight starts a new trail


def test_flight_events_and_scene(rec):
    rec.flight_start(0, 1, (1, 2, -10), 0.5, (5, 6, -12))
    fly(rec, 50)
    rec.target(50 * STEP_US, (7, 8, -9))
    rec.flight_end(60 * STEP_US, 1, "success", 0.4, 0.3, True)
    rec.flight_start(60 * STEP_US, 2, (0, 0, -10), 0.0, (5, 5, -12), velocity_ned=(1, -2, 0.5), phi=0.1,
                     theta=-0.2, rates_frd=(0.3, 0.4, 0.0))                     # a start in motion
    fly(rec, 10, t0_us=60 * STEP_US)
    _, msgs, _ = read_all(rec.close())
    events = decoded(msgs, "/flight")
    assert events[0] == {"event": "start", "flight": 1, "t_s": 0.0, "start_ned": [1.0, 2.0, -10.0], "yaw_rad": 0.5,
                         "target_ned": [5.0, 6.0, -12.0], "velocity_ned": [0.0, 0.0, 0.0], "roll_rad": 0.0,
                         "pitch_rad": 0.0, "rates_frd": [0.0, 0.0, 0.0]}
    assert {k: events[3][k] for k in ("velocity_ned", "roll_rad", "pitch_rad", "rates_frd")} == {
        "velocity_ned": [1.0, -2.0, 0.5], "roll_rad": 0.1, "pitch_rad": -0.2, "rates_frd": [0.3, 0.4, 0.0]}
    assert events[1] == {"event": "target", "flight": 1, "t_s": 1.0, "target_ned": [7.0, 8.0, -9.0]}
    assert events[2] == {"event": "end", "flight": 1, "t_s": 1.2, "reason": "success", "duration_s": 1.2,
                         "final_distance_m": 0.4, "min_distance_m": 0.3, "reached": True}
    assert events[3]["event"] == "start" and events[3]["flight"] == 2
    # close() ends the open flight: reason shutdown, at the last sim time seen
    assert events[4]["event"] == "end" and events[4]["flight"] == 2 and events[4]["reason"] == "shutdown"
    assert events[4]["t_s"] == pytest.approx(1.4) and events[4]["duration_s"] == pytest.approx(0.2)
    assert events[4]["final_distance_m"] == pytest.approx(math.dist((1, 2, -3), (5, 5, -12)))
    scenes = decoded(msgs, "/scene")
    target_times = [lt for lt, _, d in topic(msgs, "/scene") if "7.0" in json.loads(d)["entities"][1]["texts"][0]["text"]]
    assert target_times[0] == WALL0 + 50 * STEP_US * 1000          # the marker moves at once
    entities = {e["id"]: e for e in scenes[0]["entities"]}
    assert entities["drone"]["frame_id"] == "base_link" and entities["drone"]["frame_locked"] is True
    target = entities["target"]
    assert target["frame_id"] == "map" and target["frame_locked"] is False
    sphere = target["spheres"][0]
    assert sphere["pose"]["position"] == {"x": 6.0, "y": 5.0, "z": 12.0}   # ENU of NED (5, 6, -12)
    assert sphere["size"]["x"] == pytest.approx(1.0)                       # 2 × target radius 0.5 m
    rotors = entities["drone"]["cylinders"]
    assert [(c["pose"]["position"]["x"], c["pose"]["position"]["y"]) for c in rotors] == [
        (0.25, 0.0), (0.0, -0.25), (-0.25, 0.0), (0.0, 0.25)]              # R1 front, R2 right (FLU -y), ...


def test_log_topic(rec):
    rec.log(0, "info", "armed")
    rec.log(STEP_US, "ERROR", "failsafe")
    rec.log(2 * STEP_US, 5, "fatal")
    with pytest.raises(KeyError):
        rec.log(0, "loud", "x")
    _, msgs, _ = read_all(rec.close())
    logs = decoded(msgs, "/log")
    assert [(m["level"], m["message"]) for m in logs] == [(2, "armed"), (4, "failsafe"), (5, "fatal")]
    assert all(m["name"] == "sitl" for m in logs)


def test_metadata_config_and_run(rec):
    fly(rec, 1)
    _, _, meta = read_all(rec.close())
    assert json.loads(meta["config"]["vehicle"]) == {"arm_length_m": 0.25, "mass_kg": 1.5}
    assert json.loads(meta["config"]["sim"]) == {"lockstep": True}
    run = meta["run"]
    assert run["instance"] == "3" and run["wall_start_ns"] == str(WALL0)
    assert run["start_utc"] == "2025-12-06T05:46:40.123+00:00"
    assert run["lockstep"] == "true" and run["port"] == "14580"
    assert run["mcap"] and run["version"] and run["command_line"]
    from importlib.metadata import version        # the installed versions of what wrote the file
    names = ("mcap", "orjson", "pymavlink", "zstandard")
    assert [run[name] for name in names] == [version(name) for name in names]
    assert (float(run["origin_lat_deg"]), float(run["origin_lon_deg"]), float(run["origin_alt_m"])) == ORIGIN


def test_config_of_dataclasses(tmp_path):
    params = load_vehicle_params()
    r = Recorder(tmp_path, "dc", {"vehicle": params, "sim": PhysicsSettings()}, WALL0)
    r.state(0, state(0))
    _, msgs, meta = read_all(r.close())
    assert json.loads(meta["config"]["vehicle"])["mass_kg"] == params.mass_kg
    assert json.loads(meta["config"]["sim"])["control_period_ms"] == PhysicsSettings().control_period_ms
    drone = next(e for e in decoded(msgs, "/scene")[0]["entities"] if e["id"] == "drone")
    assert drone["cylinders"][0]["pose"]["position"]["x"] == params.arm_length_m     # R1 drawn at +L


def test_mavlink_channels_per_peer_keep_the_wire_bytes(rec):
    rec.mavlink_in(0, b"\xfd\x01a")                                # sender unknown
    rec.mavlink_out(0, b"\xfd\x02b", ("127.0.0.1", 14551))
    rec.mavlink_out(0, b"\xfd\x03c", "10.0.0.2:14550")
    rec.mavlink_out(STEP_US, bytearray(b"\xfd\x04d"), ("127.0.0.1", 14551))
    with open(rec.close(), "rb") as f:
        out = [(c.metadata["peer"], m.data) for _, c, m in make_reader(f).iter_messages(topics=["/mavlink/out"])]
        f.seek(0)
        inn = [(c.metadata["peer"], m.data) for _, c, m in make_reader(f).iter_messages(topics=["/mavlink/in"])]
    assert out == [("127.0.0.1:14551", b"\xfd\x02b"), ("10.0.0.2:14550", b"\xfd\x03c"),
                   ("127.0.0.1:14551", b"\xfd\x04d")]
    assert inn == [("", b"\xfd\x01a")]


def test_nan_never_produces_invalid_json(rec):
    rec.flight_start(0, 1, (0, 0, -10), 0.0, (5, 5, -12))
    rec.state(STEP_US, state(STEP_US, x=math.nan, c_T=math.inf, T_N=-math.inf))
    rec.state(2 * STEP_US, state(2 * STEP_US, psi=math.nan))
    rec.state(3 * STEP_US, state(3 * STEP_US))
    rec.flight_end(3 * STEP_US, 1, "diverged", math.nan, math.inf, False)
    _, msgs, _ = read_all(rec.close())
    states = decoded(msgs, "/vehicle/state")                       # strict parse: NaN/Infinity raise
    assert states[0]["x"] is None and states[0]["c_T"] is None and states[0]["T_N"] is None
    assert states[0]["distance_to_target_m"] is None
    end = decoded(msgs, "/flight")[-1]
    assert end["final_distance_m"] is None and end["min_distance_m"] is None
    tf_times = [lt for lt, _, _ in topic(msgs, "/tf")]              # no pose for a non-finite state
    assert WALL0 + STEP_US * 1000 not in tf_times and WALL0 + 2 * STEP_US * 1000 not in tf_times
    assert WALL0 + 3 * STEP_US * 1000 in tf_times


def test_part_file_while_recording_then_rename(tmp_path):
    r = Recorder(tmp_path, "live", {}, WALL0, flush_period_s=0.0)
    part, final = tmp_path / "live.mcap.part", tmp_path / "live.mcap"
    assert part.exists() and not final.exists() and r.path == part
    assert LogFile(part).truncated and LogFile(part).metadata.keys() == {"config", "run"}   # flushed at start
    r.flight_start(0, 1, (0, 0, -10), 0.0, (5, 5, -12))
    fly(r, 20)
    r.poll()                                                        # flush_period 0: every poll flushes
    live = LogFile(part)
    assert live.truncated and live.message_counts["/vehicle/state"] == 20
    assert r.close() == final and final.exists() and not part.exists() and r.path == final
    assert r.close() == final                                       # idempotent
    r.state(10**7, state(10**7))                                    # after close: ignored, no error
    r.log(10**7, "info", "late")
    assert LogFile(final).indexed and LogFile(final).message_counts["/vehicle/state"] == 20


def test_poll_flushes_on_the_wall_clock(tmp_path):
    r = Recorder(tmp_path, "poll", {}, WALL0, flush_period_s=0.2)
    fly(r, 5)
    r.poll()                                                        # too early: stays in memory
    assert "/vehicle/state" not in LogFile(r.path).message_counts
    time.sleep(0.25)
    r.poll()
    assert LogFile(r.path).message_counts["/vehicle/state"] == 5
    r.close()


def test_make_run_name(tmp_path):
    ns = 1_765_000_000 * 10**9                                      # 2025-12-06 05:46:40 UTC
    assert make_run_name(0, ns) == "sitl-20251206-054640-i0"
    assert make_run_name(2, ns + 999_999_999) == "sitl-20251206-054640-i2"
    first = make_run_name(1, ns, tmp_path)
    Recorder(tmp_path, first, {}, ns).close()
    second = make_run_name(1, ns, tmp_path)
    r = Recorder(tmp_path, second, {}, ns)                          # still open: its .part takes the name too
    third = make_run_name(1, ns, tmp_path)
    r.close()
    later = make_run_name(1, ns + 10**9, tmp_path)
    assert (first, second, third) == ("sitl-20251206-054640-i1", "sitl-20251206-054640-i1_2",
                                      "sitl-20251206-054640-i1_3")
    names = [f"{n}.mcap" for n in (later, third, first, second)]
    assert sorted(names) == [f"{n}.mcap" for n in (first, second, third, later)]   # sorted = started order


def test_unwritable_log_dir_is_a_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(RecorderError, match=str(blocker / "logs")):
        Recorder(blocker / "logs", "run", {}, WALL0)
    Recorder(tmp_path, "taken", {}, WALL0).close()
    with pytest.raises(RecorderError, match="taken.mcap"):
        Recorder(tmp_path, "taken", {}, WALL0)                      # never overwrites a recording


CHILD_PRELUDE = textwrap.dedent("""
    import json, math, os, sys, time
    from sitl.recorder import Recorder
    FIELDS = {fields!r}
    def state(i):
        d = {{k: i * 0.001 + j for j, k in enumerate(FIELDS)}}
        d.update(x=0.01 * i, y=0.0, z=-10.0, theta=0.0, phi=0.0, psi=0.0, armed=1, on_ground=0, crashed=0, saturated=0)
        return d
""").format(fields=FIELDS)


def test_write_failure_mid_run_stops_recording_not_the_vehicle(tmp_path, processes):
    # RLIMIT_FSIZE: the kernel refuses writes past 256 KiB with EFBIG (SIGXFSZ ignored), as a full disk would.
    child = CHILD_PRELUDE + textwrap.dedent("""
        import resource, signal
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (256 * 1024, 256 * 1024))
        rec = Recorder(sys.argv[1], "full", {}, 1_765_000_000 * 10**9, chunk_size=32 * 1024)
        rec.flight_start(0, 1, (0, 0, -10), 0.0, (5, 5, -12))
        failed_at = None
        for i in range(1, 20001):
            rec.state(i * 20000, state(i))
            rec.mavlink_in(i * 20000, b"x" * 40, "p")
            rec.poll()
            if rec.failed and failed_at is None:
                failed_at = i
        rec.close()
        print(json.dumps({"steps": i, "failed_at": failed_at, "failure": rec.failure, "path": str(rec.close())}))
    """)
    script = tmp_path / "child.py"
    script.write_text(child)
    out = processes.run(sys.executable, script, tmp_path)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["steps"] == 20000 and result["failed_at"] is not None     # the loop ran to its end
    assert "File too large" in result["failure"] and "full.mcap.part" in result["failure"]
    assert "recording to" in out.stderr and "stopped" in out.stderr           # logged
    assert result["path"].endswith("full.mcap.part")                          # left for recovery
    log = LogFile(result["path"])
    assert log.truncated and 0 < log.message_counts["/vehicle/state"] < result["failed_at"]
    assert os.path.getsize(result["path"]) <= 256 * 1024


def test_disk_full_at_start_is_a_clear_error(tmp_path, processes):
    child = textwrap.dedent("""
        import resource, signal, sys
        from sitl.recorder import Recorder, RecorderError
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (2048, 2048))     # too small for schemas and metadata
        try:
            Recorder(sys.argv[1], "tiny", {}, 1_765_000_000 * 10**9)
        except RecorderError as e:
            print(e)
    """)
    script = tmp_path / "child.py"
    script.write_text(child)
    out = processes.run(sys.executable, script, tmp_path)
    assert out.returncode == 0, out.stderr
    assert "cannot record to" in out.stdout and "tiny.mcap.part" in out.stdout and "File too large" in out.stdout
    assert not (tmp_path / "tiny.mcap.part").exists()


def test_kill_9_loses_at_most_the_flush_period_and_recovers(tmp_path, processes):
    child = CHILD_PRELUDE + textwrap.dedent("""
        rec = Recorder(sys.argv[1], "killed", {"sim": {"x": 1}}, 1_765_000_000 * 10**9, flush_period_s=0.5)
        rec.flight_start(0, 1, (0, 0, -10), 0.0, (5, 5, -12))
        i = 0
        while True:                        # ~1000 steps per wall second until killed
            i += 1
            rec.state(i * 20000, state(i))
            rec.poll()
            if i % 10 == 0:
                print(i, time.monotonic(), flush=True)
            time.sleep(0.001)
    """)
    script = tmp_path / "child.py"
    script.write_text(child)
    proc = processes.start(sys.executable, script, tmp_path, stdout=subprocess.PIPE, text=True)
    progress = []
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            step, t = line.split()
            progress.append((int(step), float(t)))
            if progress[-1][1] - progress[0][1] >= 2.0:               # 2 s of recording, several flushes
                break
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(timeout=10)
    t_kill = progress[-1][1]
    part = tmp_path / "killed.mcap.part"
    assert part.exists() and not (tmp_path / "killed.mcap").exists()
    log = LogFile(part)
    assert log.truncated and log.stop_reason
    steps = [round(m.value["x"] * 100) for m in log.messages("/vehicle/state")]
    assert steps == list(range(1, len(steps) + 1))                  # a gapless prefix
    written_at = max(t for s, t in progress if s <= steps[-1])      # wall time the last salvaged step was written
    assert t_kill - written_at <= 0.5 + 0.3                          # lost ≤ flush period (+ scheduling slack)
    assert [f.outcome for f in log.flights()] == ["truncated"]
    assert log.metadata["config"] == {"sim": '{"x":1}'}

    fixed = tmp_path / "killed.mcap"
    result = recover(part, fixed)
    assert result.truncated and result.messages == sum(log.message_counts.values())
    with open(fixed, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary.statistics.message_count == result.messages
        assert len(summary.chunk_indexes) >= 1
        assert {m.name for m in reader.iter_metadata()} == {"config", "run"}
        assert len(list(reader.iter_messages(topics=["/vehicle/state"]))) == len(steps)


def test_file_structure_indexes_and_crcs(rec):
    """What Foxglove's indexed reader relies on: chunk indexes, message indexes, statistics, summary CRC."""
    rec.flight_start(0, 1, (0, 0, -10), 0.0, (5, 5, -12))
    fly(rec, 3000)
    path = rec.close()
    data = path.read_bytes()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert len(summary.chunk_indexes) >= 2
    counts = {}
    for ci in summary.chunk_indexes:
        chunk_rec = next(StreamReader(_At(data, ci.chunk_start_offset), skip_magic=True, emit_chunks=True).records)
        assert isinstance(chunk_rec, Chunk) and ci.chunk_length == 9 + _record_length(data, ci.chunk_start_offset)
        assert chunk_rec.compression == "zstd" and ci.compressed_size == len(chunk_rec.data)
        raw = zstandard.decompress(chunk_rec.data, max_output_size=chunk_rec.uncompressed_size)
        assert zlib.crc32(raw) == chunk_rec.uncompressed_crc and len(raw) == ci.uncompressed_size
        by_offset = {}                                 # offset in the uncompressed chunk -> record
        pos = 0
        for r in breakup_chunk(chunk_rec, validate_crc=True):
            by_offset[pos] = r
            pos += 9 + _record_length(raw, pos)
        assert pos == len(raw)
        times = [r.log_time for r in by_offset.values()]
        assert (ci.message_start_time, ci.message_end_time) == (min(times), max(times))
        for cid, offset in ci.message_index_offsets.items():
            index = next(StreamReader(_At(data, offset), skip_magic=True).records)
            assert isinstance(index, MessageIndex) and index.channel_id == cid
            for log_time, msg_offset in index.records:
                m = by_offset[msg_offset]
                assert isinstance(m, Message) and m.channel_id == cid and m.log_time == log_time
            counts[cid] = counts.get(cid, 0) + len(index.records)
        assert sum(len(next(StreamReader(_At(data, o), skip_magic=True).records).records)
                   for o in ci.message_index_offsets.values()) == len(by_offset)
    assert counts == summary.statistics.channel_message_counts
    footer = next(StreamReader(_At(data, len(data) - 8 - 29), skip_magic=True).records)
    assert isinstance(footer, Footer)
    head = data[footer.summary_start:len(data) - 8 - 4]
    assert zlib.crc32(head) == footer.summary_crc


class _At:
    """A read-only stream over ``data`` from ``offset`` (to parse one record in place)."""

    def __init__(self, data: bytes, offset: int):
        self._data, self._pos = data, offset

    def read(self, n: int) -> bytes:
        out = self._data[self._pos:self._pos + n]
        self._pos += len(out)
        return out


def _record_length(data: bytes, offset: int) -> int:
    return struct.unpack_from("<Q", data, offset + 1)[0]
