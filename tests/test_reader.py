"""Tolerant reading of recordings (finished, truncated at any byte), flights, recover()."""
from __future__ import annotations

import io
import json
import random

import pytest
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import Writer

from sitl.recorder import Recorder
from sitl.recorder.reader import LogFile, LogFileError, recover

WALL0 = 1_765_000_000 * 10**9
STEP_US = 20_000


def state(t_us: int, x: float) -> dict:
    return {"t_s": t_us / 1e6, "x": x, "y": 0.0, "z": -10.0, "theta": 0.0, "phi": 0.0, "psi": 0.0, "armed": 1}


@pytest.fixture
def recording(tmp_path):
    """A finished recording of two ended flights and a third that close() ends; small chunks, so many."""
    r = Recorder(tmp_path, "full", {"sim": {"lockstep": True}}, WALL0, chunk_size=16 * 1024, instance=1)
    step = 0
    for flight, outcome in ((1, "success"), (2, "crash"), (3, None)):
        t = step * STEP_US
        r.flight_start(t, flight, (0.0, 0.0, -10.0), 0.1 * flight, (5.0, 0.0, -10.0))
        for _ in range(300):
            step += 1
            r.mavlink_in(step * STEP_US, b"\xfd%d" % step, ("127.0.0.1", 14551))
            r.state(step * STEP_US, state(step * STEP_US, x=step * 0.001))
        if flight == 2:
            r.target(step * STEP_US, (1.0, 2.0, -3.0))
        if outcome:
            r.flight_end(step * STEP_US, flight, outcome, 0.4, 0.3, outcome == "success")
    path = r.close()
    return path


def test_finished_file_is_read_through_its_index(recording):
    log = LogFile(recording)
    assert log.indexed and not log.truncated and log.stop_reason is None
    assert log.message_counts["/vehicle/state"] == 900 and log.message_counts["/mavlink/in"] == 900
    assert log.wall_start_ns == WALL0 and log.metadata["run"]["instance"] == "1"
    assert json.loads(log.metadata["config"]["sim"]) == {"lockstep": True}
    states = list(log.messages("/vehicle/state"))
    assert [round(m.value["x"] * 1000) for m in states] == list(range(1, 901))
    assert [log.sim_time_s(m.log_time_ns) for m in states[:2]] == [0.02, 0.04]
    assert states[0].schema_name == "quadsitl.VehicleState" and states[0].topic == "/vehicle/state"
    raw = next(log.messages(["/mavlink/in"]))
    assert raw.value is None and raw.data == b"\xfd1" and raw.channel_metadata["peer"] == "127.0.0.1:14551"
    assert "/vehicle/state" in log.topics() and "/tf" in log.topics()
    assert log.start_ns == WALL0 and log.end_ns == WALL0 + 900 * STEP_US * 1000


def test_flights_pair_start_and_end_events(recording):
    flights = LogFile(recording).flights()
    assert [(f.flight, f.outcome, f.reached) for f in flights] == [(1, "success", True), (2, "crash", False),
                                                                   (3, "shutdown", False)]
    f1, f2, _ = flights
    assert (f1.start_t_s, f1.end_t_s, f1.duration_s) == (0.0, 6.0, 6.0)
    assert f1.start_ned == (0.0, 0.0, -10.0) and f1.target_ned == (5.0, 0.0, -10.0) and f1.yaw_rad == 0.1
    assert (f1.final_distance_m, f1.min_distance_m) == (0.4, 0.3)
    assert f2.targets == [(12.0, (1.0, 2.0, -3.0))]


def test_truncated_at_any_byte_returns_exactly_the_complete_chunks(recording, tmp_path):
    data = recording.read_bytes()
    with open(recording, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        all_msgs = [(c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages(log_time_order=False)]
    chunks = sorted(summary.chunk_indexes, key=lambda ci: ci.chunk_start_offset)
    assert len(chunks) >= 10
    data_end = chunks[-1].chunk_start_offset + chunks[-1].chunk_length
    rng = random.Random(5)
    cuts = [rng.randrange(chunks[0].chunk_start_offset, data_end) for _ in range(15)]
    cuts += [ci.chunk_start_offset + ci.chunk_length for ci in chunks[:3]]     # exactly at a chunk's end
    cut_file = tmp_path / "cut.mcap.part"
    seen = set()
    for cut in cuts:
        cut_file.write_bytes(data[:cut])
        log = LogFile(cut_file)
        assert log.truncated and not log.indexed and log.stop_reason, cut
        complete = sum(_messages_in(data, ci) for ci in chunks if ci.chunk_start_offset + ci.chunk_length <= cut)
        seen.add(complete)
        got = [(m.topic, m.log_time_ns, m.data) for m in log.messages()]
        assert got == all_msgs[:complete], cut                         # a gapless prefix, nothing invented
        assert sum(log.message_counts.values()) == complete
        assert log.metadata.keys() == {"config", "run"}               # written before the first chunk
        outcomes = [f.outcome for f in log.flights()]
        assert all(o in ("success", "crash", "truncated") for o in outcomes)
        assert outcomes.count("truncated") <= 1
    assert len(seen) >= 10 and max(seen) < len(all_msgs)            # the cuts sample the whole file


def _messages_in(data: bytes, chunk_index) -> int:
    """Messages of the chunk at chunk_index.chunk_start_offset of the file ``data``."""
    stream = io.BytesIO(data[chunk_index.chunk_start_offset:chunk_index.chunk_start_offset + chunk_index.chunk_length])
    chunk = next(StreamReader(stream, skip_magic=True, emit_chunks=True).records)
    return sum(isinstance(r, Message) for r in breakup_chunk(chunk))


def test_flight_cut_before_its_end_is_truncated(recording, tmp_path):
    data = recording.read_bytes()
    log = LogFile(recording)
    end_of_flight_1 = next(m.log_time_ns for m in log.messages("/flight") if m.value["event"] == "end")
    with open(recording, "rb") as f:
        summary = make_reader(f).get_summary()
    # cut at the end of the last chunk that holds only flight 1
    cut = max(ci.chunk_start_offset + ci.chunk_length for ci in summary.chunk_indexes
              if ci.message_end_time < end_of_flight_1)
    part = tmp_path / "cut.mcap.part"
    part.write_bytes(data[:cut])
    flights = LogFile(part).flights()
    assert [(f.flight, f.outcome, f.end_t_s) for f in flights] == [(1, "truncated", None)]


def test_finished_file_without_end_event_is_unfinished(tmp_path):
    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:                 # written by the mcap library itself: schemas inside chunks
        w = Writer(f)
        w.start()
        cid = w.register_channel("/flight", "json", w.register_schema("quadsitl.FlightEvent", "jsonschema", b"{}"))
        w.add_message(cid, WALL0, json.dumps({"event": "start", "flight": 7, "t_s": 1.0, "start_ned": [0, 0, -5],
                                              "yaw_rad": 0.0, "target_ned": [1, 1, -5]}).encode(), WALL0)
        w.finish()
    log = LogFile(path)
    assert log.indexed and not log.truncated and log.wall_start_ns is None
    assert [(f.flight, f.outcome) for f in log.flights()] == [(7, "unfinished")]


def test_truncated_file_of_another_writer_is_salvaged(tmp_path):
    buf = io.BytesIO()
    w = Writer(buf, chunk_size=2048)
    w.start()
    cid = w.register_channel("/a", "json", w.register_schema("s", "jsonschema", b"{}"))
    for i in range(500):
        w.add_message(cid, i, json.dumps({"i": i}).encode(), i)
    w.finish()
    part = tmp_path / "a.mcap.part"
    part.write_bytes(buf.getvalue()[: len(buf.getvalue()) // 2])
    log = LogFile(part)
    values = [m.value["i"] for m in log.messages()]
    assert log.truncated and 0 < len(values) < 500 and values == list(range(len(values)))


def test_recover_makes_a_finished_indexed_file(recording, tmp_path):
    data = recording.read_bytes()
    part = tmp_path / "cut.mcap.part"
    part.write_bytes(data[: len(data) * 3 // 5])
    salvaged = LogFile(part)
    fixed = tmp_path / "fixed.mcap"
    result = recover(part, fixed)
    assert result.truncated and result.stop_reason
    assert result.messages == sum(salvaged.message_counts.values()) and result.metadata == 2
    with open(fixed, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary.statistics.message_count == result.messages
        assert {m.name: dict(m.metadata) for m in reader.iter_metadata()} == salvaged.metadata
        peers = {c.metadata.get("peer") for c in summary.channels.values() if c.topic == "/mavlink/in"}
        assert peers == {"127.0.0.1:14551"}
    again = LogFile(fixed)
    assert again.indexed and not again.truncated and again.message_counts == salvaged.message_counts
    assert [m.data for m in again.messages()] == [m.data for m in salvaged.messages()]
    with pytest.raises(FileExistsError):
        recover(part, fixed)                                            # never overwrites
    with pytest.raises(ValueError):
        recover(part, part)
    whole = recover(recording, tmp_path / "copy.mcap")                  # a finished source copies whole
    assert not whole.truncated and whole.messages == sum(LogFile(recording).message_counts.values())


def test_not_a_recording_is_a_clear_error(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello world, not mcap")
    with pytest.raises(LogFileError, match="junk.mcap: not an MCAP file"):
        LogFile(junk)
    with pytest.raises(LogFileError, match="missing.mcap: cannot open"):
        LogFile(tmp_path / "missing.mcap")
