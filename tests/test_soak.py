"""bench/soak.py on a small scale (issue 5): the flatness verdict, and a short real soak that loses nothing.

The real run is the whole mechanism in about 12 s: sitl-run --lockstep recording, the pilot at full
speed with resets, gcs-watch attached, the flood; every accounting check must hold exactly, and no
memory may grow. The rate-drift checks are left to the long soak: on a shared 2-core machine 1 s windows
vary up to 4x with the other jobs' load (measured: 849 then 3,572 steps/s), so here the rates must
only never stall; the drift criterion itself is tested on series above.
"""
from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

SOAK_PATH = Path(__file__).resolve().parents[1] / "bench" / "soak.py"
_spec = importlib.util.spec_from_file_location("soak", SOAK_PATH)
soak = sys.modules["soak"] = importlib.util.module_from_spec(_spec)   # dataclasses look it up
_spec.loader.exec_module(soak)


def series(rss=None, rate=None, cpu=None, n: int = 12) -> list:
    rss = rss or [40.0] * n
    rate = rate or [3000.0] * n
    cpu = cpu or [170.0] * n
    return [soak.Sample(t_s=10.0 * (i + 1), vehicle_rss_mb=rss[i], watcher_rss_mb=27.0, pilot_rss_mb=33.0,
                        steps_per_s=rate[i], vehicle_cpu_us_per_step=cpu[i], watcher_msgs_per_s=140.0,
                        recording_mb=10.0 * i, load=2.0) for i in range(n)]


RATE_CHECKS = {"step rate flat", "vehicle CPU per step flat", "watcher rate flat"}


def failed(checks) -> set[str]:
    return {c.name for c in checks if not c.ok}


def test_flat_series_pass():
    noisy = [3000.0 + (200.0 if i % 2 else -200.0) for i in range(12)]
    assert failed(soak.flatness_checks(series(rate=noisy), 10.0, 0.15)) == set()


def test_a_leak_fails_the_rss_check():
    leak = [40.0 + 1.5 * i for i in range(12)]                 # 1.5 MB per sample: +12 MB first -> last third
    assert failed(soak.flatness_checks(series(rss=leak), 10.0, 0.15)) == {"vehicle RSS flat"}


def test_a_slowing_pilot_fails_the_rate_check():
    slowing = [3000.0 * (1 - 0.03 * i) for i in range(12)]    # -27 % first -> last third
    assert failed(soak.flatness_checks(series(rate=slowing), 10.0, 0.15)) == {"step rate flat"}
    costlier = [170.0 * (1 + 0.03 * i) for i in range(12)]     # the vehicle's cost per step grows 27 %
    assert failed(soak.flatness_checks(series(cpu=costlier), 10.0, 0.15)) == {"vehicle CPU per step flat"}
    stalled = [3000.0] * 11 + [0.0]
    assert "step rate flat" in failed(soak.flatness_checks(series(rate=stalled), 10.0, 0.9))


def test_too_few_samples_is_no_verdict():
    assert failed(soak.flatness_checks(series(n=2), 10.0, 0.15)) == {"flatness"}


@pytest.mark.timeout(90)
def test_short_soak_loses_nothing_leaks_nothing_never_stalls(processes, tmp_path):
    out = tmp_path / "soak.json"
    proc = processes.run(sys.executable, SOAK_PATH, "--duration", 6, "--sample-every", 1, "--warmup", 1,
                         "--flood-rate", 200, "--max-rss-growth-mb", 5, "--json", out, timeout=80)
    assert proc.returncode in (0, 1) and out.exists(), proc.stdout + proc.stderr     # 1: a check failed
    r = json.loads(out.read_text())
    bad = [c for c in r["checks"] if not c["ok"] and c["name"] not in RATE_CHECKS]
    assert not bad, proc.stdout
    names = {c["name"] for c in r["checks"]}
    assert {"every step recorded", "every datagram recorded", "flood counted by cause",
            "watcher saw every flight start", "vehicle RSS flat", "pilot RSS flat", "watcher RSS flat"} <= names
    assert len(r["samples"]) == 6
    assert min(s["steps_per_s"] for s in r["samples"]) > 100                   # never stalled ...
    assert min(s["watcher_msgs_per_s"] for s in r["samples"]) > 50             # ... nor starved the watcher (~140/s)
    assert r["pilot"]["steps"] > 2000 and r["pilot"]["resets"] >= 4            # several episodes at full speed
    assert sum(r["flood"]["sent"].values()) >= 1000                            # ~200/s for ~7 s, all counted
    assert r["recording"]["message_counts"]["/vehicle/state"] == r["pilot"]["steps"] + r["pilot"]["resets"]
