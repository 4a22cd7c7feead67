"""log-export: the recorded vehicle state as CSV, one file per flight.

    log-export logs/sitl-20250101-120000-i0.mcap --csv out/            # every flight
    log-export logs/sitl-20250101-120000-i0.mcap --csv out/ --flight 3 # one flight

Each file ``<recording>-flight<N>.csv`` holds the flight's /vehicle/state rows (every control
step), one column per recorded field, sim time ``t_s`` first; SI units, NED/FRD frames, as in
the recording (`sitl.recorder.STATE_FIELDS` describes each field). A value the recorder wrote as
null (not finite) is an empty cell. A recording without flights (a vehicle nobody reset) is
exported whole as ``<recording>-all.csv``.
"""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from gcs_tools.recording import FlightWindow, Recording, file_stem
from sitl.recorder.reader import LogFileError


def write_csv(rows, path: Path) -> int:
    """Write state rows (dicts) to ``path``; columns: t_s, then fields in first-seen order. Returns rows."""
    rows = list(rows)
    columns: dict[str, None] = {"t_s": None}
    for row in rows:
        for k in row:
            columns.setdefault(k, None)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(columns), restval="")
        w.writeheader()
        for row in rows:
            w.writerow({k: ("" if v is None else v) for k, v in row.items()})
    return len(rows)


def export(rec: Recording, out_dir: Path, flights: list[FlightWindow] | None) -> list[tuple[Path, int]]:
    """CSV files for ``flights`` (None: all; a recording without flights: the whole state)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = file_stem(rec.path)
    done = []
    if flights is None and not rec.flights:
        path = out_dir / f"{stem}-all.csv"
        done.append((path, write_csv(rec.states(), path)))
        return done
    for f in flights if flights is not None else rec.flights:
        path = out_dir / f"{stem}-flight{f.number}.csv"
        done.append((path, write_csv(rec.states(f), path)))
    return done


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="log-export", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recording", help="a flight recording (.mcap or .mcap.part)")
    ap.add_argument("--csv", metavar="DIR", required=True, help="directory for the CSV files (created)")
    ap.add_argument("--flight", type=int, action="append", metavar="N",
                    help="export only flight N (repeatable; default: all flights)")
    args = ap.parse_args(argv)
    try:
        rec = Recording(args.recording)
        if rec.kind != "flight":
            raise ValueError(f"{rec.path}: not a flight recording (no /vehicle/state)")
        flights = [rec.flight(n) for n in args.flight] if args.flight else None
    except (OSError, LogFileError, ValueError, KeyError) as e:
        print(f"log-export: {e.args[0] if isinstance(e, KeyError) else e}", file=sys.stderr)
        return 2
    if rec.truncated:
        print(f"log-export: {rec.path.name} is truncated; exporting what survived", file=sys.stderr)
    for path, n in export(rec, Path(args.csv), flights):
        print(f"{path}: {n} rows")
    return 0


if __name__ == "__main__":
    sys.exit(main())
