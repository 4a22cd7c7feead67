"""bench/soak.py on a small scale (issue 5), run as the bench it is: its flatness verdict on synthetic
series (``--judge``), and a short real soak that loses nothing, leaks nothing and never stalls.

The real run is the whole mechanism in about 12 s: sitl-run --lockstep recording, the pilot at full
speed with resets, gcs-watch attached, the flood; every check of the soak must pass. The accounting
checks hold exactly. The rate checks are bounded for a shared 2-core machine, where the other jobs'
load moves the rates between 1 s windows: measured there (load 2.4-2.6), the step rate moved 9, 14
and 116 % between the first and last third of a 6 s run (and 849 -> 3,572 steps/s between two
windows once), the vehicle's CPU per step 8-19 %, the watcher's rate 1-13 %. So the step rate may
move 4x (a stall, 0 steps in a window, still fails), the vehicle's cost per step and the watcher's
rate 60 %; the drift criterion itself is checked at the soak's own 15 % on the series above.
"""
from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import pytest

SOAK = Path(__file__).resolve().parents[1] / "bench" / "soak.py"
RATE_CHECKS = ("step rate flat", "vehicle CPU per step flat", "watcher rate flat")
RSS_CHECKS = ("vehicle RSS flat", "watcher RSS flat", "pilot RSS flat")


@dataclasses.dataclass
class Verdict:
    returncode: int
    failed: set
    passed: set
    output: str


@pytest.fixture
def judge(processes, tmp_path):
    """``judge(rss=, rate=, cpu=, n=, *limits)``: bench/soak.py --judge on a series of ``n`` samples
    (RSS, steps/s and vehicle CPU per step given per sample, the rest constant)."""
    def run(*limits, rss=None, rate=None, cpu=None, n: int = 12) -> Verdict:
        rss, rate, cpu = rss or [40.0] * n, rate or [3000.0] * n, cpu or [170.0] * n
        samples = [{"t_s": 10.0 * (i + 1), "vehicle_rss_mb": rss[i], "watcher_rss_mb": 27.0, "pilot_rss_mb": 33.0,
                    "steps_per_s": rate[i], "vehicle_cpu_us_per_step": cpu[i], "watcher_msgs_per_s": 140.0,
                    "recording_mb": 10.0 * i, "load": 2.0} for i in range(n)]
        path = tmp_path / "series.json"
        path.write_text(json.dumps({"samples": samples}))
        r = processes.run(sys.executable, SOAK, "--judge", path, "--max-rss-growth-mb", 10, *limits)
        lines = r.stdout.splitlines()
        return Verdict(r.returncode, {ln.split(":")[0][6:] for ln in lines if ln.startswith("FAIL  ")},
                       {ln.split(":")[0][6:] for ln in lines if ln.startswith("PASS  ")}, r.stdout + r.stderr)
    return run


def test_the_verdict_passes_flat_series_and_fails_each_drift_alone(judge):
    noisy = [3000.0 + (200.0 if i % 2 else -200.0) for i in range(12)]
    v = judge("--max-rate-drift", 0.15, rate=noisy)
    assert (v.returncode, v.failed, v.passed) == (0, set(), set(RSS_CHECKS + RATE_CHECKS)), v.output
    leak = [40.0 + 1.5 * i for i in range(12)]                 # 1.5 MB per sample: +12 MB first -> last third
    v = judge("--max-rate-drift", 0.15, rss=leak)
    assert (v.returncode, v.failed) == (1, {"vehicle RSS flat"}), v.output
    slowing = [3000.0 * (1 - 0.03 * i) for i in range(12)]    # -27 % first -> last third
    v = judge("--max-rate-drift", 0.15, rate=slowing)
    assert (v.returncode, v.failed) == (1, {"step rate flat"}), v.output
    costlier = [170.0 * (1 + 0.03 * i) for i in range(12)]     # the vehicle's cost per step grows 27 %
    v = judge("--max-rate-drift", 0.15, cpu=costlier)
    assert (v.returncode, v.failed) == (1, {"vehicle CPU per step flat"}), v.output


def test_the_step_rate_has_its_own_limit_and_a_stall_fails_any(judge):
    slowing = [3000.0 * (1 - 0.03 * i) for i in range(12)]
    v = judge("--max-rate-drift", 0.15, "--max-step-rate-drift", 0.5, rate=slowing, cpu=[170.0 * (1 + 0.03 * i)
                                                                                           for i in range(12)])
    assert (v.returncode, v.failed) == (1, {"vehicle CPU per step flat"}), v.output   # 27 % < 50 %, not < 15 %
    stalled = [3000.0] * 11 + [0.0]                            # one window without a step
    v = judge("--max-rate-drift", 0.9, "--max-step-rate-drift", 4.0, rate=stalled)
    assert (v.returncode, v.failed) == (1, {"step rate flat"}), v.output


def test_too_few_samples_or_no_soak_output_is_no_verdict(judge, processes, tmp_path):
    v = judge(n=2)
    assert (v.returncode, v.failed, v.passed) == (1, {"flatness"}, set()), v.output
    (tmp_path / "other.json").write_text('{"steps": 3}')
    r = processes.run(sys.executable, SOAK, "--judge", tmp_path / "other.json")
    assert r.returncode == 2 and "not a soak's --json output" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.timeout(120)
def test_short_soak_loses_nothing_leaks_nothing_never_stalls(processes, tmp_path):
    out = tmp_path / "soak.json"
    proc = processes.run(sys.executable, SOAK, "--duration", 6, "--sample-every", 1, "--warmup", 1,
                         "--flood-rate", 200, "--max-rss-growth-mb", 5, "--max-rate-drift", 0.6,
                         "--max-step-rate-drift", 4.0, "--json", out, timeout=100)
    assert out.exists(), proc.stdout + proc.stderr
    r = json.loads(out.read_text())
    assert [c for c in r["checks"] if not c["ok"]] == [] and r["passed"], proc.stdout
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert {c["name"] for c in r["checks"]} == {
        "vehicle stopped on SIGINT", "recording finished", "split flights say so in both files",
        "every step recorded", "every flight recorded", "every datagram recorded", "recording ends at the last step",
        "flood counted by cause", "watcher saw every flight start", *RSS_CHECKS, *RATE_CHECKS}
    assert len(r["samples"]) == 6
    assert min(s["steps_per_s"] for s in r["samples"]) > 100                   # never stalled ...
    assert min(s["watcher_msgs_per_s"] for s in r["samples"]) > 50             # ... nor starved the watcher (~140/s)
    assert r["pilot"]["steps"] > 2000 and r["pilot"]["resets"] >= 4            # several episodes at full speed
    assert sum(r["flood"]["sent"].values()) >= 1000                            # ~200/s for ~7 s, all counted
    assert r["recording"]["message_counts"]["/vehicle/state"] == r["pilot"]["steps"] + r["pilot"]["resets"]
