"""Where the time goes: T/T_min by the target's elevation and T/T_opt against the vehicle's fastest
known flights (agent.mdp.evaluate.elevation_bands, read_optima), on hand-made episodes and in agent-fly."""
from __future__ import annotations

import json
import math

import pytest

from agent.mdp import evaluate
from agent.cli import fly
from agent.mdp.evaluate import EpisodeResult, Optima
from agent.mdp.task import load_task_config
from sitl.config import ConfigError

TASK = load_task_config()


def row(elevation_deg, success=True, time_s=3.0, T_min_s=2.0, start=None):
    """A per_episode row as agent-fly writes it (only the keys the bands read, and start_ned)."""
    return {"start_ned": list(start or (elevation_deg, 0.0, 0.0)), "elevation_deg": elevation_deg, "success": success,
            "time_s": time_s, "T_min_s": T_min_s,
            "time_over_tmin": time_s / T_min_s if success and T_min_s else None}


def test_each_episode_lands_in_its_band_with_the_edges_in_the_upper_one():
    rows = [row(-90.0, time_s=2.0), row(-75.0, time_s=3.0), row(-60.0, time_s=4.0), row(-0.5, success=False),
            row(0.0, time_s=5.0), row(89.9, time_s=2.5), row(90.0, time_s=3.5)]
    by = evaluate.elevation_bands(rows)
    bands = by["bands"]
    assert [b["elevation_deg"] for b in bands] == [[-90, -60], [-60, -30], [-30, 0], [0, 30], [30, 60], [60, 90]]
    assert [b["episodes"] for b in bands] == [2, 1, 1, 1, 0, 2]          # +90 falls in the top band
    assert [b["successes"] for b in bands] == [2, 1, 0, 1, 0, 2]
    assert [b["time_over_tmin"] for b in bands] == [1.25, 2.0, None, 2.5, None, 1.5]   # (1.0+1.5)/2, …
    assert by["all"]["episodes"] == 7 and by["all"]["successes"] == 6
    assert by["all"]["time_over_tmin"] == pytest.approx((1.0 + 1.5 + 2.0 + 2.5 + 1.25 + 1.75) / 6, abs=0, rel=1e-15)
    assert by["optimal"] is None and all(b["optimal_known"] == 0 and b["time_over_optimal"] is None for b in bands)
    assert [b["episodes"] for b in evaluate.elevation_bands(rows, bins=2)["bands"]] == [4, 3]
    with pytest.raises(ValueError):
        evaluate.elevation_bands(rows, bins=0)


def test_the_all_column_is_table_1s_mean_over_tmin():
    results = [EpisodeResult(start, 0.3, t, ok, "success" if ok else "timeout", T_min, 0.0, 10)
               for start, t, ok, T_min in [((0.0, 0.0, -20.0), 4.2, True, 3.1), ((10.0, 0.0, -30.0), 9.7, True, 5.3),
                                           ((0.0, 10.0, -30.0), 30.0, False, 5.3), ((0.0, 0.0, -40.0), 3.3, True, 2.9)]]
    rows = evaluate.episode_rows(results, TASK)
    by = evaluate.elevation_bands(rows)
    assert by["all"]["time_over_tmin"] == evaluate.summarize(results, TASK)["time_over_tmin"]["mean"]
    # the target at 30 m altitude: from 40 m it is straight below (the first band), from 20 m straight above (the last)
    assert by["bands"][0]["episodes"] == 1 and by["bands"][-1]["episodes"] == 1 and by["bands"][2]["episodes"] == 0


def test_the_slack_against_the_fastest_known_flight_where_it_is_known():
    a, b, c = row(-80.0, time_s=6.0, T_min_s=4.0), row(-70.0, success=False, time_s=30.0, T_min_s=5.0), row(45.0)
    optima = Optima({tuple(a["start_ned"]): 5.0, tuple(b["start_ned"]): 6.0}, "test")
    by = evaluate.elevation_bands([a, b, c], optima=optima)
    first = by["bands"][0]
    assert first["optimal_known"] == 2
    assert first["optimal_over_tmin"] == (5.0 / 4.0 + 6.0 / 5.0) / 2        # the vehicle's own, failed pilot or not
    assert first["time_over_optimal"] == 6.0 / 5.0                          # the pilot's, successful flights only
    assert by["bands"][4]["optimal_known"] == 0 and by["bands"][4]["time_over_optimal"] is None
    assert by["all"]["optimal_known"] == 2 and by["optimal"] == "test"


def test_the_printed_bands_show_the_slack_only_when_optima_are_given():
    rows = [row(-80.0, time_s=6.0, T_min_s=4.0), row(10.0, time_s=7.0, T_min_s=3.5)]
    text = evaluate.format_bands(evaluate.elevation_bands(rows))
    assert "By elevation" in text and "-90…-60" in text and "all" in text
    assert "1.50" in text and "2.00" in text and "1/1" in text and "T_opt" not in text
    optima = Optima({tuple(rows[0]["start_ned"]): 4.8}, "the search")
    text = evaluate.format_bands(evaluate.elevation_bands(rows, optima=optima))
    assert "T / T_opt" in text and "1.25" in text and "1.20" in text and "T_opt: the search" in text


def _optima_file(path, starts, T_opt, task=TASK):
    path.write_text(json.dumps(evaluate.optima_json(task, starts, [math.nan] * len(starts), T_opt, moment_scale=0.5,
                                                    action_repeat=2, control_period_s=0.02, command="test")))
    return path


def test_optima_files_are_read_back_the_fastest_per_start_and_checked(tmp_path):
    s1, s2, s3 = (1.0, 2.0, -20.0), (3.0, 4.0, -25.0), (0.0, 0.0, -40.0)
    f1 = _optima_file(tmp_path / "a.json", [s1, s2, s3], [5.0, math.nan, 7.0])
    f2 = _optima_file(tmp_path / "b.json", [s1, s3], [5.5, 6.5])
    optima = evaluate.read_optima([f1, f2], TASK)
    assert optima.T_opt_s == {s1: 5.0, s3: 6.5}                   # no flight found for s2: not known
    assert "moment scale 0.5, a decision every 2 x 20 ms" in optima.note and "2 starts known" in optima.note
    elsewhere = _optima_file(tmp_path / "c.json", [s1], [5.0], task=load_task_config(
        {"task": {"target_ned": [1.0, 0.0, -30.0]}}))
    with pytest.raises(ConfigError, match="c.json.*target"):
        evaluate.read_optima([f1, elsewhere], TASK)
    (tmp_path / "d.json").write_text('{"episodes": 3}')
    with pytest.raises(ConfigError, match="d.json.*not a bench/optimal_flight.py"):
        evaluate.read_optima([tmp_path / "d.json"], TASK)
    with pytest.raises(ConfigError, match="nope.json"):
        evaluate.read_optima([tmp_path / "nope.json"], TASK)
    with pytest.raises(ConfigError, match="at rest"):
        evaluate.read_optima([f1], TASK, "motion")


def test_agent_fly_refuses_an_optima_file_of_another_target_before_flying(tmp_path, capsys):
    other = _optima_file(tmp_path / "o.json", [(0.0, 0.0, -20.0)], [4.0],
                         task=load_task_config({"task": {"target_ned": [0.0, 5.0, -30.0]}}))
    assert fly.main(["--udp", "1", "--pilot", "pd", "--optimal", str(other)]) == 2     # port 1: nothing flies
    assert "o.json" in capsys.readouterr().err


def test_agent_fly_prints_and_writes_the_bands_and_the_slack(tmp_path, run_fly):
    starts = evaluate.heldout_starts(TASK, 3, 5, stream=fly.FLY_STREAM)
    optima = _optima_file(tmp_path / "opt.json", starts, [4.0, math.nan, 5.0])
    js = tmp_path / "fly.json"
    r = run_fly("--spawn", 1, "--spawn-log-dir", tmp_path / "logs", "--pilot", "pd", "--episodes", 3, "--seed", 5,
                "--json", js, "--optimal", optima, timeout=180)
    assert r.returncode == 0, r.stderr
    assert "Average" in r.stdout and "By elevation" in r.stdout and "T / T_opt" in r.stdout
    assert r.stdout.index("Average") < r.stdout.index("By elevation")          # beside Table 1, after it
    s = json.loads(js.read_text())
    rows, by = s["per_episode"], s["by_elevation"]
    assert [r_["start_ned"] for r_ in rows] == [list(p) for p in starts]
    assert by == evaluate.elevation_bands(rows, optima=evaluate.read_optima([optima], TASK))
    assert sum(b["episodes"] for b in by["bands"]) == 3 and by["all"]["optimal_known"] == 2
    flown = [r_["time_s"] / t for r_, t in zip(rows, (4.0, None, 5.0)) if t and r_["success"]]
    assert flown and by["all"]["time_over_optimal"] == pytest.approx(sum(flown) / len(flown), rel=1e-15)
    assert by["all"]["time_over_tmin"] == s["time_over_tmin"]["mean"]
