"""Recording rotation (issue 10 §2): a new file every N MB or minutes, each finished and indexed on its own,
flights split across files said so in both, the set read back in order (sitl.recorder.reader, log-info, log-replay)."""
from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from conftest import BIN
from sitl import wire
from sitl.recorder import Recorder
from sitl.recorder.reader import LogFile, LogSet, open_recording, run_files, run_name_of

WALL0 = 1_800_000_000_000_000_000
STEP_US = 20_000


def fly(rec: Recorder, first: int, last: int) -> None:
    for i in range(first, last + 1):
        t = i * STEP_US
        rec.mavlink_in(t, b"\xfd\x09in%d" % i, ("127.0.0.1", 14551))
        rec.state(t, {"t_s": t / 1e6, "x": 0.0, "y": 0.0, "z": -10.0 - i * 1e-3, "theta": 0.0, "phi": 0.0, "psi": 0.0})
        rec.mavlink_out(t, b"\xfd\x09out%d" % i, ("127.0.0.1", 14551))
        if i % 200 == 0:
            rec.poll()


def indexed_alone(path: Path) -> bool:
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        n = sum(1 for _ in reader.iter_messages())
    return summary is not None and summary.statistics.message_count == n > 0


@pytest.mark.parametrize("writer", ["lean", "mcap"])
def test_rotation_by_size_finishes_each_file_and_splits_flights_in_both(tmp_path, writer):
    rec = Recorder(tmp_path, "sitl-20300101-000000-i0", {}, WALL0, rotate_mb=0.15, chunk_size=16 * 1024,
                   writer=writer)
    rec.flight_start(0, 1, (0, 0, -10), 0.0, (0, 0, -20))
    fly(rec, 1, 3000)
    rec.flight_end(3000 * STEP_US, 1, "reset", 1.0, 0.5, False)
    rec.flight_start(3000 * STEP_US, 2, (1, 1, -10), 0.5, (0, 0, -20))
    fly(rec, 3001, 6000)
    rec.close()
    files = sorted(tmp_path.iterdir())
    assert len(files) >= 4 and not any(f.name.endswith(".part") for f in files)
    assert files[0].name == "sitl-20300101-000000-i0.mcap" and files[1].name == "sitl-20300101-000000-i0.p0002.mcap"
    assert [run_name_of(f) for f in files] == [("sitl-20300101-000000-i0", i + 1) for i in range(len(files))]
    assert all(indexed_alone(f) for f in files)                       # each one finished on its own
    assert run_files(files[2]) == files
    logs = [LogFile(f) for f in files]
    for i, (a, b) in enumerate(zip(logs, logs[1:])):
        assert a.metadata["continuation"] == {"next_file": files[i + 1].name}
        assert b.metadata["run"]["previous_file"] == files[i].name and b.metadata["run"]["part"] == str(i + 2)
        split = [f.flight for f in a.flights() if f.outcome == "split"]
        continued = [f.flight for f in b.flights() if f.continued]
        assert split == continued and len(split) == 1                 # a flight open at every rotation here
    whole = LogSet(files)
    assert whole.message_counts["/vehicle/state"] == 6000 and whole.message_counts["/mavlink/in"] == 6000
    assert [m.value["z"] for m in whole.messages("/vehicle/state")] == [-10.0 - i * 1e-3 for i in range(1, 6001)]
    flights = whole.flights()
    assert [(f.flight, f.outcome, f.start_t_s, f.end_t_s) for f in flights] == [
        (1, "reset", 0.0, 60.0), (2, "shutdown", 60.0, 120.0)]
    assert flights[1].start_ned == (1.0, 1.0, -10.0) and flights[1].yaw_rad == 0.5
    assert isinstance(open_recording(files[1]), LogSet)


def test_rotation_by_time_and_no_flight_open(tmp_path):
    rec = Recorder(tmp_path, "run", {}, WALL0, rotate_minutes=0.2 / 60)     # 0.2 s of wall clock
    fly(rec, 1, 10)
    time.sleep(0.25)
    rec.poll()
    fly(rec, 11, 20)
    rec.close()
    files = sorted(tmp_path.iterdir())
    assert [f.name for f in files] == ["run.mcap", "run.p0002.mcap"]
    assert [f.flights() for f in map(LogFile, files)] == [[], []]          # nothing to split
    assert LogSet(files).message_counts["/vehicle/state"] == 20


def test_bad_rotation_settings_are_errors(tmp_path):
    with pytest.raises(ValueError, match="rotate_mb"):
        Recorder(tmp_path, "run", {}, WALL0, rotate_mb=0)
    with pytest.raises(ValueError, match="writer"):
        Recorder(tmp_path, "run", {}, WALL0, writer="fast")


def test_sitl_run_rotates_and_the_tools_read_the_set(sitl, tmp_path):
    cfg = tmp_path / "rotate.yaml"
    cfg.write_text("sim:\n  log_rotate_mb: 0.05\n")
    v = sitl("--lockstep", "--config", str(cfg))
    link = v.link()
    link.send(wire.encode_reset(link.mav, (0.0, 0.0, -20.0), 0.0))
    t = link.wait("LOCAL_POSITION_NED", 2.0, lambda m: True).time_boot_ms
    steps = 0
    for _ in range(2):
        end = time.monotonic() + 1.5                # housekeeping (every 0.1 s) rotates when due
        while time.monotonic() < end:
            link.send(wire.encode_coefficients(link.mav, t, 0.0, 0.0, 0.0))
            t = link.wait("LOCAL_POSITION_NED", 2.0, lambda m, t=t: m.time_boot_ms == t + 20).time_boot_ms
            steps += 1
    assert v.stop() == 0
    files = sorted(v.log_dir.glob("*.mcap"))
    assert len(files) >= 3 and not list(v.log_dir.glob("*.part")) and run_files(files[0]) == files
    whole = LogSet(files)
    assert whole.message_counts["/vehicle/state"] == steps + 1          # every step and the reset
    assert [(f.flight, f.outcome) for f in whole.flights()] == [(1, "shutdown")]
    info = subprocess.run([str(BIN / "log-info"), str(v.log_dir)], capture_output=True, text=True, timeout=60)
    assert info.returncode == 0 and f"rotated: {len(files)} files" in info.stdout
    assert info.stdout.count("[flight recording") == 1                  # one run, not one block per file
    tlog = tmp_path / "all.tlog"
    rp = subprocess.run([str(BIN / "log-replay"), str(files[1]), "--tlog", str(tlog)], capture_output=True,
                        text=True, timeout=60)
    assert rp.returncode == 0, rp.stderr
    from gcs_tools.replay import split_frames
    peer = rp.stderr.split("(peer ")[1].split(")")[0]
    frames = sum(len(split_frames(m.data)) for m in whole.messages(["/mavlink/in", "/mavlink/out"])
                 if m.channel_metadata.get("peer", "") in (peer, "" if m.topic == "/mavlink/in" else peer))
    assert f"{frames} frames" in rp.stderr                              # every part's datagrams, not one file's
