"""Real ground stations on the vehicle while a pymavlink pilot drives it in lockstep.

MAVProxy 1.8.75 (``--master=udpout:``, driven on stdin) and MAVSDK 4.1.0 (the native binding:
``Mavsdk(...).add_any_connection("udpout://...")``; it has no mavsdk_server) each run in their
own process; both must see the vehicle, its armed state and the pilot's current position.
"""
from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from sitl import wire

R_EARTH_M = 6378137.0


class LockstepPilot(threading.Thread):
    """Resets, flies ``steps`` commands as fast as the link allows, then leaves the state paused."""

    def __init__(self, link, start, yaw, commands, pace_s=0.005):
        super().__init__(daemon=True)
        self.link, self.start_ned, self.yaw, self.commands = link, start, yaw, commands
        self.pace_s = pace_s            # wall time between steps, so the 20 Hz streams see the flight
        self.final = None
        self.error = None

    def run(self):
        try:
            link = self.link
            link.send(wire.encode_reset(link.mav, self.start_ned, self.yaw))
            t = link.wait("LOCAL_POSITION_NED", 2.0).time_boot_ms
            for c in self.commands:
                link.send(wire.encode_coefficients(link.mav, t, *c))
                lp = link.wait("LOCAL_POSITION_NED", 2.0, lambda m: m.time_boot_ms == t + 20)
                att = link.wait("ATTITUDE", 2.0, lambda m: m.time_boot_ms == lp.time_boot_ms)
                t = lp.time_boot_ms
                time.sleep(self.pace_s)
            self.final = (wire.decode_local_position(lp), wire.decode_attitude(att))
        except Exception as e:          # reported by the test
            self.error = e


def climb_and_drift(n=150):
    # climb a little, pitch nose-down briefly (accelerates north), then hover
    return [(0.3, 0.0, 0.0)] * 30 + [(0.0, -0.02, 0.0)] * 20 + [(0.0, 0.02, 0.0)] * 20 + [(0.0, 0.0, 0.0)] * (n - 70)


# -- MAVProxy ---------------------------------------------------------------------------------

def n_params() -> int:
    """The default (px4) identity's parameter table: the vehicle's and the PX4 ones."""
    from sitl.px4 import load_autopilot_settings
    from sitl.params import Parameters
    from sitl.settings import LiveSettings, load_sim_settings
    from sitl.vehicle import load_vehicle_params
    sim = load_sim_settings()
    return len(Parameters(load_vehicle_params(), sim, LiveSettings.from_settings(sim), load_autopilot_settings()))


def test_mavproxy_sees_vehicle_armed_state_and_position(sitl, tmp_path):
    mavproxy = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))
    v = sitl("--lockstep", "--no-record")
    out = open(tmp_path / "mavproxy.out", "w")
    proc = subprocess.Popen([sys.executable, mavproxy, f"--master=udpout:127.0.0.1:{v.port}", "--no-state"],
                            stdin=subprocess.PIPE, stdout=out, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    try:
        text = lambda: (tmp_path / "mavproxy.out").read_text()
        end = time.monotonic() + 30
        received = f"Received {n_params()} parameters"            # the whole table, every one of them
        while received not in text() and time.monotonic() < end:
            time.sleep(0.2)
        assert "online system 1" in text() and received in text(), text()
        pilot = LockstepPilot(v.link(), (2.0, -1.0, -10.0), 0.3, climb_and_drift())
        pilot.start()
        pilot.join(30)
        assert pilot.error is None and pilot.final is not None, pilot.error
        lp, att = pilot.final
        time.sleep(0.5)                                         # a few 20 Hz stream ticks of the paused state
        proc.stdin.write("status HEARTBEAT\nstatus LOCAL_POSITION_NED\nstatus ATTITUDE\n")
        proc.stdin.flush()
        end = time.monotonic() + 10
        while "ATTITUDE {" not in text() and time.monotonic() < end:
            time.sleep(0.2)
        out_text = text()
        assert "ARMED" in out_text and "FLT 1 START" in out_text
        hb = re.findall(r"HEARTBEAT \{.*?base_mode : (\d+)", out_text)[-1]
        assert int(hb) & 128
        pos = re.findall(r"LOCAL_POSITION_NED \{time_boot_ms : (\d+), x : (\S+), y : (\S+), z : (\S+),", out_text)[-1]
        assert int(pos[0]) == lp.t_ms
        assert [float(p) for p in pos[1:]] == pytest.approx([lp.x, lp.y, lp.z], abs=1e-4)
        assert lp.z < -10.1 and lp.x > 2.0                                   # it did climb and drift north
        yaw = re.findall(r"ATTITUDE \{time_boot_ms : \d+, roll : \S+, pitch : \S+, yaw : (\S+),", out_text)[-1]
        assert float(yaw) == pytest.approx(att.psi, abs=1e-4)
        assert "fence breach" not in out_text and "no link" not in out_text
    finally:
        proc.stdin.close()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        out.close()


# -- MAVSDK -----------------------------------------------------------------------------------

MAVSDK_CLIENT = r"""
import json, sys, time
from mavsdk import Mavsdk, Configuration, ComponentType
from mavsdk.plugins.telemetry import Telemetry
from mavsdk.plugins.info import Info
port, seconds = int(sys.argv[1]), float(sys.argv[2])
m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
m.add_any_connection(f"udpout://127.0.0.1:{port}")
system = m.first_autopilot(10.0)
if system is None:
    print(json.dumps({"error": "no autopilot"})); sys.exit(1)
tel = Telemetry(system)
seen = {"armed": [], "pvn": [], "pos": [], "att": [], "vel": []}
tel.subscribe_armed(lambda v, ud=None: seen["armed"].append(bool(v)))
tel.subscribe_position_velocity_ned(lambda v, ud=None: seen["pvn"].append(
    [v.position.north_m, v.position.east_m, v.position.down_m,
     v.velocity.north_m_s, v.velocity.east_m_s, v.velocity.down_m_s]))
tel.subscribe_position(lambda v, ud=None: seen["pos"].append(
    [v.latitude_deg, v.longitude_deg, v.relative_altitude_m]))
tel.subscribe_attitude_euler(lambda v, ud=None: seen["att"].append([v.roll_deg, v.pitch_deg, v.yaw_deg]))
tel.subscribe_velocity_ned(lambda v, ud=None: seen["vel"].append([v.north_m_s, v.east_m_s, v.down_m_s]))
print("connected", flush=True)
time.sleep(seconds)
version = Info(system).get_version()
print(json.dumps({**seen, "health_all_ok": tel.health_all_ok(), "sysid": system.get_system_id(),
                  "sw_minor": version.flight_sw_minor}), flush=True)
"""


def test_mavsdk_sees_armed_attitude_and_position_at_once(sitl, tmp_path):
    v = sitl("--lockstep", "--no-record")
    script = tmp_path / "mavsdk_client.py"
    script.write_text(MAVSDK_CLIENT)
    client = subprocess.Popen([sys.executable, str(script), str(v.port), "5.0"], stdout=subprocess.PIPE,
                              stderr=subprocess.DEVNULL, text=True)
    try:
        assert client.stdout.readline().strip() == "connected"
        pilot = LockstepPilot(v.link(), (5.0, -3.0, -12.0), -0.7, climb_and_drift())
        pilot.start()
        pilot.join(30)
        assert pilot.error is None and pilot.final is not None, pilot.error
        result = json.loads(client.stdout.readline())
        assert client.wait(20) == 0
    finally:
        if client.poll() is None:
            client.kill()
            client.wait(5)
    lp, att = pilot.final
    assert result["sysid"] == 1 and result["health_all_ok"] and result["sw_minor"] == 1
    assert result["armed"] and result["armed"][-1] is True
    north, east, down, vn, ve, vd = result["pvn"][-1]                    # the paused final state
    assert (north, east, down) == pytest.approx((lp.x, lp.y, lp.z), abs=1e-4)
    assert (vn, ve, vd) == pytest.approx((lp.x_dot, lp.y_dot, lp.z_dot), abs=1e-4)
    assert len({tuple(p) for p in result["pvn"]}) > 3                    # it saw the flight move
    roll, pitch, yaw = result["att"][-1]
    assert (math.radians(roll), math.radians(pitch), math.radians(yaw)) == pytest.approx((att.phi, att.theta, att.psi),
                                                                                          abs=1e-4)
    lat, lon, rel_alt = result["pos"][-1]                                # GLOBAL_POSITION_INT from the origin
    origin_lat, origin_lon = 47.397742, 8.545594
    assert lat == pytest.approx(origin_lat + math.degrees(lp.x / R_EARTH_M), abs=2e-7)
    assert lon == pytest.approx(origin_lon + math.degrees(lp.y / (R_EARTH_M * math.cos(math.radians(origin_lat)))),
                                abs=2e-7)
    assert rel_alt == pytest.approx(-lp.z, abs=2e-3)
    assert result["vel"][-1] == pytest.approx([lp.x_dot, lp.y_dot, lp.z_dot], abs=0.011)    # cm/s on the wire
