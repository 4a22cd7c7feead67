"""sitl-run --foxglove: the live view over the Foxglove WebSocket protocol, against a real vehicle.

A real ``sitl-run --lockstep --foxglove 0`` (recording on), a pymavlink pilot on UDP and real
WebSocket clients (tests/foxglove_client.py, written from the protocol). Expected payloads are
read from the run's own MCAP file with the plain `mcap` reader.
"""
from __future__ import annotations

import json
import re
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from conftest import sitl_command
from foxglove_client import FoxgloveClient

TOPICS = ["/tf", "/vehicle/pose", "/vehicle/path", "/scene", "/vehicle/state", "/vehicle/gps", "/flight", "/log"]
START, YAW, TARGET = (0.0, 0.0, -10.0), 0.0, (3.0, 1.0, -12.0)
STEPS = 300                                   # 6 s of sim time


def live_url(vehicle, timeout: float = 10.0) -> str:
    """The live view's address from sitl-run's start line ("live view on ws://HOST:PORT")."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = re.search(r"live view on (ws://[\d.]+:\d+)", vehicle.stderr())
        if m:
            return m.group(1)
        time.sleep(0.05)
    raise AssertionError(f"no live view line: {vehicle.stderr()}")


def command(i: int) -> tuple[float, float, float]:
    """The same pseudo-random-looking command sequence for every flight (c_T, c_My, c_Mx)."""
    return 0.15, 0.004 * ((i * 7) % 5 - 2), -0.003 * ((i * 3) % 5 - 2)


def fly(client, steps: int, at_step=None) -> list[tuple]:
    """From START, ``steps`` lockstep steps of :func:`command`; the positions and velocities replied."""
    return [(p.x, p.y, p.z, p.vx, p.vy, p.vz)
            for p in client.fly(START, YAW, TARGET, [command(i) for i in range(steps)], at_step)]


def stalled_client(url: str) -> FoxgloveClient:
    """Connected and subscribed to everything, then never reads (4 KiB receive buffer, 1 queued frame)."""
    c = FoxgloveClient(url, max_queue=1, rcvbuf=4096)
    c.wait_for_topics(TOPICS)
    c.subscribe(TOPICS)
    return c


def recorded(path: Path, topic: str) -> list[tuple[int, bytes]]:
    with open(path, "rb") as f:
        return [(m.log_time, m.data) for _, _, m in make_reader(f).iter_messages(topics=[topic])]


@pytest.fixture(scope="module")
def session(sitl_module):
    """Flight 1 unwatched; flight 2, the same reset and commands, watched by a reader subscribed to
    every topic, a second viewer that connects at step 100 and leaves at 200, and a stalled one."""
    vehicle = sitl_module("--lockstep", "--foxglove", "0")
    url = live_url(vehicle)
    link = vehicle.link()
    flight1 = fly(link, STEPS)

    reader = FoxgloveClient(url)
    advertised = reader.wait_for_topics(TOPICS)
    info = reader.server_info
    reader.subscribe(TOPICS)
    visitors = []

    def visit(i):
        if i == 50:
            visitors.append(stalled_client(url))
        elif i == 100:
            visitors.append(FoxgloveClient(url))
            visitors[-1].wait_for_topics(TOPICS)
            visitors[-1].subscribe(TOPICS)
        elif i == 200:
            visitors.pop().close()
    flight2 = fly(link, STEPS, visit)
    got = reader.collect(1.5)
    time_ns = reader.time_ns
    reader.close()
    for c in visitors:
        c.close()
    assert vehicle.stop() == 0
    (path,) = vehicle.log_dir.glob("*.mcap")
    return dict(url=url, advertised=advertised, info=info, flight1=flight1, flight2=flight2, got=got,
                time_ns=time_ns, path=path)


def test_topics_are_advertised_with_the_recordings_schemas(session):
    with open(session["path"], "rb") as f:
        summary = make_reader(f).get_summary()
    by_topic = {c.topic: (c, summary.schemas[c.schema_id]) for c in summary.channels.values()}
    for topic in TOPICS:
        adv = session["advertised"][topic]
        channel, schema = by_topic[topic]
        assert (adv["encoding"], adv["schemaName"], adv["schemaEncoding"]) == \
               (channel.message_encoding, schema.name, schema.encoding) == ("json", schema.name, "jsonschema")
        assert adv["schema"].encode() == schema.data, topic
    assert "/mavlink/in" not in session["advertised"]
    assert "time" in session["info"]["capabilities"]


def test_subscribed_messages_arrive_while_a_pilot_flies_lockstep(session):
    got = session["got"]
    counts = {t: sum(1 for m in got if m[0] == t) for t in TOPICS}
    assert all(counts[t] >= 1 for t in TOPICS), counts
    # decimated on the wall clock: a few seconds of flying at thousands of steps/s, not one per step
    assert counts["/vehicle/state"] < STEPS
    # the server's clock is the messages' log time (the recording's time line)
    assert session["time_ns"] >= max(t for _, t, _ in got)


def test_vehicle_state_payloads_equal_the_recordings(session):
    rec = dict(recorded(session["path"], "/vehicle/state"))
    live = [(t, data) for topic, t, data in session["got"] if topic == "/vehicle/state"]
    assert live
    for t, data in live:
        assert data == rec[t]                    # byte for byte, at the same log time
    fields = set(json.loads(live[-1][1]))
    assert fields == set(json.loads(next(iter(rec.values()))))
    assert {"x", "theta", "omega1", "c_T", "distance_to_target_m", "flight"} <= fields


def test_every_flight_event_and_log_line_goes_out_as_recorded(session):
    for topic in ("/flight", "/log"):
        live = [(t, data) for tp, t, data in session["got"] if tp == topic]
        rec = recorded(session["path"], topic)
        i = rec.index(live[0])
        assert rec[i:i + len(live)] == live, topic
    events = [json.loads(d)["event"] for tp, _, d in session["got"] if tp == "/flight"]
    assert events[:2] == ["end", "start"]              # flight 1 ends at flight 2's reset (same target)


def test_viewers_coming_going_and_stalling_change_nothing(session):
    assert session["flight2"] == session["flight1"]     # bit-identical lockstep states
    rows = [json.loads(d) for _, d in recorded(session["path"], "/vehicle/state")]
    per_flight = [[{k: v for k, v in r.items() if k not in ("t_s", "flight")} for r in rows if r["flight"] == n]
                  for n in (1, 2)]
    assert len(per_flight[0]) == len(per_flight[1]) == STEPS + 1       # the reset row + one per step
    assert per_flight[0] == per_flight[1]


def steps_per_s(link, steps: int) -> float:
    t0 = time.perf_counter()
    fly(link, steps)
    return steps / (time.perf_counter() - t0)


def test_a_stalled_client_does_not_slow_the_vehicle(sitl):
    vehicle = sitl("--lockstep", "--no-record", "--foxglove", "0")
    url = live_url(vehicle)
    link = vehicle.link()
    fly(link, 200)                                          # warm-up
    alone, stalled = [], []
    clients = []
    for _ in range(2):                                      # interleaved, against the machine's drift
        alone.append(steps_per_s(link, 1500))
        clients.append(stalled_client(url))
        stalled.append(steps_per_s(link, 1500))
        clients.pop().close()
    ratio = max(stalled) / max(alone)
    # the bench (bench/bench_live.py) measures the cost precisely; here: the vehicle never waits
    # for a client that does not read (a blocking server would stop it: a timeout, or a ratio ~0)
    assert ratio > 0.6, (alone, stalled)


def test_busy_port_is_a_one_line_error_and_leaves_no_recording(processes, free_port, taken_tcp_port, tmp_path):
    port = taken_tcp_port
    r = processes.run(*sitl_command(), "--port", free_port(), "--log-dir", tmp_path / "logs", "--foxglove", port)
    assert r.returncode == 1
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr, r.stderr
    assert f"cannot serve Foxglove on ws://127.0.0.1:{port}" in r.stderr
    assert not (tmp_path / "logs").exists()


def test_closing_waits_a_bounded_time_for_a_server_that_does_not_stop(caplog):
    """The foxglove server's stop waits for its clients' connections; close() gives it
    STOP_GRACE_S and goes on, so no client can keep a vehicle (or log-replay) from exiting."""
    from sitl import foxglove_server

    server = foxglove_server.LiveServer(port=0)
    real = server._server

    class SlowToStop:                    # the real server, whose stop takes longer than the grace
        def stop(self):
            time.sleep(foxglove_server.STOP_GRACE_S + 3.0)
            real.stop()

    server._server = SlowToStop()
    t0 = time.monotonic()
    server.close()
    took = time.monotonic() - t0
    assert foxglove_server.STOP_GRACE_S - 0.1 < took < foxglove_server.STOP_GRACE_S + 1.5, took
    assert "had not stopped" in caplog.text
    server.close()                       # idempotent: returns at once
    assert time.monotonic() - t0 < foxglove_server.STOP_GRACE_S + 1.5
