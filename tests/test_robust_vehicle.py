"""The vehicle under bad input (issue 5): garbage, corrupt and foreign frames, floods, many peers, signing."""
from __future__ import annotations

import hashlib
import math
import random
import re
import signal
import socket
import threading
import time

import pytest

from sitl import wire
from sitl.recorder.reader import LogFile
from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2

PASSPHRASE = "robust test key"
KEY = hashlib.sha256(PASSPHRASE.encode()).digest()


def finite_state(msgs) -> bool:
    for m in msgs:
        if m.get_type() == "LOCAL_POSITION_NED":
            vals = (m.x, m.y, m.z, m.vx, m.vy, m.vz)
        elif m.get_type() == "ATTITUDE":
            vals = (m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed)
        else:
            continue
        if not all(math.isfinite(v) for v in vals):
            return False
    return True


def send_paced(sock, addr, datagrams, burst=100):
    """Send in bursts so the vehicle's socket buffer never overflows (the counts stay exact)."""
    for i, d in enumerate(datagrams):
        sock.sendto(d, addr)
        if i % burst == burst - 1:
            time.sleep(0.02)


def bad_datagrams(rng: random.Random):
    mav = mavlink2.MAVLink(None, 200, 1)
    good = wire.encode_coefficients(mav, 0, 0.0, 0.0, 0.0)
    garbage = [bytes([rng.randrange(0, 0xFD)]) + rng.randbytes(rng.randrange(0, 60)) for _ in range(300)]
    truncated = [good[:rng.randrange(1, len(good) - 1)] for _ in range(200)]
    corrupt = []
    for _ in range(200):
        f = bytearray(wire.encode_arm(mav, True))
        f[rng.randrange(10, len(f))] ^= 1 << rng.randrange(8)          # one bit in payload or CRC
        corrupt.append(bytes(f))
    m1 = mavlink1.MAVLink(None, 200, 1)
    v1 = [m1.command_long_encode(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0).pack(m1) for _ in range(100)]   # disarm
    unknown = []
    for _ in range(100):
        f = bytearray(mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav))
        f[7:10] = rng.randrange(50000, 60000).to_bytes(3, "little")
        unknown.append(bytes(f))
    return garbage + truncated + corrupt, v1 + unknown


def test_malformed_input_is_dropped_counted_and_the_vehicle_keeps_flying(sitl):
    v = sitl("--lockstep", "--no-record")
    pilot, watcher = v.link(), v.link()
    pilot.send(wire.encode_reset(pilot.mav, (0, 0, -10), 0.0))
    t = pilot.wait("LOCAL_POSITION_NED", 1.0).time_boot_ms
    bad, foreign = bad_datagrams(random.Random(3))
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    watcher.drain()
    send_paced(attacker, ("127.0.0.1", v.port), bad + foreign)
    seen = watcher.collect(1.0)
    kinds = {m.get_type() for m in seen}
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "SYS_STATUS"} <= kinds        # still streaming
    st = watcher.wait("SYS_STATUS", 2.0)
    assert st.errors_count1 == len(bad)                                       # malformed
    assert st.errors_count2 == len(foreign)                                   # MAVLink 1 + unknown ids
    assert st.errors_comm == len(bad) + len(foreign)
    assert wire.decode_heartbeat(watcher.wait("HEARTBEAT", 1.5)).armed        # the v1 disarms did nothing
    pilot.drain()
    pilot.send(wire.encode_coefficients(pilot.mav, t, 0.1, 0.0, 0.0))        # and it still steps
    lp = pilot.wait("LOCAL_POSITION_NED", 1.0, lambda m: m.time_boot_ms == t + 20)
    assert finite_state([lp])
    attacker.close()
    assert v.stop(signal.SIGINT) == 0
    assert f"dropped {len(bad) + len(foreign)} (malformed {len(bad)}, mavlink1 100, unknown id 100" in v.stderr()


def test_a_flood_does_not_stop_the_streams(sitl):
    v = sitl("--no-record")
    watcher = v.link()
    stop = threading.Event()
    sent = [0]

    def flood():
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        mav = mavlink2.MAVLink(None, 201, 1)
        frames = [wire.encode_param_read(mav, "VEH_MASS"), mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav),
                  wire.encode_coefficients(mav, 0, math.nan, 0, 0), bytes(40)]
        while not stop.is_set():
            for f in frames:
                try:
                    s.sendto(f, ("127.0.0.1", v.port))
                    sent[0] += 1
                except OSError:
                    pass
        s.close()

    th = threading.Thread(target=flood, daemon=True)
    th.start()
    try:
        time.sleep(0.3)
        watcher.drain()
        msgs = watcher.collect(2.0)
    finally:
        stop.set()
        th.join(5)
    n = sum(m.get_type() == "LOCAL_POSITION_NED" for m in msgs)
    assert sent[0] > 2000 and n >= 20                                          # >= 10 Hz under the flood
    assert any(m.get_type() == "HEARTBEAT" for m in msgs)
    st = watcher.wait("SYS_STATUS", 2.0)
    assert st.errors_count3 > 0 and st.errors_count1 > 0                      # NaN commands, garbage


def test_peers_beyond_the_limit_are_refused(sitl, tmp_path):
    cfg = tmp_path / "peers.yaml"
    cfg.write_text("sim:\n  max_peers: 4\n")                 # the launcher's start-up probe is one
    v = sitl("--config", str(cfg), "--no-record")
    links = [v.link(wait=False) for _ in range(6)]
    for lk in links:
        lk.heartbeat()
    time.sleep(0.3)
    served = sum(bool(lk.collect(0.3)) for lk in links)
    assert served == 3
    v.stop()
    summary = v.stderr().strip().splitlines()[-1]
    assert "peers joined 4 " in summary and int(re.search(r"refused (\d+);", summary).group(1)) >= 3


def test_random_commands_and_resets_never_produce_nan(sitl):
    v = sitl("--lockstep", "--no-record")
    link = v.link()
    rng = random.Random(11)
    weird = [math.nan, math.inf, -math.inf, 1e30, -1e30, 1.0000001, -2.0, 0.0, 0.5, -1.0, 1.0]
    link.send(wire.encode_reset(link.mav, (0, 0, -10), 0.0))
    t = link.wait("LOCAL_POSITION_NED", 1.0).time_boot_ms
    msgs = []
    for i in range(300):
        if i % 37 == 0:
            start = [rng.choice(weird + [-5.0]) for _ in range(3)]
            link.send(link.mav.command_long_encode(1, 1, 31010, 0, *start, rng.choice(weird),
                                                   *(rng.choice(weird) for _ in range(3))).pack(link.mav))
        thrust, pitch, roll = (rng.choice(weird) for _ in range(3))
        link.send(link.mav.set_attitude_target_encode(t, 1, 1, 132, [1, 0, 0, 0], roll, pitch, 0, thrust).pack(link.mav))
        got = link.collect(0.01)
        msgs += got
        lps = [m.time_boot_ms for m in got if m.get_type() == "LOCAL_POSITION_NED"]
        if lps:
            t = max(lps)
    msgs += link.collect(0.2)
    assert finite_state(msgs) and sum(m.get_type() == "LOCAL_POSITION_NED" for m in msgs) > 100


# -- signing ---------------------------------------------------------------------------------

def signed_mav(key: bytes = KEY) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, 255, 190)
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = key, True, 1
    mav.signing.timestamp = wire.signing_timestamp_now()
    return mav


@pytest.fixture
def signed_vehicle(sitl, tmp_path):
    keyfile = tmp_path / "key.txt"
    keyfile.write_text(PASSPHRASE + "\n")
    return sitl("--lockstep", "--signing-key", str(keyfile))                   # recording on


def test_signing_guards_state_changes_but_not_reading(signed_vehicle):
    v = signed_vehicle
    watcher = v.link()                                                         # no key: reads telemetry
    assert {"HEARTBEAT", "LOCAL_POSITION_NED"} <= {m.get_type() for m in watcher.collect(1.2)}
    watcher.send(wire.encode_param_read(watcher.mav, "VEH_MASS"))
    assert watcher.wait("PARAM_VALUE", 1.0).param_id == "VEH_MASS"
    assert watcher.command(wire.CMD_REQUEST_MESSAGE, 148).result == wire.Result.ACCEPTED
    assert watcher.command(wire.CMD_ARM_DISARM, 1).result == wire.Result.DENIED
    assert "unsigned" in wire.decode_statustext(watcher.wait("STATUSTEXT", 1.0))
    watcher.send(wire.encode_reset(watcher.mav, (0, 0, -10), 0.0))
    assert watcher.wait("COMMAND_ACK", 1.0).result == wire.Result.DENIED
    watcher.send(watcher.mav.param_set_encode(1, 1, b"SIM_TGT_RADIUS", 3.0, 9).pack(watcher.mav))
    assert watcher.wait("PARAM_VALUE", 1.0).param_value == 0.5                # unchanged
    st = watcher.wait("SYS_STATUS", 1.5)
    assert st.errors_count4 >= 3

    pilot = v.link()
    pilot.mav = signed_mav()
    reset = wire.encode_reset(pilot.mav, (0, 0, -10), 0.0)
    pilot.send(reset)
    ack = pilot.wait("COMMAND_ACK", 1.0)
    assert ack.result == wire.Result.ACCEPTED
    check = mavlink2.MAVLink(None)
    check.signing.secret_key = KEY
    assert check.decode(bytearray(ack.get_msgbuf())).get_signed()              # the vehicle signs too
    t = pilot.wait("LOCAL_POSITION_NED", 1.0).time_boot_ms
    pilot.send(wire.encode_coefficients(pilot.mav, t, 0.5, 0, 0))
    assert pilot.wait("LOCAL_POSITION_NED", 1.0, lambda m: m.time_boot_ms == t + 20)
    pilot.drain()
    pilot.send(reset)                                                          # a replay: dropped
    assert not [m for m in pilot.collect(0.4) if m.get_type() == "COMMAND_ACK"]
    pilot.send(pilot.mav.setup_signing_encode(1, 1, [7] * 32, 0).pack(pilot.mav))
    assert any("SETUP_SIGNING refused" in wire.decode_statustext(m)
               for m in pilot.collect(0.4) if m.get_type() == "STATUSTEXT")


def test_recordings_hold_no_key_and_no_signature(signed_vehicle):
    v = signed_vehicle
    pilot = v.link()
    pilot.mav = signed_mav()
    pilot.send(pilot.mav.setup_signing_encode(1, 1, list(KEY), 0).pack(pilot.mav))
    pilot.send(wire.encode_reset(pilot.mav, (0, 0, -10), 0.0))
    t = pilot.wait("LOCAL_POSITION_NED", 1.0).time_boot_ms
    for _ in range(20):
        pilot.send(wire.encode_coefficients(pilot.mav, t, 0.0, 0, 0))
        t = pilot.wait("LOCAL_POSITION_NED", 1.0, lambda m: m.time_boot_ms == t + 20).time_boot_ms
    assert v.stop() == 0
    (path,) = v.log_dir.glob("*.mcap")
    log = LogFile(path)
    frames = 0
    for m in log.messages(["/mavlink/in", "/mavlink/out"]):
        assert KEY not in m.data
        for msg in mavlink2.MAVLink(None).parse_buffer(m.data) or []:
            assert msg.get_type() != "BAD_DATA" and msg._header.incompat_flags == 0
            frames += 1
    assert frames > 40


def test_sigusr1_prints_every_threads_stack_and_the_vehicle_flies_on(sitl):
    v = sitl("--lockstep", "--no-record")
    link = v.link()
    v.proc.send_signal(signal.SIGUSR1)
    end = time.monotonic() + 10
    while "Current thread" not in v.stderr() and time.monotonic() < end:
        time.sleep(0.05)
    err = v.stderr()
    assert "Current thread" in err and "sitl/endpoint.py" in err, err     # the main loop's frames
    link.send(wire.encode_reset(link.mav, (0.0, 0.0, -10.0), 0.0, (1.0, 0.0, -10.0)))
    link.wait("COMMAND_ACK", 5.0, lambda m: m.command == wire.MAV_CMD_RESET)
    assert v.stop() == 0


def test_exit_handlers_that_hang_do_not_keep_a_process_alive(processes):
    """sitl.launch.exit_without_teardown with a bound (sitl-run's exit): a handler that never
    returns is left behind with a warning, the status is kept; handlers that return all run."""
    import sys

    script = ("import atexit, sys, time\n"
              "from sitl.launch import exit_without_teardown\n"
              "atexit.register(lambda: print('quick ran', flush=True))\n"     # runs last (LIFO)
              "atexit.register(lambda: time.sleep(60) if sys.argv[1] == 'hang' else None)\n"
              "exit_without_teardown(7, 1.0)\n")
    for mode in ("hang", "quick"):
        t0 = time.monotonic()
        r = processes.run(sys.executable, "-c", script, mode, timeout=30)
        took = time.monotonic() - t0
        assert r.returncode == 7, r
        if mode == "hang":
            assert 0.9 < took < 10 and "exit handlers still running after 1 s" in r.stderr, (took, r)
            assert "quick ran" not in r.stdout
        else:
            assert "quick ran" in r.stdout and r.stderr == "", r


def test_the_fork_server_answers_a_bad_request_with_an_error_and_ends_with_its_input(tmp_path, processes, free_port):
    """sitl/forks.py (what --spawn N uses): a line it cannot read gets {"error": ...}; a bad sitl-run
    command line forks a vehicle that ends with status 2 and says why in its log; a good one runs
    until the server's input ends, then is stopped (SIGTERM: status 0, recording finished)."""
    import json
    import subprocess
    import sys

    bad, good = tmp_path / "bad.log", tmp_path / "good.log"
    server = processes.start(sys.executable, "-m", "sitl.forks", stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    server.stdin.write("not json\n" + json.dumps({"argv": ["--port", "-5"], "stderr": str(bad)}) + "\n"
                       + json.dumps({"argv": ["--lockstep", "--port", str(free_port()), "--log-dir", str(tmp_path)],
                                     "stderr": str(good)}) + "\n")
    server.stdin.flush()
    end = time.monotonic() + 30
    while "sitl-run: udp" not in (good.read_text() if good.exists() else "") and time.monotonic() < end:
        time.sleep(0.02)
    out, err = server.communicate(timeout=30)      # its input ends: the running vehicle is stopped
    said = [json.loads(line) for line in out.splitlines()]
    assert server.returncode == 0 and err == "", (out, err)
    assert "bad request 'not json'" in said[0]["error"]
    pids = [s["pid"] for s in said if "pid" in s]
    exits = {s["exited"]: s["status"] for s in said if "exited" in s}
    assert len(pids) == 2 and exits == {pids[0]: 2, pids[1]: 0}, said
    assert "sitl-run: error: --port" in bad.read_text()
    assert "stopped: ran" in good.read_text() and len(list(tmp_path.glob("sitl-*.mcap"))) == 1
