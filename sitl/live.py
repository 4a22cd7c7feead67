"""Live view (DESIGN §4): the recording's topics served over the Foxglove WebSocket protocol.

    sitl-run --lockstep --foxglove            # ws://127.0.0.1:8765; Foxglove: Open connection ->
                                              # Foxglove WebSocket, then import gcs_tools/layouts/quadsitl.json

The server is `foxglove-sdk`'s (a Rust WebSocket server on its own threads, protocol
``foxglove.sdk.v1``): no hand-written server here. Three pieces:

* :class:`LiveServer` — one server in its own ``foxglove.Context``: channels with exactly the
  recording's schemas (name, encoding and bytes), :meth:`LiveServer.publish` that hands a payload
  over only when some client subscribed to its channel, and the server's clock (``Time``
  capability) set to the messages' log time, so the app's timeline is the recording's (wall-clock
  start of the run + sim time) and the 3D panel finds its transforms. Used by the vehicle's view,
  by ``log-replay --foxglove`` (the recorded payloads as they are) and by ``agent-train
  --foxglove`` (its own topics, :mod:`agent.training.live`).
* :class:`LiveView` — the vehicle's view: a :class:`sitl.recorder.Recorder` whose writer is the
  server, so the live payloads are built by the recorder's own code and equal the recording's.
  Topics ``/vehicle/state``, ``/flight``, ``/tf``, ``/vehicle/pose``, ``/vehicle/path``,
  ``/scene``, ``/log``, ``/vehicle/gps`` (not the raw ``/mavlink/*`` datagrams).
* :func:`tee` — the recorder and the live view in the endpoint's one recorder slot.

Never slowing the flight: the vehicle's loop only ever hands bytes to the SDK, which queues
them per client (``BACKLOG`` messages; when a client does not read, its oldest data messages are
dropped) and sends them from its own threads. The per-step state is looked at only while a
client is subscribed, and then at most ``RATE_HZ`` times per second of wall clock, however fast
lockstep steps (thousands per second); flight events and log lines all go out as they happen.
The trail, GPS fix and scene keep the recorder's sim-time rates (at most that often, too).
Connecting, disconnecting or stalling a viewer changes nothing in the flight or the recording:
the recorder is always called first and the view never raises into the loop.
"""
from __future__ import annotations

import logging
import time

import foxglove

from sitl.foxglove_server import DEFAULT_PORT, LiveServer, LiveViewError  # noqa: F401 (sitl-run imports them here)
from sitl.recorder import Recorder

log = logging.getLogger(__name__)

RATE_HZ = 30.0           # wall-clock rate of the live state/poses: smooth to the eye, ~0 cost per step


class _RecorderWriter:
    """The writer interface `sitl.recorder.Recorder` writes through, on a :class:`LiveServer`."""

    def __init__(self, server: LiveServer):
        self._server = server
        self._schemas: list[tuple[str, str, bytes]] = []
        self._channels: list[foxglove.Channel | None] = [None]     # MCAP-style ids from 1

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        self._schemas.append((name, encoding, data))
        return len(self._schemas)

    def register_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]) -> int:
        name, encoding, data = self._schemas[schema_id - 1]
        self._channels.append(self._server.channel(topic, name, encoding, data, message_encoding, metadata))
        return len(self._channels) - 1

    def add(self, channel_id: int, log_time: int, data: bytes) -> None:
        self._server.publish(self._channels[channel_id], log_time, data)


class LiveView:
    """The vehicle's live view on ``ws://host:port``, with the recorder's interface (module docstring).

    ``config``, ``wall_start_ns``, ``origin`` and ``target_radius_m`` are the recorder's, so
    payloads and log times equal the recording's.
    """

    def __init__(self, config: dict, wall_start_ns: int, *, port: int = DEFAULT_PORT, host: str = "127.0.0.1",
                 origin: tuple[float, float, float] | None = None, target_radius_m: float = 0.5,
                 rate_hz: float = RATE_HZ):
        self.server = server = LiveServer(port, host)          # LiveViewError when it cannot serve there
        # pose_rate_hz: every wall-clock tick draws the pose (the recorder's 50 Hz of sim time would
        # drop ticks when the sim runs slower than real time)
        self._rec = Recorder(None, None, config, wall_start_ns, origin=origin, target_radius_m=target_radius_m,
                             pose_rate_hz=1000.0, sink=_RecorderWriter(server))
        self._period_s = 1.0 / rate_hz
        self._next_s = 0.0

    def state(self, t_us: int, state: dict) -> None:
        """Every control step; looked at only while watched, at most ``rate_hz`` per second of wall clock."""
        if not self.server.watched:
            return
        now = time.monotonic()
        if now < self._next_s:
            return
        # keep the phase (an average of rate_hz when steps come every 20 ms), unless a tick was missed
        self._next_s = now + self._period_s if now - self._next_s > self._period_s else self._next_s + self._period_s
        self._rec.state(t_us, state)

    def flight_start(self, t_us: int, flight: int, start_ned, yaw: float, target_ned, **motion) -> None:
        """As the recorder's: ``motion`` = the start's velocity_ned, phi, theta, rates_frd (reset in motion)."""
        self._rec.flight_start(t_us, flight, start_ned, yaw, target_ned, **motion)

    def target(self, t_us: int, target_ned) -> None:
        self._rec.target(t_us, target_ned)

    def flight_end(self, t_us: int, flight: int, reason: str, final_distance_m: float, min_distance_m: float,
                   reached: bool) -> None:
        self._rec.flight_end(t_us, flight, reason, final_distance_m, min_distance_m, reached)

    def log(self, t_us: int, level: str | int, text: str) -> None:
        self._rec.log(t_us, level, text)

    def mode(self, t_us: int, flight: int, mode: str, reason: str) -> None:
        self._rec.mode(t_us, flight, mode, reason)

    def mavlink_in(self, t_us: int, datagram: bytes, peer=None) -> None:
        """Raw MAVLink is recorded, not served live."""

    def mavlink_out(self, t_us: int, datagram: bytes, peer=None) -> None:
        """Raw MAVLink is recorded, not served live."""

    def poll(self) -> None:
        """Nothing to flush: the server sends on its own threads."""

    def close(self) -> None:
        self.server.close()


class _Tee:
    """The recorder and the live view behind one recorder interface; the recorder always first."""

    def __init__(self, recorder: Recorder, live: LiveView):
        self.recorder, self.live = recorder, live
        self.mavlink_in = recorder.mavlink_in           # bound methods: no extra call per datagram
        self.mavlink_out = recorder.mavlink_out
        self.poll = recorder.poll

    def state(self, t_us: int, state: dict) -> None:
        self.recorder.state(t_us, state)
        self.live.state(t_us, state)

    def flight_start(self, *args, **kwargs) -> None:
        self.recorder.flight_start(*args, **kwargs)
        self.live.flight_start(*args, **kwargs)

    def target(self, *args, **kwargs) -> None:
        self.recorder.target(*args, **kwargs)
        self.live.target(*args, **kwargs)

    def flight_end(self, *args, **kwargs) -> None:
        self.recorder.flight_end(*args, **kwargs)
        self.live.flight_end(*args, **kwargs)

    def log(self, *args, **kwargs) -> None:
        self.recorder.log(*args, **kwargs)
        self.live.log(*args, **kwargs)

    def mode(self, *args, **kwargs) -> None:
        self.recorder.mode(*args, **kwargs)
        self.live.mode(*args, **kwargs)

    def close(self):
        try:
            return self.recorder.close()
        finally:
            self.live.close()


def tee(recorder: Recorder | None, live: LiveView | None):
    """What the endpoint records to: both, either one, or None."""
    if recorder is None or live is None:
        return recorder if live is None else live
    return _Tee(recorder, live)
