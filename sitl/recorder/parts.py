"""The recording's files (DESIGN §4): run names, parts, crash safety, rotation, the run's metadata.

Crash safety
------------
A part is written as ``NAME.mcap.part`` and renamed to ``NAME.mcap`` when it is finished
(:meth:`Parts.finish`: summary, footer, fsync, rename). Schemas, channels and the ``config``/``run``
metadata are written before the first message and flushed at once; zstd chunks of ``chunk_size``
(512 KiB) are closed by size and by the recorder's poll every ``flush_period_s`` of wall clock, so
a killed process loses at most that much. A truncated file is read by :mod:`sitl.recorder.reader`
and repaired by :func:`sitl.recorder.reader.recover`.

Rotation
--------
With ``rotate_mb`` or ``rotate_minutes`` a run goes on in a new part when the open one is that
large or that old: NAME.mcap, NAME.p0002.mcap, … each a complete recording whose ``run`` metadata
names its part and the previous file, and whose ``continuation`` metadata names the next one.
"""
from __future__ import annotations

import dataclasses
import datetime
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any, Callable

import mcap
import orjson
import pymavlink
import zstandard

from sitl import __version__
from sitl.schemas import dumps as _dumps

LIBRARY = f"quadsitl-recorder/{__version__}"


class RecorderError(RuntimeError):
    """The recording cannot start (log directory missing, unwritable, full); names the path."""


def library_versions() -> dict[str, str]:
    """The versions of the libraries a recording is written and read with (its metadata), from the
    modules themselves: they are loaded already, and importlib.metadata would add ~40 ms to every
    vehicle's start."""
    return {"mcap": mcap.__version__, "orjson": orjson.__version__, "pymavlink": pymavlink.__version__,
            "zstandard": zstandard.__version__}


def make_run_name(instance: int, wall_start_ns: int, log_dir: str | Path | None = None) -> str:
    """``sitl-YYYYMMDD-HHMMSS-i<instance>`` (UTC, so names sort by time across DST changes).

    With ``log_dir``, a name already taken there (``.mcap`` or ``.mcap.part``, e.g. a second
    start within the same second) gets ``_2``, ``_3``, … which sorts after the first.
    """
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(wall_start_ns // 1_000_000_000))
    base = name = f"sitl-{stamp}-i{instance}"
    if log_dir is not None:
        n = 1
        while any((Path(log_dir) / f"{name}{ext}").exists() for ext in (".mcap", ".mcap.part")):
            n += 1
            name = f"{base}_{n}"
    return name


def part_name(run_name: str, part: int) -> str:
    """File name (without ``.mcap``) of part ``part`` of a run: NAME, NAME.p0002, NAME.p0003, …

    Sorts in order after NAME and before the next run's NAME_2 (``.`` < ``_``).
    """
    return run_name if part == 1 else f"{run_name}.p{part:04d}"


def run_metadata(wall_start_ns: int, instance: int, origin: tuple[float, float, float] | None,
                 run_info: dict | None) -> dict[str, str]:
    """The ``run`` metadata record every part starts with (before its part number and neighbours)."""
    start = datetime.datetime.fromtimestamp(wall_start_ns / 1e9, tz=datetime.timezone.utc)
    meta = {
        "program": "quadsitl", "version": __version__, "instance": str(instance),
        "command_line": shlex.join(sys.argv), "start_utc": start.isoformat(timespec="milliseconds"),
        "wall_start_ns": str(wall_start_ns), "python": sys.version.split()[0], "pid": str(os.getpid()),
        "recorder": LIBRARY, "time": "log_time = wall_start_ns + sim time",
    }
    meta.update(library_versions())
    if origin is not None:
        meta["origin_lat_deg"], meta["origin_lon_deg"], meta["origin_alt_m"] = (repr(float(v)) for v in origin)
    for k, v in (run_info or {}).items():
        meta[str(k)] = v if isinstance(v, str) else _dumps(v).decode()
    return meta


def flatten_config(config: Any) -> dict[str, str]:
    """Sections → one JSON string each (MCAP metadata is str → str)."""
    if dataclasses.is_dataclass(config):
        config = dataclasses.asdict(config)
    return {str(k): v if isinstance(v, str) else _dumps(v).decode() for k, v in dict(config).items()}


class Parts:
    """The files of one run in ``log_dir``: the open part, the finished ones, when to flush and rotate.

    ``writer`` makes an MCAP writer on an open file (:data:`sitl.recorder.mcap_writer.WRITERS`);
    ``clock`` is the wall clock (s, monotonic) of the flush period and of ``rotate_minutes``.
    """

    def __init__(self, log_dir: str | Path, run_name: str, writer, chunk_size: int, config: dict[str, str],
                 run_meta: dict[str, str], flush_period_s: float, clock: Callable[[], float],
                 rotate_mb: float | None, rotate_minutes: float | None):
        for key, value in (("rotate_mb", rotate_mb), ("rotate_minutes", rotate_minutes)):
            if value is not None and not value > 0:
                raise ValueError(f"{key}: must be > 0 (or None: never rotate), got {value}")
        self.run_name = run_name
        self.log_dir = Path(log_dir)
        self.part = 1
        self.files: list[Path] = []              # finished files of this run, in order
        self.file = None                         # the open part's file object
        self._writer = writer
        self._chunk_size = chunk_size
        self._config = config
        self._run_meta = run_meta
        self._flush_period_s = flush_period_s
        self._clock = clock
        self._rotate_bytes = None if rotate_mb is None else int(rotate_mb * 1e6)
        self._rotate_s = None if rotate_minutes is None else rotate_minutes * 60.0
        self._w = None
        try:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise RecorderError(f"cannot record to {self.log_dir}: {e.strerror or e}") from None

    def open(self, register: Callable[[Any], None], previous: str | None = None):
        """Open part ``self.part`` as NAME.mcap.part and return its writer: ``register(writer)`` adds the
        schemas and channels, then the config and run metadata follow, flushed."""
        name = part_name(self.run_name, self.part)
        self.path = self.log_dir / f"{name}.mcap.part"    # where the file is: NAME.mcap after finish()
        self.final_path = self.log_dir / f"{name}.mcap"
        try:
            if self.final_path.exists():
                raise FileExistsError(f"{self.final_path} already exists")
            self.file = open(self.path, "xb")
        except OSError as e:
            raise RecorderError(f"cannot record to {self.path}: {e.strerror or e}") from None
        try:
            self._w = w = self._writer(self.file, self._chunk_size, LIBRARY)
            register(w)
            w.add_metadata("config", self._config)
            run = {**self._run_meta, "run_name": self.run_name, "part": str(self.part)}
            if previous is not None:
                run["previous_file"] = previous
            w.add_metadata("run", run)
            w.flush()
        except OSError as e:
            try:
                self.file.close()
            except OSError:
                pass
            self.path.unlink(missing_ok=True)             # nothing in it worth recovering
            raise RecorderError(f"cannot record to {self.path}: {e.strerror or e}") from None
        self._last_flush = self._opened = self._clock()
        return w

    def finish(self, next_file: str | None) -> None:
        """Finish the open part (summary, footer), fsync it and rename NAME.mcap.part to NAME.mcap."""
        if next_file is not None:
            self._w.add_metadata("continuation", {"next_file": next_file})
        self._w.finish()
        os.fsync(self.file.fileno())
        self.file.close()
        os.replace(self.path, self.final_path)
        self.path = self.final_path
        self.files.append(self.final_path)

    def next_file(self) -> str:
        """The file name the next part will have once finished."""
        return f"{part_name(self.run_name, self.part + 1)}.mcap"

    def rotation_due(self, now: float) -> bool:
        """Whether the open part is ``rotate_mb`` large or ``rotate_minutes`` old."""
        return ((self._rotate_bytes is not None and self._w.offset >= self._rotate_bytes)
                or (self._rotate_s is not None and now - self._opened >= self._rotate_s))

    def flush_due(self, now: float) -> bool:
        """Whether ``flush_period_s`` has passed since the last flush (the flush then counts as done)."""
        if now - self._last_flush >= self._flush_period_s:
            self._last_flush = now
            return True
        return False

    def abandon(self) -> None:
        """Close the open part as it is after a write error (its complete chunks stay recoverable)."""
        self._w = None
        try:
            self.file.close()
        except OSError:
            pass                     # the unwritable buffer is lost; complete chunks are on disk
