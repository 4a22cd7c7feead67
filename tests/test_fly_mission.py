"""``agent-fly --mission`` (agent/cli/mission.py) against real lockstep ``sitl-run`` vehicles over UDP:
the MAVSDK test's 3-waypoint mission uploaded with pymavlink and flown leg by leg by the shipped
policy, the onboard controller's legs beside (sitl/onboard.py); a long leg's sub-goals; a .plan
file uploaded first; no mission, nothing flyable and a refused item end with a clear error. And,
in process, the waypoints mapped to NED as the vehicle's modes map them."""
from __future__ import annotations

import json
import math

import pytest

from agent.cli import mission
from sitl import frames, wire
from sitl.control import load_control_gains
from sitl.mission import ItemLimits, MissionStore
from sitl.modes import Autopilot
from sitl.px4 import load_autopilot_settings
from sitl.vehicle import PhysicsSettings, load_vehicle_params

M = wire.mavlink2
ORIGIN = (47.397742, 8.545594, 488.0)           # sim.yaml's
MAVSDK_START = (10.0, 0.0, -5.0)                # where the MAVSDK test's mission starts: 10 m north, 5 m up
MAVSDK_WAYPOINTS = [(10.0, 10.0, -5.0), (0.0, 10.0, -5.0), (0.0, 0.0, -5.0)]


def item(seq, ned, command=M.MAV_CMD_NAV_WAYPOINT, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, p1=0.0):
    lat, lon, _ = frames.ned_to_geodetic(ORIGIN, ned[0], ned[1], 0.0)
    z = ORIGIN[2] - ned[2] if frame == M.MAV_FRAME_GLOBAL_INT else -ned[2]
    return wire.MissionItem(seq, frame, command, int(seq == 0), 1, p1, math.nan, 0.0, math.nan, lat, lon, z, 0)


def upload(client, items) -> int:
    """The mission protocol with pymavlink's encoders, as a ground station: MISSION_COUNT, an item per
    MISSION_REQUEST_INT, then the vehicle's MISSION_ACK result."""
    client.heartbeat()
    client.send(client.mav.mission_count_encode(1, 1, len(items), 0).pack(client.mav))
    for it in items:
        client.wait("MISSION_REQUEST_INT", 3.0, lambda m, seq=it.seq: m.seq == seq)
        client.send(client.mav.mission_item_int_encode(
            1, 1, it.seq, it.frame, it.command, it.current, 1, it.param1, it.param2, it.param3, it.param4,
            int(round(it.x * 1e7)), int(round(it.y * 1e7)), it.z, 0).pack(client.mav))
    return client.wait("MISSION_ACK", 3.0).type


def fly(processes, tmp_path, *args):
    out = tmp_path / "mission.json"
    proc = processes.module("agent.cli.fly", *args, "--json", out, timeout=120)
    return proc, (json.loads(out.read_text()) if out.exists() else None)


def test_the_policy_flies_the_mavsdk_mission_leg_by_leg_beside_the_onboard_controller(sitl, processes, tmp_path):
    v = sitl("--lockstep", "--no-record")
    assert upload(v.link(), [item(i, w) for i, w in enumerate(MAVSDK_WAYPOINTS)]) == M.MAV_MISSION_ACCEPTED
    proc, out = fly(processes, tmp_path, "--udp", v.port, "--mission", "--start", "10,0,-5")
    print(proc.stdout)
    assert proc.returncode == 0, proc.stderr
    legs = out["legs"]
    assert len(legs) == 3 and all(leg["success"] for leg in legs) and out["success"]
    for leg, w in zip(legs, MAVSDK_WAYPOINTS):
        assert math.dist(leg["target_ned"], w) < 0.01                   # the vehicle's own mapping of the items
        assert leg["subgoals"] == 0 and leg["final_distance_m"] <= 0.5
        assert leg["time_over_tmin"] >= 1.0                             # T_min bounds every leg
    assert legs[0]["start_speed_mps"] == 0.0 and legs[1]["start_speed_mps"] > 0.5   # on in motion, no reset
    assert out["time_s"] == pytest.approx(sum(leg["time_s"] for leg in legs), abs=1e-3)
    board = out["onboard"]
    assert board["end"] == "complete" and [b["seq"] for b in board["legs"]] == [0, 1, 2]
    assert all(b["time_s"] >= b["T_min_s"] for b in board["legs"])
    assert board["legs"][-1]["closest_m"] < 0.5                          # it stops at the last one
    assert "onboard s" in proc.stdout and proc.stdout.count("success") == 3


def test_a_plan_file_is_uploaded_first_and_a_long_leg_gets_sub_goals(processes, tmp_path):
    plan = {"fileType": "Plan", "version": 1, "mission": {"items": [
        {"type": "SimpleItem", "command": M.MAV_CMD_NAV_TAKEOFF, "frame": 3, "params": [0, 0, 0, None, 0, 0, 5],
         "autoContinue": True},
        {"type": "SimpleItem", "command": M.MAV_CMD_NAV_WAYPOINT, "frame": 3,
         "params": [0, 0, 0, None, ORIGIN[0], frames.ned_to_geodetic(ORIGIN, 0, 25, 0)[1], 5], "autoContinue": True},
        {"type": "SimpleItem", "command": M.MAV_CMD_NAV_LAND, "frame": 3, "params": [0, 0, 0, None, 0, 0, 0],
         "autoContinue": True}]}}
    path = tmp_path / "long.plan"
    path.write_text(json.dumps(plan))
    proc, out = fly(processes, tmp_path, "--spawn", "1", "--spawn-log-dir", tmp_path / "logs", "--mission", path)
    assert proc.returncode == 0, proc.stderr
    assert "uploaded 3 items" in proc.stderr
    assert out["mission"]["start_ned"] == pytest.approx([0.0, 0.0, -5.0], abs=1e-6)   # the takeoff item: the start
    (leg,) = out["legs"]
    assert leg["subgoals"] == 2 and leg["success"] and leg["distance_m"] == pytest.approx(25.0, abs=0.01)
    assert any("land" in n for n in out["mission"]["notes"])


@pytest.mark.parametrize("items,expected", [
    ([], "no mission on the vehicle"),
    ([item(0, (0, 0, 0), M.MAV_CMD_DO_CHANGE_SPEED), item(1, (0, 0, 0), M.MAV_CMD_NAV_RETURN_TO_LAUNCH)],
     "nothing to fly"),
])
def test_no_mission_or_nothing_to_fly_is_a_clear_error(sitl, processes, tmp_path, items, expected):
    v = sitl("--lockstep", "--no-record")
    if items:
        items = [it._replace(param2=-1.0) if it.command == M.MAV_CMD_DO_CHANGE_SPEED else it for it in items]
        assert upload(v.link(), items) == M.MAV_MISSION_ACCEPTED
    proc, out = fly(processes, tmp_path, "--udp", v.port, "--mission")
    assert proc.returncode == 1 and out is None
    assert expected in proc.stderr, proc.stderr


def test_an_item_the_vehicle_refuses_is_named(processes, tmp_path):
    path = tmp_path / "bad.waypoints"
    lat, lon, _ = frames.ned_to_geodetic(ORIGIN, 10, 0, 0)
    path.write_text(f"QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\t0\t{lat}\t{lon}\t5\t1\n"
                    f"1\t0\t3\t16\t0\t0\t0\t0\t{lat}\t{lon}\t-50\t1\n")            # below home: INVALID_PARAM7
    proc, _ = fly(processes, tmp_path, "--spawn", "1", "--spawn-log-dir", tmp_path / "logs", "--mission", path)
    assert proc.returncode == 1
    assert "refused mission item 1: MAV_MISSION_INVALID_PARAM7" in proc.stderr, proc.stderr


# -- in process ----------------------------------------------------------------------------------------

def test_waypoints_are_the_points_the_vehicle_flies_to():
    """Every frame the vehicle accepts maps to the NED point its own modes fly to (sitl.modes)."""
    ap = Autopilot(load_vehicle_params(), load_control_gains(), load_autopilot_settings(),
                   PhysicsSettings().control_period_ms / 1000, ORIGIN, MissionStore(ItemLimits(ORIGIN, 1e3, 12.0)), 1e3)
    items = [item(0, (12.5, -7.25, -6.0)), item(1, (-3.0, 40.0, -9.5), frame=M.MAV_FRAME_GLOBAL_INT),
             item(2, (1.0, 2.0, -4.0), frame=M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT),
             item(3, (5.0, 5.0, -3.0), command=M.MAV_CMD_NAV_LOITER_TIME, p1=2.0)]
    plan = mission.waypoints_of(items, ORIGIN, (0.0, 0.0, 0.0), start=(0.0, 0.0, -5.0))
    assert [w.seq for w in plan.waypoints] == [0, 1, 2, 3]
    for it, w in zip(items, plan.waypoints):
        assert w.ned == pytest.approx(ap._item_ned(it, None), abs=1e-9)
    assert plan.holds[3] == (2.0, None) and any("hold 2 s" in n for n in plan.notes)


def test_the_origin_comes_back_from_a_home_position_away_from_it():
    """vehicle_home's inversion of HOME_POSITION (home's geodetic point and its NED offset)."""
    home = (30.0, -20.0, 0.0)
    lat, lon, alt = frames.ned_to_geodetic(ORIGIN, *home)
    lat0 = lat - math.degrees(home[0] / frames.R_EARTH_M)
    lon0 = lon - math.degrees(home[1] / (frames.R_EARTH_M * math.cos(math.radians(lat0))))
    assert (lat0, lon0, alt + home[2]) == pytest.approx(ORIGIN, abs=1e-12)


def test_sub_goals_are_evenly_spaced_and_none_farther_than_the_radius():
    assert mission.subgoals((0, 0, -5), (0, 10, -5), 10.0) == []
    goals = mission.subgoals((0, 0, -5), (0, 25, -5), 10.0)
    points = [(0, 0, -5)] + goals + [(0, 25, -5)]
    assert len(goals) == 2
    steps = [math.dist(a, b) for a, b in zip(points, points[1:])]
    assert max(steps) <= 10.0 and max(steps) - min(steps) < 1e-9


def test_start_and_plan_files_are_checked(tmp_path):
    for bad in ("1,2", "a,b,c", "0,0,3", "0,nan,-1"):
        with pytest.raises(mission.MissionError, match="--start") as e:
            mission.parse_start(bad)
        assert e.value.status == 2
    path = tmp_path / "survey.plan"
    path.write_text(json.dumps({"mission": {"items": [{"type": "ComplexItem"}]}}))
    with pytest.raises(mission.MissionError, match="only SimpleItems"):
        mission.read_plan(path)
    with pytest.raises(mission.MissionError, match="No such file"):
        mission.read_plan(tmp_path / "missing.plan")


def test_the_onboard_comparison_is_the_same_flight_every_time():
    from sitl import onboard
    spec = {"start_ned": list(MAVSDK_START), "waypoints": [{"ned": list(w)} for w in MAVSDK_WAYPOINTS]}
    a, b = onboard.fly(spec), onboard.fly(spec)
    assert a == b and a["end"] == "complete" and len(a["legs"]) == 3
    t = [leg["t_s"] for leg in a["legs"]]
    assert t == sorted(t) and all(round(x / 0.02, 6) == round(x / 0.02) for x in t)   # on control periods


def test_the_example_plan_is_the_mavsdk_tests_mission():
    """examples/mavsdk_mission.plan (the report's command flies it) holds the MAVSDK test's waypoints."""
    items = mission.read_plan(mission.Path(__file__).parents[1] / "examples" / "mavsdk_mission.plan")
    plan = mission.waypoints_of(items, ORIGIN, (0.0, 0.0, 0.0), start=MAVSDK_START)
    assert [c for w in plan.waypoints for c in w.ned] == pytest.approx([c for w in MAVSDK_WAYPOINTS for c in w],
                                                                        abs=0.01)
