"""A lean, indexed, zstd-chunked MCAP writer for the recorder's hot path, and the ``mcap`` library's
Writer behind the same interface (the tested fallback, ``writer: mcap`` in the recorder).

Why a lean writer on the hot path
---------------------------------
The vehicle runs lockstep at thousands of control steps per second and recording must stay
under 10 % of a step (~25 µs for the state, the command datagram, the reply datagrams and the
viz topics). ``mcap.Writer.add_message`` costs 3.7–5.6 µs per message here (profiled: a
``Message`` dataclass, four ``struct.pack`` calls and two seeks per record in ``RecordBuilder``,
the per-message statistics and index bookkeeping; ``enable_crcs``, ``index_types`` and
compression change it by < 10 %), i.e. 25–35 µs for the five or six messages of one step.
:class:`_McapWriter` packs a Message record with one precompiled ``struct`` into the open chunk
(0.7–1.2 µs, bench/bench_recorder.py) and does the index bookkeeping once per chunk; the other
records (header, schema, channel, chunk, metadata, summary, footer) are serialized by
``mcap.records``. The output is standard indexed MCAP (zstd chunks, message indexes, chunk
indexes, statistics, summary offsets), checked by the tests with ``mcap``'s readers.

Chunks in the background
------------------------
Compressing and writing a closed 512 KiB chunk takes 0.8-1.8 ms, about a fifth of the
recording's cost per lockstep step when it ran on the vehicle's thread. It runs on a thread of
its own (zstd, zlib's crc32 and the file's write let go of the GIL), one chunk at a time: the
next chunk, any other record written here, ``flush`` and ``finish`` wait for it first, so the
file's order is the order of the calls, and its write error (OSError) is raised by the next of
those calls on the recorder's thread. The thread is started once per file and fed by a queue:
starting one per chunk cost the vehicle's thread ~0.5 ms a chunk (``Thread.start`` waits until
the new thread runs), ~3 µs per lockstep step, a quarter of the recording's cost. A killed
process loses what it lost before: the open chunk and the one in flight, at most
``flush_period_s`` of data (the recorder's flush waits).
"""
from __future__ import annotations

import queue
import struct
import threading
import zlib

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Header, Metadata,
                          MetadataIndex, Schema, Statistics, SummaryOffset)


_MESSAGE = struct.Struct("<BQHIQQ")    # Message record (op 0x05): opcode, length, channel_id, sequence, log_time, publish_time
_MESSAGE_INDEX = struct.Struct("<BQHI")  # MessageIndex record (op 0x07): opcode, length, channel_id, records bytes
_MAGIC = b"\x89MCAP0\r\n"


class McapWriter:
    """Indexed, zstd-chunked MCAP to a binary stream; Message and MessageIndex records packed here, all others
    by mcap.records.

    Schema and Channel records go to the data section outside chunks, before any message of
    theirs, so a linear reader of a truncated file meets them first. Any OSError propagates.
    """

    def __init__(self, stream, chunk_size: int, library: str):
        self._f = stream
        self._offset = 0                                  # bytes handed to the stream so far
        self._chunk_size = chunk_size
        self._chunk = bytearray()
        self._index: list[list[int]] = [[]]               # per channel id: [log_time, offset in chunk, ...]
        self._zstd = zstandard.ZstdCompressor(level=1)   # on recorded chunks: 1.6x faster than level 3, same ratio
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}
        self._start_time: int | None = None
        self._end_time = 0
        self._jobs: queue.Queue | None = None             # chunks for the writer thread (made at the first)
        self._job_error: OSError | None = None
        self._write(_MAGIC)
        self._write_record(Header(profile="", library=library))

    @property
    def offset(self) -> int:
        """Bytes handed to the stream so far."""
        return self._offset

    def _write(self, data: bytes) -> None:
        """Write a record of this thread's (schema, channel, metadata, summary): after the chunk in flight."""
        self._wait()
        self._put(data)

    def _put(self, data: bytes) -> None:
        self._f.write(data)
        self._offset += len(data)

    def _write_record(self, record) -> int:
        """Write one record to the data section; returns its offset."""
        rb = RecordBuilder()
        record.write(rb)
        self._wait()                                      # the offset after the chunk in flight
        offset = self._offset
        self._put(rb.end())
        return offset

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._write_record(schema)
        self._schemas.append(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]) -> int:
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=metadata)
        self._write_record(channel)
        self._channels.append(channel)
        self._index.append([])
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        rb = RecordBuilder()
        Metadata(name=name, metadata=data).write(rb)
        record = rb.end()
        self._wait()                                      # the offset after the chunk in flight
        self._metadata_indexes.append(MetadataIndex(offset=self._offset, length=len(record), name=name))
        self._put(record)

    def add(self, channel_id: int, log_time: int, data: bytes, _pack=_MESSAGE.pack) -> None:
        """Append one message (log_time = publish_time) to the open chunk; the hot path (0.7 µs
        here, 1.1-1.2 µs with two list appends and a global lookup)."""
        chunk = self._chunk
        self._index[channel_id] += (log_time, len(chunk))
        chunk += _pack(0x05, 22 + len(data), channel_id, 0, log_time, log_time)
        chunk += data
        if len(chunk) >= self._chunk_size:
            self.close_chunk()

    def close_chunk(self) -> None:
        """Close the open chunk (nothing if empty): compressed and written with its message indexes
        on a thread of its own, while the vehicle steps on (module docstring: "Chunks in the background")."""
        if not self._chunk:
            return
        data, indexes = bytes(self._chunk), self._index
        self._chunk, self._index = bytearray(), [[] for _ in indexes]   # reset first: never writes a chunk twice
        self._wait()                                      # one chunk in flight: chunks reach the file in order
        if self._jobs is None:
            self._jobs = queue.Queue()
            threading.Thread(target=self._work, args=(self._jobs,), name="mcap-chunk", daemon=True).start()
        self._jobs.put((data, indexes))

    def _work(self, jobs: queue.Queue) -> None:
        """The writer thread: chunks in order until None (``finish``)."""
        while True:
            job = jobs.get()
            try:
                if job is None:
                    return
                self._write_chunk(*job)
            finally:
                jobs.task_done()

    def _wait(self) -> None:
        """Until the chunk in flight is in the file; its write error (OSError), if any, is raised here."""
        if self._jobs is not None:
            self._jobs.join()
        error, self._job_error = self._job_error, None
        if error is not None:
            raise error

    def _write_chunk(self, data: bytes, indexes: list[list[int]]) -> None:
        """On the chunk's thread (zstd and zlib let go of the GIL): compress, write, index."""
        try:
            used = [(cid, index) for cid, index in enumerate(indexes) if index]
            start = min(min(index[0::2]) for _, index in used)
            end = max(max(index[0::2]) for _, index in used)
            compressed = self._zstd.compress(data)
            rb = RecordBuilder()
            Chunk(compression="zstd", data=compressed, message_start_time=start, message_end_time=end,
                  uncompressed_crc=zlib.crc32(data), uncompressed_size=len(data)).write(rb)
            chunk_record = rb.end()
            chunk_offset = self._offset
            index_offsets = {}
            index_records = []
            position = chunk_offset + len(chunk_record)
            for cid, index in used:
                n = len(index)                                # 2 u64 (log_time, offset) per message
                record = _MESSAGE_INDEX.pack(0x07, 6 + 8 * n, cid, 8 * n) + struct.pack(f"<{n}Q", *index)
                index_offsets[cid] = position
                position += len(record)
                index_records.append(record)
                self._counts[cid] = self._counts.get(cid, 0) + n // 2
            index_data = b"".join(index_records)
            self._put(chunk_record)
            self._put(index_data)
            self._chunk_indexes.append(ChunkIndex(
                message_start_time=start, message_end_time=end, chunk_start_offset=chunk_offset,
                chunk_length=len(chunk_record), message_index_offsets=index_offsets,
                message_index_length=len(index_data), compression="zstd",
                compressed_size=len(compressed), uncompressed_size=len(data)))
            self._start_time = start if self._start_time is None else min(self._start_time, start)
            self._end_time = max(self._end_time, end)
        except BaseException as e:                        # handed to the recorder's thread by _wait()
            self._job_error = e if isinstance(e, OSError) else OSError(f"chunk writer: {e!r}")

    def flush(self) -> None:
        self.close_chunk()
        self._wait()
        self._f.flush()

    def finish(self) -> None:
        """Last chunk, DataEnd, summary (schemas, channels, statistics, indexes), summary offsets, footer."""
        self.close_chunk()
        self._wait()
        self._write_record(DataEnd(data_section_crc=0))
        summary_start = self._offset
        rb = RecordBuilder()
        offsets = []
        groups = [(Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, self._channels),
                  (Opcode.STATISTICS, [self._statistics()]), (Opcode.CHUNK_INDEX, self._chunk_indexes),
                  (Opcode.METADATA_INDEX, self._metadata_indexes)]
        for opcode, records in groups:
            group_start = rb.count
            for record in records:
                record.write(rb)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + group_start,
                                         group_length=rb.count - group_start))
        summary_offset_start = summary_start + rb.count
        for offset in offsets:
            offset.write(rb)
        summary = rb.end()
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))   # summary + footer up to its crc field
        self._write(summary)
        self._write(footer_head + struct.pack("<I", crc))
        self._write(_MAGIC)
        self._f.flush()
        if self._jobs is not None:
            self._jobs.put(None)                          # the writer thread ends
            self._jobs = None

    def _statistics(self) -> Statistics:
        return Statistics(
            message_count=sum(self._counts.values()), schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=0, metadata_count=len(self._metadata_indexes),
            chunk_count=len(self._chunk_indexes), message_start_time=self._start_time or 0,
            message_end_time=self._end_time, channel_message_counts=dict(sorted(self._counts.items())))




class LibraryWriter:
    """The ``mcap`` package's Writer behind :class:`McapWriter`'s interface: the fallback
    (``writer: mcap``), standard and maintained, 3-5x slower per message (module docstring)."""

    def __init__(self, stream, chunk_size: int, library: str):
        from mcap.writer import CompressionType, Writer
        self._f = stream
        self._w = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._w.start(profile="", library=library)

    @property
    def offset(self) -> int:
        """Bytes handed to the stream so far."""
        return self._f.tell()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        return self._w.register_schema(name=name, encoding=encoding, data=data)

    def register_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]) -> int:
        return self._w.register_channel(topic=topic, message_encoding=message_encoding, schema_id=schema_id,
                                        metadata=metadata)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._w.add_metadata(name, data)

    def add(self, channel_id: int, log_time: int, data: bytes) -> None:
        self._w.add_message(channel_id=channel_id, log_time=log_time, data=data, publish_time=log_time)

    def flush(self) -> None:
        self._w.flush()

    def finish(self) -> None:
        self._w.finish()
        self._f.flush()


WRITERS = {"lean": McapWriter, "mcap": LibraryWriter}
