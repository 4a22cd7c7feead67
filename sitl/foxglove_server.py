"""A Foxglove WebSocket server (the `foxglove-sdk` package's) with the recording's schemas.

One role: serve channels whose schemas are exactly a recording's Schema records, publish only
while a client is subscribed, keep the server's clock at the log time, and turn a port that
cannot be served into one clear error. Used by the vehicle's live view (:mod:`sitl.live`),
``log-replay --foxglove`` and the training live view (``agent/training/live.py``); it knows nothing of the
vehicle, so the pilot and the ground tools may use it (DESIGN §1: shared small helpers).
"""
from __future__ import annotations

import logging
import threading

import foxglove
import orjson
from foxglove.websocket import Capability

from sitl.launch import FOXGLOVE_PORT

log = logging.getLogger(__name__)

DEFAULT_PORT = FOXGLOVE_PORT     # Foxglove's own default for a WebSocket connection
BACKLOG = 256            # messages queued per client before its oldest data messages are dropped
STOP_GRACE_S = 3.0       # close() waits this long for the server's clients to be let go


class LiveViewError(RuntimeError):
    """The live view cannot start (port busy, address not local); one line, names the address."""


class _Subscriptions(set):
    """foxglove ServerListener: the (client, channel) subscriptions, kept on the server's threads
    (set.add / set.discard are atomic under the GIL)."""

    def on_subscribe(self, client, channel) -> None:
        self.add((client.id, channel.id))

    def on_unsubscribe(self, client, channel) -> None:       # also on disconnect
        self.discard((client.id, channel.id))


class LiveServer:
    """A Foxglove WebSocket server on ``host:port`` (port 0: any free port; see :attr:`port`)."""

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1", name: str = "quadsitl"):
        self.host = host
        self._context = foxglove.Context()
        self._subscriptions = _Subscriptions()
        try:
            self._server = foxglove.start_server(
                name=name, host=host, port=port, context=self._context, capabilities=[Capability.Time],
                server_listener=self._subscriptions, message_backlog_size=BACKLOG)
        except RuntimeError as e:                      # "FoxgloveError: Failed to bind port: ... (os error 98)"
            reason = str(e).removeprefix("FoxgloveError: ")
            raise LiveViewError(f"cannot serve Foxglove on ws://{host}:{port}: {reason}") from None
        self.port = self._server.port
        self._time_ns = 0
        self._closed = False

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    @property
    def watched(self) -> bool:
        """Some client is subscribed to some channel."""
        return bool(self._subscriptions)

    def channel(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                message_encoding: str = "json", metadata: dict[str, str] | None = None) -> foxglove.Channel:
        """A channel advertised with exactly this schema (as a recording's Schema record holds it)."""
        return foxglove.Channel(topic, message_encoding=message_encoding, context=self._context, metadata=metadata,
                                schema=foxglove.Schema(name=schema_name, encoding=schema_encoding, data=schema_data))

    def json_channel(self, topic: str, schema: dict) -> foxglove.Channel:
        """A JSON channel whose jsonschema is ``schema`` (named by its ``title``), encoded as the recorder does."""
        return self.channel(topic, schema["title"], "jsonschema", orjson.dumps(schema))

    def publish(self, channel: foxglove.Channel, log_time_ns: int, data: bytes) -> None:
        """``data`` on ``channel`` at ``log_time_ns`` (also the server's clock); nothing when nobody subscribed."""
        if self._closed:
            return
        try:
            if log_time_ns > self._time_ns:
                self._time_ns = log_time_ns
                self._server.broadcast_time(log_time_ns)
            if channel.has_sinks():
                channel.log(data, log_time=log_time_ns)
        except Exception as e:  # noqa: BLE001 - the view must never raise into the vehicle's loop
            log.warning("live view stopped: %s", e)
            self.close()

    def restart(self) -> None:
        """A new session (the clients clear their state): for a replay that starts over in time."""
        self._time_ns = 0
        self._server.clear_session()

    def close(self) -> None:
        """Stop serving. Waits at most STOP_GRACE_S: the server's stop waits for each client's
        connection to end, and no client may hold up the process that serves it."""
        if self._closed:
            return
        self._closed = True
        stopping = threading.Thread(target=self._server.stop, name="foxglove-stop", daemon=True)
        stopping.start()
        stopping.join(STOP_GRACE_S)
        if stopping.is_alive():
            log.warning("live view: the Foxglove server had not stopped after %g s; left to end with the process",
                        STOP_GRACE_S)


