"""log-replay of a real sitl-run recording: to a pymavlink listener (order, pacing, content), --serve
and --loop, the tlog export read back by pymavlink's own tlog reader and mavlogdump.py, and
--foxglove to a WebSocket client speaking the Foxglove protocol.

Expected values are read from the file with the plain `mcap` reader and split into frames with
pymavlink, independently of the tool.
"""
from __future__ import annotations

import json
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from conftest import BIN, free_udp_port
from foxglove_client import FoxgloveClient
from sitl import wire

STEPS = 100                       # 2.0 s of sim time at the 20 ms control period


def frames(data: bytes) -> list:
    mav = mavlink2.MAVLink(None)
    return [m for m in mav.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]


def gaps(msgs) -> int:
    """Places where the vehicle's (1, 1) sequence number does not step by one (a GCS counts loss there)."""
    seqs = [m.get_seq() for m in msgs if (m.get_srcSystem(), m.get_srcComponent()) == (1, 1)]
    return sum((b - a) % 256 != 1 for a, b in zip(seqs, seqs[1:]))


def content(m) -> tuple:
    d = m.to_dict()
    return (m.get_type(), m.get_srcSystem(), m.get_srcComponent(), json.dumps(d, sort_keys=True, default=str))


@pytest.fixture(scope="module")
def recording(sitl_module):
    """Flight 1 flown in lockstep by one pilot; returns (file, pilot's peer name)."""
    vehicle = sitl_module("--lockstep")
    link = vehicle.link()
    link.drain()
    link.send(wire.encode_reset(link.mav, (0.0, 0.0, -10.0), 0.0, (3.0, 1.0, -12.0)))
    link.wait("COMMAND_ACK", 2.0, lambda m: m.command == wire.MAV_CMD_RESET)
    pos = link.wait("LOCAL_POSITION_NED")
    for _ in range(STEPS):
        t = pos.time_boot_ms
        link.send(wire.encode_coefficients(link.mav, t, 0.1, 0.02, -0.02))
        pos = link.wait("LOCAL_POSITION_NED", 2.0, lambda m, t=t: m.time_boot_ms == t + 20)
    peer = f"127.0.0.1:{link.sock.getsockname()[1]}"
    assert vehicle.stop() == 0
    return next(vehicle.log_dir.glob("*.mcap")), peer


def recorded(path: Path, peer: str, topics=("/mavlink/out",)) -> list[tuple[int, str, bytes]]:
    """(log time, topic, datagram) of flight 1 to/from ``peer``, read with mcap directly."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        events = [(m.log_time, json.loads(m.data)) for _, _, m in reader.iter_messages(topics=["/flight"])]
        t0 = next(t for t, e in events if e["event"] == "start" and e["flight"] == 1)
        t1 = next(t for t, e in events if e["event"] == "end" and e["flight"] == 1)
        return [(m.log_time, ch.topic, m.data) for _, ch, m in reader.iter_messages(topics=list(topics))
                if ch.metadata.get("peer") == peer and t0 <= m.log_time <= t1]


def listen(port: int, proc: subprocess.Popen, quiet_s: float = 0.5, limit_s: float = 20.0) -> list[tuple[float, bytes]]:
    """Datagrams received on ``port`` (with arrival times) until ``proc`` ended and the port went quiet."""
    got = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))
        s.settimeout(0.05)
        end = time.monotonic() + limit_s
        last = time.monotonic()
        while time.monotonic() < end:
            try:
                data, _ = s.recvfrom(65535)
                got.append((time.monotonic(), data))
                last = time.monotonic()
            except socket.timeout:
                if proc.poll() is not None and time.monotonic() - last > quiet_s:
                    break
    return got


@pytest.mark.parametrize("speed", [1.0, 4.0])
def test_replay_to_a_listener_keeps_order_content_and_pace(recording, speed):
    path, peer = recording
    expected = recorded(path, peer)
    port = free_udp_port()
    proc = subprocess.Popen([str(BIN / "log-replay"), str(path), "--flight", "1", "--speed", str(speed),
                             "--out", f"udp:127.0.0.1:{port}"], stderr=subprocess.PIPE, text=True)
    # the listener binds at once; the replay needs a second to import, before it sends anything
    got = listen(port, proc)
    assert proc.wait(5) == 0, proc.stderr.read()

    exp_frames = [m for _, _, d in expected for m in frames(d)]
    got_frames = [m for _, d in got for m in frames(d)]
    # content and order: every recorded frame, in order; only HEARTBEATs may be added
    assert [content(m) for m in got_frames if m.get_type() != "HEARTBEAT"] == \
        [content(m) for m in exp_frames if m.get_type() != "HEARTBEAT"]
    assert sum(m.get_type() == "HEARTBEAT" for m in got_frames) >= sum(m.get_type() == "HEARTBEAT" for m in exp_frames)
    # the added heartbeats break no sequence a ground station checks for loss
    assert gaps(got_frames) <= gaps(exp_frames)
    # heartbeats at least every 1.5 s of replay, as a live vehicle's (clients time out after 3 s)
    hb = [t for t, d in got if any(m.get_type() == "HEARTBEAT" for m in frames(d))]
    assert hb and hb[0] - got[0][0] < 0.1 and max(b - a for a, b in zip(hb, hb[1:] + [got[-1][0]])) < 1.8

    # pace: the k-th LOCAL_POSITION_NED datagram arrives (t_k - t_0) / speed after the first, ±20 %
    exp_t = [t for t, _, d in expected if any(m.get_type() == "LOCAL_POSITION_NED" for m in frames(d))]
    got_t = [t for t, d in got if any(m.get_type() == "LOCAL_POSITION_NED" for m in frames(d))]
    assert len(exp_t) == len(got_t) > STEPS
    span = (exp_t[-1] - exp_t[0]) / 1e9 / speed
    assert span == pytest.approx(2.0 / speed, rel=0.05)
    assert got_t[-1] - got_t[0] == pytest.approx(span, rel=0.2)
    for te, tg in zip(exp_t, got_t):
        assert abs((tg - got_t[0]) - (te - exp_t[0]) / 1e9 / speed) < 0.2 * span


def test_tlog_is_read_back_by_pymavlink_with_the_recorded_frames_and_times(recording, tmp_path):
    path, peer = recording
    tlog = tmp_path / "flight1.tlog"
    r = subprocess.run([str(BIN / "log-replay"), str(path), "--flight", "1", "--tlog", str(tlog)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr

    expected = {}
    for t, _, d in recorded(path, peer, ("/mavlink/in", "/mavlink/out")):
        expected.setdefault(t // 1000, []).extend(content(m) for m in frames(d))
    log = mavutil.mavlink_connection(str(tlog))
    got = {}
    while (m := log.recv_match()) is not None:
        got.setdefault(round(m._timestamp * 1e6), []).append(content(m))
    assert sorted(got) == sorted(expected)                 # identical timestamps (µs)
    for t in expected:                                      # identical frames at each time
        assert sorted(got[t]) == sorted(expected[t]), t
    n_pos = sum(c[0] == "LOCAL_POSITION_NED" for v in expected.values() for c in v)
    n_cmd = sum(c[0] == "SET_ATTITUDE_TARGET" for v in expected.values() for c in v)
    assert n_pos > STEPS and n_cmd == STEPS

    dump = subprocess.run([sys.executable, str(BIN / "mavlogdump.py"), "--types", "LOCAL_POSITION_NED",
                           "--format", "csv", str(tlog)], capture_output=True, text=True, timeout=60)
    assert dump.returncode == 0, dump.stderr
    assert len([ln for ln in dump.stdout.splitlines() if ln.strip()]) == n_pos + 1    # header + rows


def test_serve_and_loop_like_a_vehicle(recording, mav_client, processes, free_port):
    path, peer = recording
    one_pass = [m for _, _, d in recorded(path, peer) for m in frames(d)]
    port = free_port()
    proc = processes.start(BIN / "log-replay", path, "--flight", 1, "--speed", 8, "--loop", "--serve", port,
                           stderr=subprocess.PIPE, text=True)
    client = mav_client(port)
    got, end, next_hb = [], time.monotonic() + 20.0, 0.0
    while time.monotonic() < end and len(got) < 700:     # past the end of one pass: ~300 frames
        if time.monotonic() >= next_hb:
            client.heartbeat()                              # a GCS peer, as with sitl-run
            next_hb = time.monotonic() + 0.5
        try:
            got += client.recv(0.2)
        except ConnectionRefusedError:                      # before log-replay has bound its port
            pass
    proc.send_signal(signal.SIGINT)
    rc = proc.wait(5)
    assert rc == 0, proc.stderr.read()
    assert len(got) >= 700
    stamps = [m.time_boot_ms for m in got if m.get_type() == "LOCAL_POSITION_NED"]
    assert any(b < a for a, b in zip(stamps, stamps[1:]))     # it started over
    assert gaps(got) <= gaps(one_pass)              # numbered on across the restart, no new gap


def test_foxglove_replay_streams_the_recorded_flight_at_its_pace(recording, tmp_path):
    path, _ = recording
    topics = ["/tf", "/vehicle/pose", "/vehicle/path", "/scene", "/vehicle/state", "/vehicle/gps", "/flight", "/log"]
    err = tmp_path / "replay.err"
    with open(err, "w") as e:
        proc = subprocess.Popen([str(BIN / "log-replay"), str(path), "--flight", "1", "--speed", "2",
                                 "--foxglove", "0"], stderr=e)
    try:
        end = time.monotonic() + 20
        while not (m := re.search(r"on (ws://[\d.]+:\d+)", err.read_text())) and time.monotonic() < end:
            assert proc.poll() is None, err.read_text()
            time.sleep(0.05)
        assert m, err.read_text()
        with FoxgloveClient(m.group(1)) as c:
            advertised = c.wait_for_topics(topics)
            c.subscribe(topics)
            got = [(msg, time.monotonic()) for msg in c.messages(timeout=20)]     # until the replay ends
        assert proc.wait(10) == 0, err.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        events = [(m.log_time, json.loads(m.data)) for _, _, m in reader.iter_messages(topics=["/flight"])]
        t0 = next(t for t, e in events if e["event"] == "start" and e["flight"] == 1)
        t1 = next(t for t, e in events if e["event"] == "end" and e["flight"] == 1)
        expected = [(ch.topic, m.log_time, m.data) for _, ch, m in reader.iter_messages(topics=topics)
                    if t0 <= m.log_time <= t1]
    schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    for topic in topics:                    # the recorded schema, every recorded message, as recorded
        assert (advertised[topic]["schemaName"], advertised[topic]["schema"].encode()) == \
               (schemas[topic].name, schemas[topic].data)
        assert [g for g, _ in got if g[0] == topic] == [x for x in expected if x[0] == topic], topic
    # the recorded pace, x2: 2 s of sim time in about 1 s
    states = [(g[1], t) for g, t in got if g[0] == "/vehicle/state"]
    span = (states[-1][0] - states[0][0]) / 1e9 / 2
    assert span == pytest.approx(1.0, rel=0.05)
    assert states[-1][1] - states[0][1] == pytest.approx(span, rel=0.2)


def test_foxglove_replay_on_a_busy_port_is_a_one_line_error(recording, processes, taken_tcp_port):
    path, _ = recording
    port = taken_tcp_port
    r = processes.tool("log-replay", path, "--foxglove", port)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and f"cannot serve Foxglove on ws://127.0.0.1:{port}" in r.stderr, r.stderr
