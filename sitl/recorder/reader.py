"""Reading flight recordings (finished or truncated), listing flights, repairing truncated files.

A finished recording (``.mcap``, or a ``.part`` whose writer got as far as the footer) is read
through its summary and indexes. A truncated one (killed writer, full disk: no footer) is read
linearly, record by record, up to the first record that cannot be read: every message of every
chunk written before the cut is returned, the open chunk is lost (docs/recording.md "Truncated files").
The mcap readers raise many different exceptions at a cut (EndOfFile, struct.error,
RecordLengthLimitExceeded, zstd errors), so salvage stops on any ``Exception``.

    log = LogFile("logs/sitl-20261213-203722-i0.mcap.part")
    log.truncated                       # True: no footer, read up to the cut
    log.metadata["config"]["vehicle"]   # JSON string of that section
    for m in log.messages(["/vehicle/state"]):
        m.value["z"], log.sim_time_s(m.log_time_ns)
    log.flights()                       # [Flight(flight=1, ..., outcome="success"), ...]
    recover("x.mcap.part", "x.mcap")    # a finished, indexed copy

MAVLink datagrams (``/mavlink/in``, ``/mavlink/out``; the peer is ``m.channel_metadata["peer"]``)
are returned as wire bytes; splitting them into packets is :mod:`sitl.wire`'s job.
"""
from __future__ import annotations

import dataclasses
import glob
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

import orjson
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.exceptions import EndOfFile
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

_MAGIC = b"\x89MCAP0\r\n"


class LogFileError(ValueError):
    """The file is not a readable MCAP recording (names the path)."""


@dataclass(frozen=True)
class LogMessage:
    """One recorded message. ``value`` is the decoded JSON object (None for raw MAVLink bytes)."""
    topic: str
    log_time_ns: int
    data: bytes
    value: Any
    schema_name: str
    channel_metadata: dict[str, str]


@dataclass(frozen=True)
class Flight:
    """A flight from its /flight events; ``outcome`` is the end reason, "truncated" when the file was
    cut before the end event, "unfinished" when a finished file has none. Times are sim seconds."""
    flight: int
    start_t_s: float
    start_ned: tuple[float, float, float]
    yaw_rad: float
    target_ned: tuple[float, float, float]
    outcome: str
    end_t_s: float | None = None
    duration_s: float | None = None
    final_distance_m: float | None = None
    min_distance_m: float | None = None
    reached: bool = False
    targets: list[tuple[float, tuple[float, float, float]]] = field(default_factory=list)  # later target moves
    # the start's motion (reset in motion, MAV_CMD_USER_2); at rest and level for a plain reset
    velocity_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)   # m/s, NED
    roll_rad: float = 0.0                                       # φ
    pitch_rad: float = 0.0                                      # θ
    rates_frd: tuple[float, float, float] = (0.0, 0.0, 0.0)     # P, Q, R rad/s, body FRD
    # rotation (sitl.recorder): the flight goes on in the next file (outcome "split", ends at the
    # split) / began in the previous file (``continued``); LogSet.flights() joins the two halves
    continued: bool = False


class _Salvage:
    """One linear pass over a file's records, in file order, up to the first one that cannot be read."""

    def __init__(self, path: Path):
        self.path = path
        self.complete = False             # reached the footer
        self.stop_reason: str | None = None

    def records(self) -> Iterator:
        with open(self.path, "rb") as f:
            it = StreamReader(f, record_size_limit=1 << 32).records
            while True:
                try:
                    record = next(it)
                except StopIteration:
                    self.complete = True
                    return
                except EndOfFile:
                    self.stop_reason = "the file ends before its footer"
                    return
                except Exception as e:  # noqa: BLE001 - a cut or damage shows as many exception types
                    self.stop_reason = f"unreadable record: {type(e).__name__}: {e}"
                    return
                yield record


class LogFile:
    """A recording opened for reading; see the module docstring."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            with open(self.path, "rb") as f:
                magic = f.read(len(_MAGIC))
        except OSError as e:
            raise LogFileError(f"{self.path}: cannot open: {e.strerror or e}") from None
        if magic != _MAGIC:
            raise LogFileError(f"{self.path}: not an MCAP file")
        self.indexed = False      # summary present: indexed reads
        self.truncated = False    # no valid footer: read linearly up to the cut
        self.stop_reason: str | None = None   # why the linear read of a truncated file stopped
        self.header: Header | None = None
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.message_counts: dict[str, int] = {}
        self.start_ns = self.end_ns = 0
        try:
            with open(self.path, "rb") as f:
                summary = SeekingReader(f).get_summary()       # raises unless the footer is intact
        except Exception:         # noqa: BLE001 - whatever the end looks like, it is not a footer
            summary, self.truncated = None, True
        if summary is not None and summary.statistics is not None:
            self._open_indexed(summary)
        else:
            self._open_linear()

    def _open_indexed(self, summary) -> None:
        with open(self.path, "rb") as f:
            reader = SeekingReader(f)
            self.header = reader.get_header()
            self.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        self.schemas, self.channels = dict(summary.schemas), dict(summary.channels)
        stats = summary.statistics
        for cid, n in stats.channel_message_counts.items():
            topic = self.channels[cid].topic
            self.message_counts[topic] = self.message_counts.get(topic, 0) + n
        self.start_ns, self.end_ns = stats.message_start_time, stats.message_end_time
        self.indexed = True

    def _open_linear(self) -> None:
        times = []
        for record in self._records():
            if isinstance(record, Message):
                topic = self.channels[record.channel_id].topic
                self.message_counts[topic] = self.message_counts.get(topic, 0) + 1
                times.append(record.log_time)
        self.start_ns, self.end_ns = (min(times), max(times)) if times else (0, 0)

    def _records(self) -> Iterator:
        """Records in file order up to the cut; keeps the schemas, channels and metadata met."""
        salvage = _Salvage(self.path)
        for record in salvage.records():
            if isinstance(record, Header):
                self.header = record
            elif isinstance(record, Schema):
                self.schemas.setdefault(record.id, record)
            elif isinstance(record, Channel):
                self.channels.setdefault(record.id, record)
            elif isinstance(record, Metadata):
                self.metadata.setdefault(record.name, dict(record.metadata))
            yield record
        if self.truncated:
            self.stop_reason = salvage.stop_reason

    # -- reading ---------------------------------------------------------------------------

    @property
    def wall_start_ns(self) -> int | None:
        """The run's wall-clock start (log_time of sim time 0), from the ``run`` metadata."""
        value = self.metadata.get("run", {}).get("wall_start_ns")
        return int(value) if value is not None else None

    def sim_time_s(self, log_time_ns: int) -> float:
        """Sim time [s] of a log time (log_time = wall start + sim time)."""
        return (log_time_ns - (self.wall_start_ns or 0)) / 1e9

    def topics(self) -> list[str]:
        return sorted({c.topic for c in self.channels.values()})

    def messages(self, topics: Iterable[str] | str | None = None) -> Iterator[LogMessage]:
        """Messages of ``topics`` (all if None): log-time order when indexed, file order when truncated."""
        if isinstance(topics, str):
            topics = [topics]
        wanted = None if topics is None else set(topics)
        if self.indexed:
            with open(self.path, "rb") as f:
                for schema, channel, message in SeekingReader(f).iter_messages(
                        topics=None if wanted is None else sorted(wanted)):
                    yield self._message(schema, channel, message)
            return
        for record in self._records():
            if isinstance(record, Message):
                channel = self.channels[record.channel_id]
                if wanted is None or channel.topic in wanted:
                    yield self._message(self.schemas.get(channel.schema_id), channel, record)

    @staticmethod
    def _message(schema: Schema | None, channel: Channel, message: Message) -> LogMessage:
        value = orjson.loads(message.data) if channel.message_encoding == "json" else None
        return LogMessage(topic=channel.topic, log_time_ns=message.log_time, data=message.data, value=value,
                          schema_name=schema.name if schema else "", channel_metadata=dict(channel.metadata))

    def flights(self) -> list[Flight]:
        """Flights paired from the /flight start and end events, in order of their start."""
        open_flights: dict[int, dict] = {}
        done: list[Flight] = []
        for m in self.messages("/flight"):
            ev = m.value
            if ev["event"] == "start":
                if ev["flight"] in open_flights:          # restarted without an end event
                    done.append(_flight(open_flights.pop(ev["flight"]), None, "unfinished"))
                open_flights[ev["flight"]] = {**ev, "targets": []}
            elif ev["event"] == "target" and ev["flight"] in open_flights:
                open_flights[ev["flight"]]["targets"].append((ev["t_s"], tuple(ev["target_ned"])))
            elif ev["event"] == "end" and ev["flight"] in open_flights:
                done.append(_flight(open_flights.pop(ev["flight"]), ev, ev["reason"]))
            elif ev["event"] == "split" and ev["flight"] in open_flights:   # goes on in the next file
                done.append(_flight(open_flights.pop(ev["flight"]), ev, "split"))
        left = "truncated" if self.truncated else "unfinished"
        done.extend(_flight(start, None, left) for start in open_flights.values())
        return sorted(done, key=lambda fl: fl.start_t_s)


def _flight(start: dict, end: dict | None, outcome: str) -> Flight:
    end = end or {}
    return Flight(flight=start["flight"], start_t_s=start["t_s"], start_ned=tuple(start["start_ned"]),
                  yaw_rad=start["yaw_rad"], target_ned=tuple(start["target_ned"]), outcome=outcome,
                  end_t_s=end.get("t_s"), duration_s=end.get("duration_s"),
                  final_distance_m=end.get("final_distance_m"), min_distance_m=end.get("min_distance_m"),
                  reached=bool(end.get("reached", False)), targets=start["targets"],
                  velocity_ned=tuple(start.get("velocity_ned", (0.0, 0.0, 0.0))),
                  roll_rad=start.get("roll_rad", 0.0), pitch_rad=start.get("pitch_rad", 0.0),
                  rates_frd=tuple(start.get("rates_frd", (0.0, 0.0, 0.0))),
                  continued=bool(start.get("continued", False)))


_PART = re.compile(r"^(?P<run>.+?)(?:\.p(?P<part>\d{4,}))?\.mcap(?:\.part)?$")


def run_name_of(path: str | Path) -> tuple[str, int] | None:
    """(run name, part number) of a recording file name (NAME.mcap = part 1, NAME.p0002.mcap, …)."""
    mt = _PART.match(Path(path).name)
    if mt is None:
        return None
    return mt.group("run"), int(mt.group("part") or 1)


def run_files(path: str | Path) -> list[Path]:
    """Every file of the run ``path`` belongs to (its rotated parts, sitl.recorder), in order."""
    path = Path(path)
    named = run_name_of(path)
    if named is None:
        return [path]
    run = named[0]
    parts = {}
    for candidate in path.parent.glob(glob.escape(run) + "*.mcap*"):
        other = run_name_of(candidate)
        if other is not None and other[0] == run and candidate.is_file():
            parts.setdefault(other[1], candidate)
    return [parts[n] for n in sorted(parts)] or [path]


class LogSet:
    """The files of one rotated run read as one recording, in order (the :class:`LogFile` API).

    Messages are those of each file in turn; ``flights()`` joins a flight split across two files
    (``split`` event in one, ``continued`` start in the next) into one.
    """

    def __init__(self, paths: Iterable[str | Path]):
        self.files = [LogFile(p) for p in paths]
        if not self.files:
            raise LogFileError("no recording files")
        first = self.files[0]
        self.path = first.path
        self.paths = [f.path for f in self.files]
        self.header, self.metadata, self.schemas = first.header, first.metadata, first.schemas
        self.indexed = all(f.indexed for f in self.files)
        self.truncated = any(f.truncated for f in self.files)
        self.stop_reason = next((f.stop_reason for f in self.files if f.stop_reason), None)
        self.message_counts: dict[str, int] = {}
        for f in self.files:
            for topic, n in f.message_counts.items():
                self.message_counts[topic] = self.message_counts.get(topic, 0) + n
        # one channel per (topic, metadata): the parts re-register the same channels
        seen: dict[tuple, Channel] = {}
        for f in self.files:
            for c in f.channels.values():
                seen.setdefault((c.topic, tuple(sorted(c.metadata.items()))), c)
        self.channels = dict(enumerate(seen.values(), 1))
        nonempty = [f for f in self.files if f.message_counts]
        self.start_ns = min((f.start_ns for f in nonempty), default=0)
        self.end_ns = max((f.end_ns for f in nonempty), default=0)

    wall_start_ns = LogFile.wall_start_ns
    sim_time_s = LogFile.sim_time_s
    topics = LogFile.topics

    def messages(self, topics: Iterable[str] | str | None = None) -> Iterator[LogMessage]:
        for f in self.files:
            yield from f.messages(topics)

    def flights(self) -> list[Flight]:
        return join_split_flights([f.flights() for f in self.files])


def join_split_flights(per_file: list[list[Flight]]) -> list[Flight]:
    """The flights of a rotated run's parts (each part's ``flights()``, in order), a flight split by a
    rotation (outcome "split", then ``continued`` in the next part) joined into one."""
    out: list[Flight] = []
    split: dict[int, int] = {}                   # flight number -> its first half's index in out
    for flights in per_file:
        for fl in flights:
            i = split.pop(fl.flight, None) if fl.continued else None
            if i is not None:
                first = out[i]
                out[i] = dataclasses.replace(
                    fl, start_t_s=first.start_t_s, start_ned=first.start_ned, yaw_rad=first.yaw_rad,
                    target_ned=first.target_ned, velocity_ned=first.velocity_ned, roll_rad=first.roll_rad,
                    pitch_rad=first.pitch_rad, rates_frd=first.rates_frd, continued=first.continued,
                    targets=first.targets + fl.targets)
                fl = out[i]
            else:
                out.append(fl)
                i = len(out) - 1
            if fl.outcome == "split":
                split[fl.flight] = i
    return out


def open_recording(path: str | Path) -> LogFile | LogSet:
    """A file alone, or with the other parts of its rotated run when there are any."""
    files = run_files(path)
    return LogFile(path) if len(files) <= 1 else LogSet(files)


@dataclass(frozen=True)
class RecoverResult:
    """What :func:`recover` copied; ``truncated`` tells whether the source lacked its end."""
    messages: int
    schemas: int
    channels: int
    metadata: int
    attachments: int
    truncated: bool
    stop_reason: str | None


def recover(src: str | Path, dst: str | Path) -> RecoverResult:
    """Rewrite recording ``src`` (typically a truncated ``.part``) as a finished, indexed MCAP ``dst``.

    Everything readable is copied in file order: schemas, channels, messages, metadata and
    attachments. ``dst`` must not exist (a recording is never overwritten).
    """
    LogFile(src)                          # a clear error unless src is MCAP
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise ValueError(f"{dst}: recover() needs a destination other than its source")
    counts = {"messages": 0, "schemas": 0, "channels": 0, "metadata": 0, "attachments": 0}
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    salvage = _Salvage(src)               # one linear pass, also over a finished file
    with open(dst, "xb") as out:
        w = Writer(out, chunk_size=1024 * 1024, compression=CompressionType.ZSTD)
        started = False
        for record in salvage.records():
            if isinstance(record, Header):
                w.start(record.profile, record.library)
                started = True
                continue
            if not started:
                w.start()
                started = True
            if isinstance(record, Schema) and record.id not in schema_ids:
                schema_ids[record.id] = w.register_schema(record.name, record.encoding, record.data)
                counts["schemas"] += 1
            elif isinstance(record, Channel) and record.id not in channel_ids:
                channel_ids[record.id] = w.register_channel(record.topic, record.message_encoding,
                                                            schema_ids.get(record.schema_id, 0), record.metadata)
                counts["channels"] += 1
            elif isinstance(record, Message) and record.channel_id in channel_ids:
                w.add_message(channel_ids[record.channel_id], record.log_time, record.data, record.publish_time,
                              record.sequence)
                counts["messages"] += 1
            elif isinstance(record, Metadata):
                w.add_metadata(record.name, record.metadata)
                counts["metadata"] += 1
            elif isinstance(record, Attachment):
                w.add_attachment(record.create_time, record.log_time, record.name, record.media_type, record.data)
                counts["attachments"] += 1
        if not started:
            w.start()
        w.finish()
        out.flush()
        os.fsync(out.fileno())
    return RecoverResult(**counts, truncated=not salvage.complete, stop_reason=salvage.stop_reason)
