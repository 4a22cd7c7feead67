"""`sitl-run --vehicles N` (DESIGN §3 "Many vehicles in one process") over the real link.

A plain pymavlink client steps 64 vehicles with one datagram of 64 commands a round; each vehicle's
recorded states are bit-identical to a one-vehicle sitl-run flying the same reset and commands; bad
messages in a batch are counted by cause and change nothing; every vehicle is a whole vehicle.
"""
from __future__ import annotations

import math
import random

import pytest

from sitl import wire
from sitl.recorder.reader import LogFile

pytestmark = pytest.mark.integration

N = 64
STEPS = 40


def _heartbeats(link, n: int, timeout: float = 10.0) -> set[int]:
    """The sysids heard in HEARTBEATs until ``n`` are found (bounded)."""
    found: set[int] = set()
    import time
    end = time.monotonic() + timeout
    while len(found) < n and time.monotonic() < end:
        link.heartbeat()
        for m in link.collect(0.3):
            if m.get_type() == "HEARTBEAT":
                found.add(m.get_srcSystem())
    return found


def _replies(link, want: dict[int, int], timeout: float = 5.0) -> dict[int, dict]:
    """Lockstep replies: for each sysid in ``want`` (sysid -> stamp ms), its three state messages stamped so."""
    import time
    got: dict[int, dict] = {s: {} for s in want}
    end = time.monotonic() + timeout
    names = ("LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION")
    while time.monotonic() < end and any(len(g) < 3 for g in got.values()):
        for m in link.recv(0.1):
            s = m.get_srcSystem()
            if s in want and m.get_type() in names and m.time_boot_ms == want[s]:
                got[s][m.get_type()] = m
    missing = {s: sorted(set(names) - set(g)) for s, g in got.items() if len(g) < 3}
    assert not missing, f"no lockstep reply from {missing}"
    return got


STALE = 0xFFFFFFFF          # a stamp no vehicle's sim time has: the vehicle answers with its state, no step


def _sim_time(link, sysid: int) -> int:
    link.send(wire.encode_coefficients(link.mav, STALE, 0.0, 0.0, 0.0, target=(sysid, 1)))
    return link.wait("LOCAL_POSITION_NED", 3.0, lambda m: m.get_srcSystem() == sysid).time_boot_ms


def _commands(seed: int, n: int, steps: int) -> list[list[tuple[float, float, float]]]:
    rng = random.Random(seed)
    return [[(rng.uniform(-0.6, 0.9), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3)) for _ in range(n)]
            for _ in range(steps)]


def _starts(n: int):
    rng = random.Random(7)
    return [((rng.uniform(-8, 8), rng.uniform(-8, 8), -rng.uniform(3, 15)), rng.uniform(-3, 3),
             (rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-2, 2)), rng.uniform(-0.5, 0.5),
             rng.uniform(-0.5, 0.5)) for _ in range(n)]


def _states(log_dir, name_part: str) -> list[dict]:
    files = sorted(p for p in log_dir.glob("*.mcap") if name_part in p.name)
    assert len(files) == 1, (name_part, [p.name for p in log_dir.glob("*")])
    return [m.value for m in LogFile(files[0]).messages(["/vehicle/state"])]


def _fly(link, sysids: list[int], starts, commands) -> None:
    """Reset (in motion) each vehicle, then STEPS rounds: one datagram with every vehicle's command."""
    mav = link.mav
    for sysid, (start, yaw, vel, phi, theta) in zip(sysids, starts):
        link.send(wire.encode_reset(mav, start, yaw, (0.0, 0.0, -10.0), target=(sysid, 1)))
        assert link.wait("COMMAND_ACK", 3.0, lambda m, s=sysid: m.get_srcSystem() == s).result == 0
        link.send(wire.encode_reset_motion(mav, vel, phi, theta, 0.3, -0.2, target=(sysid, 1)))
        assert link.wait("COMMAND_ACK", 3.0, lambda m, s=sysid: m.get_srcSystem() == s).result == 0
    link.drain()
    stamps = {s: _sim_time(link, s) for s in sysids}
    for round_cmds in commands:
        link.send(b"".join(wire.encode_coefficients(mav, stamps[s], *c, target=(s, 1))
                           for s, c in zip(sysids, round_cmds)))
        stamps = {s: t + 20 for s, t in stamps.items()}
        _replies(link, stamps)


def test_64_vehicles_one_datagram_a_round_bit_identical_to_one_vehicle_alone(sitl):
    fleet = sitl("--lockstep", "--vehicles", str(N))
    link = fleet.link()
    assert _heartbeats(link, N) == set(range(1, N + 1))
    starts, commands = _starts(N), _commands(11, N, STEPS)
    _fly(link, list(range(1, N + 1)), starts, commands)
    assert fleet.stop() == 0
    assert "64 vehicles" in fleet.stderr() and f"{N * STEPS} lockstep steps" in fleet.stderr()
    for k in (1, 2, 33, 64):                 # a few of them flown again, each alone
        alone = sitl("--lockstep")
        one = alone.link()
        _fly(one, [1], [starts[k - 1]], [[c[k - 1]] for c in commands])
        assert alone.stop() == 0
        mine = _states(fleet.log_dir, f"-s{k:03d}")
        theirs = _states(alone.log_dir, "-i0")
        assert len(mine) == len(theirs) == STEPS + 1          # the flight's start and every step
        keys = ("t_s", "x", "y", "z", "u", "v", "w", "theta", "phi", "psi", "P", "Q", "R", "omega1", "c_T")
        for a, b in zip(mine, theirs):
            assert [a[key] for key in keys] == [b[key] for key in keys]


def test_a_bad_message_in_a_batch_changes_nothing_and_the_others_step(sitl):
    fleet = sitl("--lockstep", "--vehicles", str(N), "--no-record")
    link = fleet.link()
    assert len(_heartbeats(link, N)) == N
    mav = link.mav
    for s in range(1, N + 1):
        link.send(wire.encode_reset(mav, (0.0, 0.0, -10.0), 0.0, target=(s, 1)))
        link.wait("COMMAND_ACK", 3.0, lambda m, s=s: m.get_srcSystem() == s)
    link.drain()
    t0 = _sim_time(link, 1)
    assert all(_sim_time(link, s) == t0 for s in range(2, N + 1))
    frames = [wire.encode_coefficients(mav, t0, 0.2, 0.0, 0.0, target=(s, 1)) for s in range(1, N + 1)]
    bad = bytearray(frames[9])
    bad[14] ^= 0xFF                                              # vehicle 10: a payload byte flipped (CRC fails)
    frames[9] = bytes(bad)
    frames[20] = wire.frame_v2(wire.mavlink2.MAVLink_set_attitude_target_message,
                               (t0, 1.0, 0.0, 0.0, 0.0, math.nan, 0.0, 0.0, 0.6, 21, 1, wire.COEFFICIENT_TYPE_MASK),
                               200, 255, 190)                     # vehicle 21: NaN c_Mx
    link.send(b"".join(frames))
    stepped = {s: t0 + 20 for s in range(1, N + 1) if s not in (10, 21)}
    _replies(link, stepped)
    assert _sim_time(link, 10) == _sim_time(link, 21) == t0      # their sim time did not move
    assert fleet.stop() == 0
    err = fleet.stderr()
    assert f"{N - 2} lockstep steps" in err and "malformed 1" in err and "rejected 1," in err, err[-800:]


def test_every_vehicle_is_a_whole_vehicle(sitl):
    """Own parameters, commands by target_system (0: all), a control message to 'every vehicle' refused."""
    fleet = sitl("--lockstep", "--vehicles", "3", "--sysid", "7")
    link = fleet.link()
    assert _heartbeats(link, 3) == {7, 8, 9}
    mav = link.mav
    link.send(wire.encode_param_read(mav, "VEH_MASS", target=(8, 1)))
    pv = link.wait("PARAM_VALUE", 3.0)
    assert pv.get_srcSystem() == 8 and pv.param_id == "VEH_MASS"
    link.send(mav.command_long_encode(0, 0, wire.CMD_REQUEST_MESSAGE, 0,
                                      wire.message_id("AUTOPILOT_VERSION"), 0, 0, 0, 0, 0, 0).pack(mav))
    acks = {m.get_srcSystem() for m in link.collect(1.0) if m.get_type() == "COMMAND_ACK"}
    assert acks == {7, 8, 9}                                     # target 0: every vehicle answers
    link.send(wire.encode_reset(mav, (1.0, 2.0, -5.0), 0.0, target=(9, 1)))
    assert link.wait("COMMAND_ACK", 3.0, lambda m: m.get_srcSystem() == 9).result == 0
    pos = link.wait("LOCAL_POSITION_NED", 3.0, lambda m: m.get_srcSystem() == 9)
    assert (pos.x, pos.y, pos.z) == (1.0, 2.0, -5.0)
    link.drain()
    link.send(wire.encode_coefficients(mav, pos.time_boot_ms, 0.0, 0.0, 0.0, target=(0, 1)))
    assert not [m for m in link.collect(0.5) if m.get_type() == "LOCAL_POSITION_NED"
                and m.time_boot_ms > pos.time_boot_ms]             # nobody stepped
    link.send(wire.encode_coefficients(mav, pos.time_boot_ms, 0.0, 0.0, 0.0, target=(9, 1)))
    assert link.wait("LOCAL_POSITION_NED", 3.0, lambda m: m.get_srcSystem() == 9
                     and m.time_boot_ms == pos.time_boot_ms + 20)
    assert fleet.stop() == 0
    assert "other target 1" in fleet.stderr()
    names = sorted(p.name for p in fleet.log_dir.glob("*.mcap"))
    assert [n[-10:] for n in names] == ["-s007.mcap", "-s008.mcap", "-s009.mcap"]
    flights = LogFile(next(fleet.log_dir.glob("*-s009.mcap"))).flights()
    assert len(flights) == 1


MAVSDK_WATCH = r"""
import json, sys, time
from mavsdk import Mavsdk, Configuration, ComponentType
from mavsdk.plugins.telemetry import Telemetry
port, want, n, seconds = (int(a) for a in sys.argv[1:5])
m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
m.add_any_connection(f"udpout://127.0.0.1:{port}")
end = time.monotonic() + 20
while len(m.get_systems()) < n and time.monotonic() < end:
    time.sleep(0.1)
system = next((s for s in m.get_systems() if s.get_system_id() == want), None)
if system is None:
    print(json.dumps({"error": f"systems {[s.get_system_id() for s in m.get_systems()]}"})); sys.exit(1)
tel = Telemetry(system)
seen = []
tel.subscribe_position_velocity_ned(lambda v, ud=None: seen.append([v.position.north_m, v.position.east_m,
                                                                    v.position.down_m]))
print(json.dumps({"systems": sorted(s.get_system_id() for s in m.get_systems())}), flush=True)
time.sleep(seconds)
print(json.dumps({"pvn": seen}), flush=True)
"""


def test_mavsdk_and_mavproxy_watch_one_vehicle_of_a_fleet(sitl, tmp_path):
    """MAVSDK picks system 3 of four and MAVProxy --target-system 3 follows it while a pilot flies it."""
    import json
    import shutil
    import subprocess
    import sys
    import time
    from pathlib import Path
    fleet = sitl("--lockstep", "--vehicles", "4", "--no-record")
    script = tmp_path / "watch.py"
    script.write_text(MAVSDK_WATCH)
    client = subprocess.Popen([sys.executable, str(script), str(fleet.port), "3", "4", "4"], stdout=subprocess.PIPE,
                              stderr=subprocess.DEVNULL, text=True)
    mavproxy = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))
    out = open(tmp_path / "mavproxy.out", "w")
    proxy = subprocess.Popen([sys.executable, mavproxy, f"--master=udpout:127.0.0.1:{fleet.port}", "--no-state",
                              "--target-system=3"], stdin=subprocess.PIPE, stdout=out, stderr=subprocess.STDOUT,
                             text=True, cwd=tmp_path)
    try:
        assert json.loads(client.stdout.readline()) == {"systems": [1, 2, 3, 4]}
        link = fleet.link()
        link.send(wire.encode_reset(link.mav, (4.0, -2.0, -8.0), 0.0, target=(3, 1)))
        t = link.wait("LOCAL_POSITION_NED", 3.0, lambda m: m.get_srcSystem() == 3).time_boot_ms
        for _ in range(60):                                   # climb for 1.2 s, paced so the streams see it
            link.send(wire.encode_coefficients(link.mav, t, 0.3, 0.0, 0.0, target=(3, 1)))
            lp = link.wait("LOCAL_POSITION_NED", 3.0, lambda m: m.get_srcSystem() == 3 and m.time_boot_ms == t + 20)
            t = lp.time_boot_ms
            time.sleep(0.02)
        result = json.loads(client.stdout.readline())
        assert client.wait(20) == 0
        assert result["pvn"][-1] == pytest.approx([lp.x, lp.y, lp.z], abs=1e-4)      # vehicle 3's paused state
        time.sleep(1.5)
        proxy.stdin.write("status LOCAL_POSITION_NED\n")
        proxy.stdin.flush()
        text = lambda: (tmp_path / "mavproxy.out").read_text()
        end = time.monotonic() + 15
        while "LOCAL_POSITION_NED {" not in text() and time.monotonic() < end:
            time.sleep(0.2)
        import re
        pos = re.findall(r"LOCAL_POSITION_NED \{time_boot_ms : (\d+), x : (\S+), y : (\S+), z : (\S+),", text())
        assert pos and [float(p) for p in pos[-1][1:]] == pytest.approx([lp.x, lp.y, lp.z], abs=1e-4), text()[-2000:]
    finally:
        for p in (client, proxy):
            if p.poll() is None:
                p.kill()
                p.wait(5)
        out.close()


def test_a_rounds_replies_come_back_in_one_datagram_on_loopback(sitl):
    """The replies to a datagram of N commands from a loopback peer come in one datagram (no MTU on
    loopback: wire.RUN_REPLY_DATAGRAM), every vehicle's three states in it; what else the fleet sends
    (streams, heartbeats) stays within wire.MAX_DATAGRAM, for ground stations that read 2 kB at most."""
    import socket
    import time
    fleet = sitl("--lockstep", "--vehicles", str(N))
    link = fleet.link()
    assert _heartbeats(link, N) == set(range(1, N + 1))
    sysids = list(range(1, N + 1))
    _fly(link, sysids, _starts(N), _commands(3, N, 2))          # armed, flying, and every stamp known
    stamps = {s: _sim_time(link, s) for s in sysids}
    link.drain()
    link.send(b"".join(wire.encode_coefficients(link.mav, stamps[s], 0.6, 0.0, 0.0, target=(s, 1)) for s in sysids))
    want = {s: t + 20 for s, t in stamps.items()}
    replies, others, seen = [], [], set()
    end = time.monotonic() + 5.0
    while len(seen) < 3 * N and time.monotonic() < end:
        link.sock.settimeout(0.5)
        try:
            data = link.sock.recv(65535)
        except socket.timeout:
            continue
        msgs = [m for m in wire.parse_datagram(link.mav, data) if m.get_type() != "BAD_DATA"]
        stepped = {(m.get_srcSystem(), m.get_type()) for m in msgs
                   if m.get_type() in ("LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION")
                   and m.time_boot_ms == want[m.get_srcSystem()]}
        (replies if stepped else others).append(data)
        seen |= stepped
    assert len(seen) == 3 * N                                    # every vehicle's three states, stepped
    assert len(replies) == 1, f"the round's replies came in {len(replies)} datagrams"
    assert wire.MAX_DATAGRAM < len(replies[0]) <= wire.RUN_REPLY_DATAGRAM
    time.sleep(1.2)                                              # a second of streams and heartbeats
    while True:
        link.sock.settimeout(0.05)
        try:
            others.append(link.sock.recv(65535))
        except socket.timeout:
            break
    assert others and max(map(len, others)) <= wire.MAX_DATAGRAM
    assert fleet.stop() == 0
