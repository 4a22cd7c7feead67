"""The training log as MCAP, beside the checkpoints (one file per `agent-train` invocation).

JSON channels (message encoding ``json``, schema encoding ``jsonschema``), so Foxglove's Plot and
Raw Message panels and our own readers (``sitl.recorder.reader``) open it like a flight recording:

| Topic | One message per | Fields |
|---|---|---|
| ``/train/episode`` | training episode | episode, step, return, final_distance_m, t_s, reason, success, T_min_s |
| ``/train/eval`` | periodic evaluation | episode, step, success_rate, final distance and completion-time statistics |
| ``/train/loss`` | logging interval of updates | step, critic_loss, actor_loss, updates |
| ``/train/event`` | notable event | step, text (resumed, vehicle restarted, link lost, ...) |

Metadata records ``config`` (agent, task and run settings, as JSON strings) and ``run`` (command
line, versions). log_time = publish_time = wall clock (ns since the Unix epoch).

Crash safety as in the vehicle's recorder (DESIGN §4): zstd chunks, a flush about every second of
wall clock, the file is written as ``NAME.mcap.part`` and renamed to ``NAME.mcap`` by
:meth:`TrainLog.close`; a killed trainer leaves a ``.part`` that tolerant readers still read up to
the last flush.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import orjson
from mcap.writer import CompressionType, Writer

FLUSH_PERIOD_S = 1.0   # wall clock between flushes: the most a kill -9 can lose

_NUM = {"type": "number"}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_STATS = {"type": ["object", "null"], "properties": {k: _NUM for k in ("min", "max", "mean", "std")}}

SCHEMAS = {
    "/train/episode": ("agent.TrainEpisode", {
        "episode": _INT, "step": _INT, "return": _NUM, "final_distance_m": _NUM, "t_s": _NUM,
        "reason": _STR, "success": {"type": "boolean"}, "T_min_s": _NUM, "steps_per_s": _NUM}),
    "/train/eval": ("agent.TrainEval", {
        "episode": _INT, "step": _INT, "episodes": _INT, "success_rate": _NUM, "mean_return": _NUM,
        "final_distance_m": _STATS, "completion_time_s": _STATS, "time_over_tmin_mean": _NUM}),
    "/train/loss": ("agent.TrainLoss", {
        "step": _INT, "updates": _INT, "critic_loss": _NUM, "actor_loss": _NUM}),
    "/train/event": ("agent.TrainEvent", {"step": _INT, "text": _STR}),
}


class TrainLog:
    """Append-only MCAP training log; ``close()`` finishes it (also safe to call twice)."""

    def __init__(self, out_dir: str | Path, config: dict[str, object], name: str | None = None):
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        name = name or time.strftime("train-%Y%m%d-%H%M%S")
        self.path = out_dir / f"{name}.mcap"
        self.part_path = out_dir / f"{name}.mcap.part"
        self._file = open(self.part_path, "wb")
        self._writer = Writer(self._file, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="quadsitl-agent")
        self._channels: dict[str, int] = {}
        for topic, (schema_name, props) in SCHEMAS.items():
            schema = {"title": schema_name, "type": "object", "properties": props}
            sid = self._writer.register_schema(name=schema_name, encoding="jsonschema",
                                               data=orjson.dumps(schema))
            self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="json",
                                                                  schema_id=sid)
        self._writer.add_metadata("config", {k: orjson.dumps(v, default=str).decode() for k, v in config.items()})
        self._writer.add_metadata("run", {"argv": " ".join(sys.argv), "python": sys.version.split()[0],
                                          "pid": str(os.getpid())})
        self._seq = 0
        self._last_flush = time.monotonic()
        self._writer.flush()
        self._closed = False

    def _add(self, topic: str, record: dict) -> None:
        t_ns = time.time_ns()
        self._seq += 1
        self._writer.add_message(channel_id=self._channels[topic], log_time=t_ns, publish_time=t_ns,
                                 data=orjson.dumps(record), sequence=self._seq)
        now = time.monotonic()
        if now - self._last_flush >= FLUSH_PERIOD_S:
            self._writer.flush()
            self._last_flush = now

    def episode(self, **record) -> None:
        self._add("/train/episode", record)

    def evaluation(self, **record) -> None:
        self._add("/train/eval", record)

    def loss(self, **record) -> None:
        self._add("/train/loss", record)

    def event(self, step: int, text: str) -> None:
        self._add("/train/event", {"step": step, "text": text})

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        self._file.close()
        os.replace(self.part_path, self.path)
