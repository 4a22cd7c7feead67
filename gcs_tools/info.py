"""log-info: what a recording holds.

    log-info logs/sitl-20250101-120000-i0.mcap     # one recording
    log-info logs/                                 # one summary per file, oldest first
    log-info runs/train-20250101-120000.mcap       # a training log (episodes, evaluations)

For a flight recording: the run (start time, instance, command line), the sim-time span, every
flight (start, target, duration, outcome, final and closest distance), the flight-mode changes
(px4 identity), the topics with message counts, and the configuration sections. For a training log: episodes, success rate, final
distance and return at the start and end of training, evaluations. A file cut short
(``kill -9``, or a ``.mcap.part`` still being written) is reported as TRUNCATED with what
survived up to its last complete chunk.
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import sys
from pathlib import Path

from gcs_tools.recording import Recording, runs_in
from sitl.recorder.reader import LogFileError

MOVING_AVERAGE = 100       # episodes in the training-log averages (thesis §4)
MODE_LINES = 40            # mode changes listed (the count covers them all)


def _utc(ns: int | None) -> str:
    if ns is None:
        return "-"
    return datetime.datetime.fromtimestamp(ns / 1e9, tz=datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"


def _vec(v) -> str:
    return "(" + ", ".join(f"{c:.2f}" for c in v) + ")" if v is not None else "-"


def _num(v, fmt: str = ".2f") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def describe(rec: Recording, verbose: bool = True) -> list[str]:
    """The report for one recording, as lines."""
    log = rec.log
    lines: list[str] = []
    add = lines.append
    if rec.truncated:
        state = f"TRUNCATED: no index, read up to the cut ({log.stop_reason}); what survived:"
    else:
        state = "finished"
    size = sum(p.stat().st_size for p in rec.paths)
    add(f"{rec.path}  [{rec.kind} recording, {size / 1024:.1f} KiB, {state}]")
    if len(rec.paths) > 1:
        add(f"  rotated: {len(rec.paths)} files, read in order: " + ", ".join(p.name for p in rec.paths))
    run = log.metadata.get("run", {})
    if run:
        keys = ("start_utc", "instance", "version", "command_line", "argv")
        add("  run: " + "  ".join(f"{k}={run[k]}" for k in keys if k in run))
    n = sum(log.message_counts.values())
    span = (log.end_ns - log.start_ns) / 1e9 if n else 0.0
    add(f"  messages: {n}   log time: {_utc(log.start_ns if n else None)} .. {_utc(log.end_ns if n else None)}"
        f"   span {span:.2f} s")
    if rec.kind == "flight":
        _flights(rec, lines, verbose)
    elif rec.kind == "training":
        _training(rec, lines)
    if verbose:
        add("  topics:")
        for topic in log.topics():
            ch = next(c for c in log.channels.values() if c.topic == topic)
            schema = log.schemas.get(ch.schema_id)
            peers = rec.peers(topic)
            extra = f"  ({peers} peers)" if topic.startswith("/mavlink/") and peers > 1 else ""
            add(f"    {topic:<16} {log.message_counts.get(topic, 0):>9}  {ch.message_encoding:<8} "
                f"{schema.name if schema else ''}{extra}")
        config = log.metadata.get("config", {})
        if config:
            add("  config:")
            for section, text in config.items():
                add(f"    {section}: {_compact(text)}")
    return lines


def _compact(text: str, limit: int = 400) -> str:
    try:
        text = json.dumps(json.loads(text), separators=(", ", ": "))
    except (ValueError, TypeError):
        pass
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _flights(rec: Recording, lines: list[str], verbose: bool) -> None:
    add = lines.append
    log = rec.log
    n = sum(log.message_counts.values())
    t_first, t_last = (log.sim_time_s(log.start_ns), log.sim_time_s(log.end_ns)) if n and log.wall_start_ns else (None, None)
    add(f"  sim time: {_num(t_first)} .. {_num(t_last)} s   state rows: {log.message_counts.get('/vehicle/state', 0)}")
    fl = [w.flight for w in rec.flights]
    ended = [f for f in fl if f.end_t_s is not None]
    reached = sum(1 for f in ended if f.reached)
    add(f"  flights: {len(fl)}   ended: {len(ended)}   reached target: {reached}")
    modes = [m.value for m in rec.messages(["/flight"]) if m.value.get("event") == "mode"]
    if modes:
        add(f"  mode changes: {len(modes)}   last: {modes[-1]['mode']}")
        if verbose:
            for e in modes[:MODE_LINES]:
                add(f"    {e['t_s']:>11.2f} s  flight {e['flight']:>3}  {e['mode']:<12} {e['reason']}")
    if not fl or not verbose:
        return
    add(f"    {'#':>4} {'start t [s]':>11} {'start NED [m]':>24} {'target NED [m]':>24} {'duration [s]':>12}"
        f" {'final [m]':>9} {'closest [m]':>11}  outcome")
    for w in rec.flights:
        f = w.flight
        add(f"    {f.flight:>4} {f.start_t_s:>11.2f} {_vec(f.start_ned):>24} {_vec(w.target_ned):>24} "
            f"{_num(f.duration_s):>12} {_num(f.final_distance_m):>9} {_num(f.min_distance_m):>11}  {w.outcome}")


def _training(rec: Recording, lines: list[str]) -> None:
    add = lines.append
    episodes = [m.value for m in rec.messages(["/train/episode"])]
    evals = [m.value for m in rec.messages(["/train/eval"])]
    n = len(episodes)
    ok = sum(1 for e in episodes if e.get("success"))
    add(f"  episodes: {n}   successes: {ok} ({100 * ok / n:.1f} %)" if n else "  episodes: 0")
    if n:
        k = min(MOVING_AVERAGE, n)
        for label, part in (("first", episodes[:k]), ("last", episodes[-k:])):
            d = [e["final_distance_m"] for e in part if e.get("final_distance_m") is not None]
            r = [e["return"] for e in part if e.get("return") is not None]
            s = sum(1 for e in part if e.get("success"))
            add(f"    {label} {k:>3} episodes: mean final distance {_num(sum(d) / len(d) if d else None)} m, "
                f"mean return {_num(sum(r) / len(r) if r else None)}, success {100 * s / len(part):.0f} %")
        add(f"    steps: {episodes[-1].get('step', '-')}")
    for e in evals[-5:]:
        fd = e.get("final_distance_m") or {}
        add(f"  eval @ episode {e.get('episode')}: success {100 * (e.get('success_rate') or 0):.0f} % over "
            f"{e.get('episodes')} episodes, final distance mean {_num(fd.get('mean'))} m")
    for e in [m.value for m in rec.messages(["/train/event"])][-5:]:
        add(f"  event @ step {e.get('step')}: {e.get('text')}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="log-info", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("path", help="a recording (.mcap or .mcap.part) or a directory of them")
    ap.add_argument("--brief", action="store_true", help="one short block per file (default for a directory)")
    ap.add_argument("--full", action="store_true", help="flights, topics and config also for a directory")
    args = ap.parse_args(argv)
    path = Path(args.path)
    if path.is_dir():
        files = runs_in(path)
        if not files:
            print(f"log-info: {path}: no .mcap files", file=sys.stderr)
            return 1
        verbose = args.full
    elif path.is_file():
        files, verbose = [path], not args.brief
    else:
        print(f"log-info: {path}: no such file or directory", file=sys.stderr)
        return 2
    status = 0
    opened: list[Recording] = []
    for f in files:
        try:
            opened.append(Recording(f))
        except (OSError, LogFileError) as e:        # not MCAP at all, unreadable: say so, go on
            print(f"{f if not isinstance(f, list) else f[0]}  [unreadable: {e}]\n")
            status = 1
    # by first message time (names sort by time within one kind; a directory may mix kinds)
    opened.sort(key=lambda r: (not r.log.message_counts, r.log.start_ns, r.path.name))
    try:
        print("\n\n".join("\n".join(describe(r, verbose)) for r in opened))
    except BrokenPipeError:                       # log-info logs/ | head
        sys.stdout = open(os.devnull, "w")
    return status


if __name__ == "__main__":
    sys.exit(main())
