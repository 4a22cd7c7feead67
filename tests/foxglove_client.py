"""A small Foxglove WebSocket protocol client (``foxglove.sdk.v1``) on the `websockets` library.

Written from the protocol (github.com/foxglove/ws-protocol, docs/spec.md), independently of the
server: JSON text frames ``serverInfo``, ``advertise``, ``unadvertise``, ``subscribe``; binary
frames opcode 1 (message data: u32 subscription id, u64 log time ns, payload) and 2 (time: u64 ns),
little-endian.

    with FoxgloveClient("ws://127.0.0.1:8765") as c:
        c.wait_for_topics({"/tf", "/vehicle/state"})
        c.subscribe(["/vehicle/state"])
        for topic, log_time_ns, payload in c.messages(timeout=2.0):
            ...

Also a command line for benchmarks, as a separate process (a viewer that reads everything, or
one that subscribes and never reads):

    python tests/foxglove_client.py ws://127.0.0.1:8765 [--stall] [--seconds S]
"""
from __future__ import annotations

import argparse
import json
import signal
import socket
import struct
import sys
import time
from typing import Iterable, Iterator
from urllib.parse import urlsplit

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
_DATA = struct.Struct("<BIQ")          # opcode 1, subscription id, log time
_TIME = struct.Struct("<BQ")           # opcode 2, time


class FoxgloveClient:
    """A connected client; every wait is bounded by its ``timeout``."""

    def __init__(self, url: str, timeout: float = 10.0, max_queue: int | None = 64, rcvbuf: int | None = None):
        """``max_queue`` frames are read ahead by the library's thread; ``rcvbuf``: the socket's receive buffer."""
        host, port = urlsplit(url).hostname, urlsplit(url).port
        deadline = time.monotonic() + timeout
        while True:                    # the server may still be starting
            sock = socket.socket()
            try:
                if rcvbuf is not None:                 # before connect, so the TCP window is this small
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
                sock.settimeout(timeout)
                sock.connect((host, port))
                # __enter__: the connection itself (websockets >= 17.1 wants connect() entered)
                self.ws = connect(url, sock=sock, subprotocols=[SUBPROTOCOL], open_timeout=timeout,
                                  max_queue=max_queue, max_size=None, ping_interval=None).__enter__()
                break
            except OSError:
                sock.close()
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        assert self.ws.subprotocol == SUBPROTOCOL
        self.server_info: dict | None = None
        self.channels: dict[str, dict] = {}          # topic -> advertised channel
        self.time_ns: int | None = None              # the server's last time message
        self._subscriptions: dict[int, str] = {}     # subscription id -> topic
        self._next_sub = 1
        self._pending: list[tuple[str, int, bytes]] = []
        self.closed = False                          # the server closed the connection

    def close(self) -> None:
        self.ws.close()

    def __enter__(self) -> "FoxgloveClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _handle(self, frame) -> tuple[str, int, bytes] | None:
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg["op"] == "serverInfo":
                self.server_info = msg
            elif msg["op"] == "advertise":
                for ch in msg["channels"]:
                    self.channels[ch["topic"]] = ch
            elif msg["op"] == "unadvertise":
                gone = set(msg["channelIds"])
                self.channels = {t: c for t, c in self.channels.items() if c["id"] not in gone}
            return None
        if frame[0] == 1:
            _, sub, log_time = _DATA.unpack_from(frame)
            return self._subscriptions.get(sub, "?"), log_time, bytes(frame[_DATA.size:])
        if frame[0] == 2:
            self.time_ns = _TIME.unpack_from(frame)[1]
        return None

    def _recv(self, timeout: float):
        if self.closed:
            return None
        try:
            return self.ws.recv(timeout=max(timeout, 0.0))
        except TimeoutError:
            return None
        except ConnectionClosed:
            self.closed = True
            return None

    def wait_for_topics(self, topics: Iterable[str], timeout: float = 10.0) -> dict[str, dict]:
        """Until every topic is advertised; returns the advertised channels (AssertionError if not in time)."""
        want = set(topics)
        end = time.monotonic() + timeout
        while not want <= set(self.channels):
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError(f"not advertised within {timeout} s: {sorted(want - set(self.channels))} "
                                     f"(have {sorted(self.channels)})")
            frame = self._recv(min(left, 0.5))
            if frame is not None:
                got = self._handle(frame)
                if got is not None:
                    self._pending.append(got)
        return {t: self.channels[t] for t in want}

    def subscribe(self, topics: Iterable[str]) -> None:
        subs = []
        for topic in topics:
            sid, self._next_sub = self._next_sub, self._next_sub + 1
            self._subscriptions[sid] = topic
            subs.append({"id": sid, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def messages(self, timeout: float) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log time ns, payload) of subscribed messages as they come, for ``timeout`` seconds
        (or until the server closes the connection)."""
        while self._pending:
            yield self._pending.pop(0)
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0 and not self.closed:
            frame = self._recv(min(left, 0.5))
            if frame is not None:
                got = self._handle(frame)
                if got is not None:
                    yield got

    def collect(self, seconds: float) -> list[tuple[str, int, bytes]]:
        return list(self.messages(seconds))


def main() -> int:
    ap = argparse.ArgumentParser(description="Foxglove viewer for benchmarks: subscribe to every topic")
    ap.add_argument("url")
    ap.add_argument("--stall", action="store_true", help="subscribe, then never read again")
    ap.add_argument("--seconds", type=float, default=600.0, help="stop after this long (default 600)")
    args = ap.parse_args()
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    # a stalled viewer: the library's reader thread stops after one queued frame, then the (small)
    # kernel buffers fill and the server sees a client that does not read
    client = FoxgloveClient(args.url, max_queue=1, rcvbuf=4096) if args.stall else FoxgloveClient(args.url)
    client.wait_for_topics(["/vehicle/state"])
    time.sleep(0.5)                                # the other topics' advertisements
    while True:
        frame = client._recv(0.05)
        if frame is None:
            break
        client._handle(frame)
    client.subscribe(list(client.channels))
    print("subscribed", len(client.channels), flush=True)
    n = 0
    end = time.monotonic() + args.seconds
    while not stop and time.monotonic() < end:
        if args.stall:
            time.sleep(0.1)
            continue
        frame = client._recv(0.1)
        if frame is not None and client._handle(frame) is not None:
            n += 1
    print("messages", n, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
