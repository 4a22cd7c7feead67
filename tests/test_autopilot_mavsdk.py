"""Issue 25's acceptance script: MAVSDK 4.1.0 (the native binding, in its own process) against a
real-time ``sitl-run`` with no other options. It reads the flight mode by name, arms, takes off to
5 m, goes 10 m north (goto_location) and arrives within 1 m, uploads a 3-waypoint mission, starts
it and sees it finished, streams offboard velocity 1.5 m/s east for 4 s (4-8 m east), lands and
disarms; every step bounded in time. The per-step times are printed (pytest -s) for the report."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.integration

SCRIPT = r'''
import json, math, sys, time
from mavsdk import Mavsdk, Configuration, ComponentType
from mavsdk.plugins.telemetry import Telemetry, FlightMode
from mavsdk.plugins.action import Action
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
from mavsdk.plugins.offboard import Offboard, VelocityNedYaw

R_EARTH = 6378137.0
port = int(sys.argv[1])
out = {"times": {}}


def until(name, cond, bound_s, t0=None):
    """Wait for cond() (polled every 50 ms) until bound_s after t0 (now if None, else when the step's
    calls began); the step's time goes in out["times"]."""
    t0 = time.monotonic() if t0 is None else t0
    while not cond():
        if time.monotonic() - t0 > bound_s:
            out["failed"] = f"{name}: not within {bound_s} s"
            print(json.dumps(out), flush=True)
            sys.exit(1)
        time.sleep(0.05)
    out["times"][name] = round(time.monotonic() - t0, 2)


m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
m.add_any_connection(f"udpout://127.0.0.1:{port}")
system = m.first_autopilot(10.0)
tel, act, mis, off = Telemetry(system), Action(system), Mission(system), Offboard(system)
t_all = time.monotonic()

until("flight mode by name", lambda: tel.flight_mode() != FlightMode.UNKNOWN, 3.0)
out["mode"] = tel.flight_mode().name
until("home known", lambda: tel.health().is_home_position_ok, 5.0)

t0 = time.monotonic()
act.arm()
until("arm", lambda: tel.armed(), 3.0, t0)

t0 = time.monotonic()
act.set_takeoff_altitude(5.0)
act.takeoff()
until("takeoff to 5 m", lambda: tel.position().relative_altitude_m >= 4.8, 15.0, t0)
until("hold after takeoff", lambda: tel.flight_mode() == FlightMode.HOLD, 5.0)

p = tel.position()
lat_n = p.latitude_deg + math.degrees(10.0 / R_EARTH)
start = tel.position_velocity_ned().position
t0 = time.monotonic()
act.goto_location(lat_n, p.longitude_deg, p.absolute_altitude_m, float("nan"))
def near_goal():
    q = tel.position_velocity_ned().position
    return math.dist((q.north_m, q.east_m, q.down_m), (start.north_m + 10.0, start.east_m, start.down_m)) < 1.0
until("goto 10 m north within 1 m", near_goal, 15.0, t0)
time.sleep(2.0)
q = tel.position_velocity_ned().position
out["goto_error_m"] = math.dist((q.north_m, q.east_m, q.down_m), (start.north_m + 10.0, start.east_m, start.down_m))

p = tel.position()
def wp(dn, de):
    return MissionItem(p.latitude_deg + math.degrees(dn / R_EARTH),
                       p.longitude_deg + math.degrees(de / (R_EARTH * math.cos(math.radians(p.latitude_deg)))),
                       5.0, 5.0, True, float("nan"), float("nan"), MissionItem.CameraAction.NONE, float("nan"),
                       float("nan"), float("nan"), float("nan"), float("nan"), MissionItem.VehicleAction.NONE)
t0 = time.monotonic()
mis.upload_mission(MissionPlan([wp(0.0, 10.0), wp(-10.0, 10.0), wp(-10.0, 0.0)]))
out["times"]["mission upload"] = round(time.monotonic() - t0, 2)
t0 = time.monotonic()
mis.start_mission()
until("mission finished", lambda: mis.is_mission_finished(), 40.0, t0)
out["mission_progress"] = [mis.mission_progress().current, mis.mission_progress().total]

t0 = time.monotonic()
off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
off.start()
until("offboard start", lambda: tel.flight_mode() == FlightMode.OFFBOARD, 3.0, t0)
e0 = tel.position_velocity_ned().position.east_m
off.set_velocity_ned(VelocityNedYaw(0.0, 1.5, 0.0, 0.0))
time.sleep(4.0)
out["offboard_east_m"] = tel.position_velocity_ned().position.east_m - e0
off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
time.sleep(1.0)
off.stop()

t0 = time.monotonic()
act.land()
until("land and disarm", lambda: not tel.armed(), 30.0, t0)
out["landed_state"] = tel.landed_state().name
out["times"]["total"] = round(time.monotonic() - t_all, 2)
print(json.dumps(out), flush=True)
'''


def test_mavsdk_flies_the_issue_script_against_a_plain_real_time_sitl_run(sitl, tmp_path):
    v = sitl()                                                    # no other options: real time, px4, recording
    script = tmp_path / "mavsdk_script.py"
    script.write_text(SCRIPT)
    proc = subprocess.run([sys.executable, str(script), str(v.port)], capture_output=True, text=True, timeout=180)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert lines, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    out = json.loads(lines[-1])
    print("\nMAVSDK script per-step times (s):", json.dumps(out["times"]))
    assert proc.returncode == 0 and "failed" not in out, out
    assert out["mode"] == "HOLD"                                  # by name, not UNKNOWN
    assert out["goto_error_m"] < 1.0
    assert out["mission_progress"] == [3, 3]
    assert 4.0 <= out["offboard_east_m"] <= 8.0
    assert out["landed_state"] == "ON_GROUND"
