"""A recording as the ground tools use it: its kind, its flights as log-time windows, state rows.

Reading (finished or truncated files, decoded messages, metadata, flights) is `sitl.recorder.reader`'s
job; this module adds what the tools share on top of it:

* the **kind** of file: a flight recording of ``sitl-run`` (``/vehicle/state``, ``/flight``,
  ``/mavlink/*``) or a training log of ``agent-train`` (``/train/episode``, ...);
* each flight's **log-time window** (log time = the run's wall-clock start + sim time), to pick
  the messages of one flight from any topic;
* the **state rows** of a flight: ``/vehicle/state`` inside the window whose ``flight`` field is
  that flight (the row at the reset instant, stamped like the next start, stays with its own flight).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

from sitl.recorder.reader import Flight, LogMessage, LogSet, open_recording, run_name_of

FLIGHT_TOPICS = ("/vehicle/state", "/flight", "/mavlink/out")
TRAINING_TOPICS = ("/train/episode",)


@dataclass(frozen=True)
class FlightWindow:
    """A flight and its log-time window [start_ns, end_ns] (end None: the file ends first)."""
    flight: Flight
    start_ns: int
    end_ns: int | None

    @property
    def number(self) -> int:
        return self.flight.flight

    @property
    def target_ned(self) -> tuple[float, float, float]:
        """The target the flight ended with (the start target unless it was moved)."""
        return self.flight.targets[-1][1] if self.flight.targets else self.flight.target_ned

    @property
    def outcome(self) -> str:
        f = self.flight
        if f.end_t_s is None:
            return f"{f.outcome} (no end event)"
        return f"{f.outcome}, target reached" if f.reached else f.outcome

    def contains(self, log_time_ns: int) -> bool:
        return self.start_ns <= log_time_ns and (self.end_ns is None or log_time_ns <= self.end_ns)


class Recording:
    """A `sitl.recorder.reader.LogFile` with the tools' view of it (see the module docstring)."""

    def __init__(self, path: str | Path | list):
        """``path``: a file (read with the other parts of its rotated run, if any), or a list of the
        files of one run in order."""
        self.log = LogSet(path) if isinstance(path, list) else open_recording(path)
        self.path = self.log.path
        self.paths = getattr(self.log, "paths", [self.path])
        self.flights = [self._window(f) for f in self.log.flights()] if "/flight" in self.log.message_counts else []

    @property
    def truncated(self) -> bool:
        return self.log.truncated

    @property
    def kind(self) -> str:
        """'flight' (sitl-run), 'training' (agent-train) or 'unknown'."""
        topics = self.log.message_counts
        if any(t in topics for t in TRAINING_TOPICS):
            return "training"
        if any(t in topics for t in FLIGHT_TOPICS):
            return "flight"
        return "unknown"

    def peers(self, topic: str) -> int:
        """Channels of ``topic``: for /mavlink/in and /mavlink/out, one per peer."""
        return sum(1 for c in self.log.channels.values() if c.topic == topic)

    def _window(self, f: Flight) -> FlightWindow:
        t0 = self.log.wall_start_ns or 0
        to_ns = lambda t_s: t0 + round(t_s * 1e6) * 1000     # noqa: E731 - recorder: t0 + 1000 * t_us
        return FlightWindow(f, to_ns(f.start_t_s), None if f.end_t_s is None else to_ns(f.end_t_s))

    def flight(self, number: int) -> FlightWindow:
        for w in self.flights:
            if w.number == number:
                return w
        have = ", ".join(str(w.number) for w in self.flights) or "none"
        raise KeyError(f"{self.path.name}: no flight {number} (flights: {have})")

    def messages(self, topics: Iterable[str], window: FlightWindow | None = None) -> Iterator[LogMessage]:
        """Messages of ``topics`` (in log-time order; file order if truncated), within ``window``."""
        for m in self.log.messages(list(topics)):
            if window is None or window.contains(m.log_time_ns):
                yield m

    def states(self, window: FlightWindow | None = None) -> Iterator[dict]:
        """/vehicle/state rows (SI, NED/FRD) of one flight, or of the whole recording."""
        for m in self.messages(["/vehicle/state"], window):
            if window is None or m.value.get("flight", window.number) == window.number:
                yield m.value


def file_stem(path: Path) -> str:
    """The recording's name without .mcap / .mcap.part (for the names of derived files)."""
    name = Path(path).name
    for ext in (".mcap.part", ".mcap"):
        if name.endswith(ext):
            return name[:-len(ext)]
    return Path(path).stem


def recordings_in(directory: str | Path) -> list[Path]:
    """The MCAP files of a directory (finished and .part)."""
    d = Path(directory)
    return sorted(p for p in d.iterdir() if p.is_file() and p.name.endswith((".mcap", ".mcap.part")))


def runs_in(directory: str | Path) -> list[list[Path]]:
    """The recordings of a directory grouped by run: each rotated run's parts together, in order."""
    runs: dict[str, list[tuple[int, Path]]] = {}
    for p in recordings_in(directory):
        named = run_name_of(p)
        run, part = named if named is not None else (p.name, 1)
        runs.setdefault(run, []).append((part, p))
    return [[p for _, p in sorted(parts)] for _, parts in sorted(runs.items())]
