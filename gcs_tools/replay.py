"""log-replay: play a recording back to ground stations as if the vehicle were live, or export a tlog.

    log-replay REC.mcap --out udp:127.0.0.1:14550            # to QGroundControl listening on 14550
    log-replay REC.mcap --flight 3 --speed 4 --out udp:127.0.0.1:14551 --out udp:10.0.0.7:14550
    log-replay REC.mcap --serve 14560 --loop                 # like sitl-run: serve whoever connects
    log-replay REC.mcap --flight 3 --tlog flight3.tlog       # MAVProxy/QGC telemetry log, no sending
    log-replay REC.mcap --flight 3 --foxglove                # to the Foxglove app on ws://127.0.0.1:8765

What is sent: the vehicle's recorded ``/mavlink/out`` datagrams to one peer of the recording
(``--peer``; by default the peer that received the most, i.e. the pilot in lockstep, which got
the streams and every lockstep reply), at the recorded pace: log time is the run's wall-clock
start + sim time, so a lockstep run replays at sim-time pace (``--speed`` scales it).
Each datagram is sent as recorded (MAVLink 2 signatures removed). Ground stations declare a link
lost after ~3 s without HEARTBEAT; when the recorded heartbeats are sparser than 1.5 s of replay
wall clock (a lockstep run that went faster than real time, or ``--speed`` below 1) the last
recorded HEARTBEAT is sent again (and one opens a replay that would not start with one). Inserting frames would break the vehicle's
sequence numbers, so from the first inserted heartbeat on (and across ``--loop`` restarts) the
frames are renumbered to stay continuous: ground stations then count no loss that never happened.

``--out udp:HOST:PORT`` pushes to a ground station that listens (QGroundControl's default UDP
link listens on 14550; MAVProxy ``--master=udpin:HOST:PORT``; MAVSDK ``udpin://HOST:PORT``).
``--serve PORT`` binds the port and sends to every peer that writes to it, as sitl-run does
(MAVProxy ``--master=udpout:127.0.0.1:PORT``, MAVSDK ``udpout://127.0.0.1:PORT``); what peers
send is ignored. Ctrl-C stops.

``--tlog PATH`` writes the same window as a MAVProxy telemetry log: for every MAVLink frame
(datagrams split into frames), an 8-byte big-endian timestamp in µs since the Unix epoch (the
log time) followed by the raw frame; both directions of the chosen peer (``/mavlink/out`` and
``/mavlink/in``), in time order, signatures removed, as recorded (no inserted heartbeats).
pymavlink's ``mavutil.mavlink_connection(PATH)``, ``mavlogdump.py``, MAVExplorer and
QGroundControl read it. Without ``--out``/``--serve`` only the tlog is written.

``--foxglove [PORT]`` serves the recording to the Foxglove app as ``sitl-run --foxglove`` serves a
live flight (`sitl.live`; default port 8765, ``--bind`` for the address): every JSON topic of the
window (a flight recording: ``/vehicle/state``, ``/flight``, ``/tf``, ``/vehicle/pose``,
``/vehicle/path``, ``/scene``, ``/log``, ``/vehicle/gps``) with its recorded schema, each message's
recorded bytes at its recorded log time, at the recorded pace × ``--speed``, the server's clock
following. Playing starts when a client subscribes; ``--loop`` starts over with a new session
(the app clears its state, time goes back). The shipped layout works on it as on the file.
"""
from __future__ import annotations

import argparse
import collections
import select
import signal
import socket
import struct
import sys
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from gcs_tools.recording import FlightWindow, Recording
from sitl.live import DEFAULT_PORT, LiveServer, LiveViewError
from sitl.recorder.reader import LogFileError
from sitl import wire

HEARTBEAT_KEEP_S = 1.5       # wall clock between heartbeats seen by the ground station, at most
                             # (clients time out after 3 s, MAVSDK/QGC; a 1 Hz recording never triggers it)
PEER_TIMEOUT_S = 10.0        # --serve: a peer silent this long is dropped (as sitl-run does)
DRAIN_S = 1.0                # --foxglove: the server lives this long after the last message, to send it
_TLOG_STAMP = struct.Struct(">Q")


@dataclass
class Frame:
    """One MAVLink frame of a recorded datagram."""
    name: str
    src: tuple[int, int]         # (sysid, compid)
    seq: int
    msg: object                  # the decoded pymavlink message (to renumber it)
    raw: bytes


def split_frames(datagram: bytes) -> list[Frame]:
    """The MAVLink 2 frames of one datagram, signatures stripped; undecodable bytes are dropped."""
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    out = []
    for m in mav.parse_buffer(wire.strip_signatures(datagram)) or []:
        if m.get_type() == "BAD_DATA":
            continue
        out.append(Frame(m.get_type(), (m.get_srcSystem(), m.get_srcComponent()), m.get_seq(), m,
                         bytes(m.get_msgbuf())))
    return out


# ---------------------------------------------------------------------------------------------
# What to replay

def peer_counts(rec: Recording, window: FlightWindow | None) -> collections.Counter:
    """Datagrams sent to each recorded peer ('host:port') within the window."""
    return collections.Counter(m.channel_metadata.get("peer", "") for m in rec.messages(["/mavlink/out"], window))


def choose_peer(rec: Recording, window: FlightWindow | None, peer: str | None) -> str:
    counts = peer_counts(rec, window)
    if not counts:
        raise ValueError(f"{rec.path.name}: no /mavlink/out datagrams in the chosen window")
    if peer is None:
        return counts.most_common(1)[0][0]
    if peer not in counts:
        have = ", ".join(f"{p or '(unnamed)'} ({n})" for p, n in counts.most_common())
        raise ValueError(f"{rec.path.name}: no datagrams to peer {peer}; peers: {have}")
    return peer


def datagrams(rec: Recording, window: FlightWindow | None, peer: str):
    """(log time ns, datagram) sent to ``peer`` in the window, in log-time order."""
    for m in rec.messages(["/mavlink/out"], window):
        if m.channel_metadata.get("peer", "") == peer:
            yield m.log_time_ns, m.data


# ---------------------------------------------------------------------------------------------
# tlog export

def write_tlog(rec: Recording, path: str, window: FlightWindow | None, peer: str) -> int:
    """Write the window as a tlog (see the module docstring); returns the number of frames."""
    records = []
    for order, topic in enumerate(("/mavlink/in", "/mavlink/out")):
        for i, m in enumerate(rec.messages([topic], window)):
            # received datagrams the recorder could not attribute (no peer) belong to every view
            if m.channel_metadata.get("peer", "") in (peer, "" if topic == "/mavlink/in" else peer):
                records.append((m.log_time_ns, order, i, m.data))
    records.sort(key=lambda r: r[:3])          # time order; a command before the reply it caused
    n = 0
    with open(path, "wb") as f:
        for t, _, _, dg in records:
            stamp = _TLOG_STAMP.pack(t // 1000)
            for fr in split_frames(dg):
                f.write(stamp + fr.raw)
                n += 1
    return n


# ---------------------------------------------------------------------------------------------
# Live replay

def parse_out(text: str) -> tuple[str, int]:
    """'udp:HOST:PORT' (or 'HOST:PORT') -> (host, port)."""
    spec = text[4:] if text.startswith("udp:") else text
    host, _, port = spec.rpartition(":")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"--out {text!r}: expected udp:HOST:PORT") from None
    if not host or not 0 < p < 65536:
        raise ValueError(f"--out {text!r}: expected udp:HOST:PORT")
    return host, p


class Sender:
    """The replaying vehicle: UDP socket, destinations, heartbeat keeper, continuous numbering."""

    def __init__(self, outs: list[tuple[str, int]], serve: tuple[str, int] | None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if serve is not None:
            self.sock.bind(serve)
        self.sock.setblocking(False)
        self.outs = list(outs)
        self.serving = serve is not None
        self.peers: dict[tuple[str, int], float] = {}    # served peer -> last heard (monotonic)
        self.last_heartbeat: Frame | None = None
        self.last_hb_sent = -1e9
        self.renumber = False
        self._next_seq: dict[tuple[int, int], int] = {}
        self._packer: dict[tuple[int, int], mavlink2.MAVLink] = {}
        self.sent_datagrams = 0
        self.sent_frames = 0
        self.inserted_heartbeats = 0

    def poll_peers(self, timeout: float) -> None:
        """Wait up to ``timeout`` s; in --serve mode, learn the peers that write to us."""
        if not self.serving:
            if timeout > 0:
                time.sleep(timeout)
            return
        ready, _, _ = select.select([self.sock], [], [], max(0.0, timeout))
        now = time.monotonic()
        while ready:
            try:
                _, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionResetError:
                continue
            self.peers[addr] = now
        for addr, seen in list(self.peers.items()):
            if now - seen > PEER_TIMEOUT_S:
                del self.peers[addr]

    def _send(self, data: bytes) -> None:
        for dest in self.outs + list(self.peers):
            try:
                self.sock.sendto(data, dest)
            except OSError:
                pass                              # nobody listening (yet): UDP, like a live vehicle
        self.sent_datagrams += 1

    def _number(self, fr: Frame) -> bytes:
        if not self.renumber:
            self._next_seq[fr.src] = (fr.seq + 1) % 256
            return fr.raw
        seq = self._next_seq.get(fr.src, fr.seq)
        self._next_seq[fr.src] = (seq + 1) % 256
        mav = self._packer.get(fr.src)
        if mav is None:
            mav = self._packer[fr.src] = mavlink2.MAVLink(None, srcSystem=fr.src[0], srcComponent=fr.src[1])
        mav.seq = seq
        return fr.msg.pack(mav)

    def send_datagram(self, frames: list[Frame], now: float) -> None:
        for fr in frames:
            if fr.name == "HEARTBEAT":
                self.last_heartbeat = fr
                self.last_hb_sent = now
        self._send(b"".join(self._number(fr) for fr in frames))
        self.sent_frames += len(frames)

    def open_with(self, heartbeat: Frame, seq: int) -> None:
        mav = mavlink2.MAVLink(None, srcSystem=heartbeat.src[0], srcComponent=heartbeat.src[1])
        mav.seq = seq
        self._send(heartbeat.msg.pack(mav))
        self.sent_frames += 1
        self.inserted_heartbeats += 1
        self.last_heartbeat = heartbeat
        self.last_hb_sent = time.monotonic()

    def keep_heartbeat(self, now: float) -> None:
        """Re-send the last recorded HEARTBEAT if the ground station has not had one for 1 s."""
        if self.last_heartbeat is None or now - self.last_hb_sent < HEARTBEAT_KEEP_S:
            return
        self.renumber = True
        self.last_hb_sent = now
        self.inserted_heartbeats += 1
        self._send(self._number(self.last_heartbeat))
        self.sent_frames += 1

    def restart(self) -> None:
        """A --loop restart: the recording's numbers start over, ours continue."""
        if self._next_seq:
            self.renumber = True

    def close(self) -> None:
        self.sock.close()


def replay(segment: list[tuple[int, list[Frame]]], sender: Sender, speed: float, loop: bool,
           log=None) -> None:
    """Send ``segment`` ((log time ns, frames) per datagram) at its recorded pace / ``speed``."""
    if not segment:
        return
    t_first = segment[0][0]
    first = next((fr for _, frames in segment for fr in frames if fr.name == "HEARTBEAT"), None)
    opens = any(fr.name == "HEARTBEAT" for fr in segment[0][1])
    if first is not None and not opens:
        # a window that starts between two recorded heartbeats opens with the first one, numbered
        # just before the vehicle's first frame so that the sequence stays continuous
        seq0 = next((fr.seq for _, frames in segment for fr in frames if fr.src == first.src), first.seq)
        sender.open_with(first, (seq0 - 1) % 256)
    while True:
        wall0 = time.monotonic()
        for t, frames in segment:
            due = wall0 + (t - t_first) / 1e9 / speed
            while True:
                now = time.monotonic()
                sender.keep_heartbeat(now)
                if now >= due:
                    break
                sender.poll_peers(min(due - now, HEARTBEAT_KEEP_S / 4))
            sender.send_datagram(frames, time.monotonic())
        if log:
            log(f"replayed {len(segment)} datagrams ({sender.sent_frames} frames, "
                f"{sender.inserted_heartbeats} heartbeats kept up) in {time.monotonic() - wall0:.2f} s")
        if not loop:
            return
        sender.restart()


# ---------------------------------------------------------------------------------------------
# Foxglove

def foxglove_segment(rec: Recording, window: FlightWindow | None, server: LiveServer) -> list[tuple]:
    """(log time ns, live channel, recorded bytes) of every JSON topic in the window, in log-time order;
    each topic advertised on ``server`` with its recorded schema."""
    topics = sorted({c.topic for c in rec.log.channels.values() if c.message_encoding == "json"})
    messages = [(m.log_time_ns, m.topic, m.data) for m in rec.messages(topics, window)]
    channels = {}
    for c in rec.log.channels.values():        # complete now, also for a truncated file read linearly
        if c.topic in topics and c.topic not in channels:
            schema = rec.log.schemas.get(c.schema_id)
            channels[c.topic] = server.channel(c.topic, schema.name if schema else "", schema.encoding if schema else "",
                                               schema.data if schema else b"", c.message_encoding, dict(c.metadata))
    return [(t, channels[topic], data) for t, topic, data in messages]


def serve_foxglove(segment: list[tuple], server: LiveServer, speed: float, loop: bool, log=None) -> None:
    """Publish ``segment`` at its recorded pace / ``speed``, once a client has subscribed."""
    if not segment:
        return
    while not server.watched:
        time.sleep(0.05)
    time.sleep(0.5)                            # the app subscribes panel by panel
    t_first = segment[0][0]
    while True:
        wall0 = time.monotonic()
        for t, channel, data in segment:
            delay = wall0 + (t - t_first) / 1e9 / speed - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            server.publish(channel, t, data)
        if log:
            log(f"replayed {len(segment)} messages in {time.monotonic() - wall0:.2f} s")
        if not loop:
            return
        server.restart()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="log-replay", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recording", help="a flight recording (.mcap or .mcap.part)")
    ap.add_argument("--flight", type=int, metavar="N", help="replay only flight N (default: the whole recording)")
    ap.add_argument("--speed", type=float, default=1.0, help="playback speed factor (default 1 = recorded pace)")
    ap.add_argument("--out", action="append", default=[], metavar="udp:HOST:PORT",
                    help="send to a ground station listening there (repeatable)")
    ap.add_argument("--serve", type=int, metavar="PORT",
                    help="bind 127.0.0.1:PORT (see --bind) and send to every peer that writes to it")
    ap.add_argument("--bind", default="127.0.0.1", help="address for --serve and --foxglove (default 127.0.0.1)")
    ap.add_argument("--foxglove", nargs="?", type=int, const=DEFAULT_PORT, metavar="PORT",
                    help=f"serve the recording to the Foxglove app on ws://BIND:PORT (default {DEFAULT_PORT})")
    ap.add_argument("--loop", action="store_true", help="start over at the end, until Ctrl-C")
    ap.add_argument("--tlog", metavar="PATH", help="write the window as a MAVProxy .tlog")
    ap.add_argument("--peer", metavar="HOST:PORT",
                    help="which recorded peer's stream to use (default: the one that received the most)")
    args = ap.parse_args(argv)
    say = lambda text: print(f"log-replay: {text}", file=sys.stderr)   # noqa: E731
    try:
        if not args.speed > 0:
            raise ValueError(f"--speed must be > 0, got {args.speed}")
        outs = [parse_out(o) for o in args.out]
        if args.foxglove is not None and (outs or args.serve is not None):
            raise ValueError("--foxglove replays to Foxglove; give --out/--serve to another log-replay")
        rec = Recording(args.recording)
        window = rec.flight(args.flight) if args.flight is not None else None
        peer = choose_peer(rec, window, args.peer) if args.foxglove is None or args.tlog else None
    except (OSError, LogFileError, ValueError) as e:
        say(str(e))
        return 2
    except KeyError as e:
        say(e.args[0])
        return 2
    if rec.truncated:
        say(f"{rec.path.name} is truncated; replaying what survived")
    if args.tlog:
        n = write_tlog(rec, args.tlog, window, peer)
        say(f"wrote {args.tlog}: {n} frames (peer {peer or '(unnamed)'})")
    if args.foxglove is not None:
        return _replay_to_foxglove(rec, window, args, say)
    if not outs and args.serve is None:
        if not args.tlog:
            say("nothing to do: give --out udp:HOST:PORT, --serve PORT or --tlog PATH")
            return 2
        return 0
    segment = [(t, split_frames(dg)) for t, dg in datagrams(rec, window, peer)]
    try:
        sender = Sender(outs, (args.bind, args.serve) if args.serve is not None else None)
    except OSError as e:
        say(f"cannot bind {args.bind}:{args.serve}: {e.strerror or e}")
        return 2
    span = (segment[-1][0] - segment[0][0]) / 1e9 if segment else 0.0
    dests = ", ".join([f"{h}:{p}" for h, p in outs] + ([f"peers of {args.bind}:{args.serve}"] if args.serve else []))
    say(f"{len(segment)} datagrams to {peer or '(unnamed)'} over {span:.2f} s of log time, "
        f"at {args.speed:g}x -> {dests}")
    # Ctrl-C, kill -INT and kill (TERM) all stop cleanly, also when started in the background
    # (where a shell leaves SIGINT ignored)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        replay(segment, sender, args.speed, args.loop, say)
    except KeyboardInterrupt:
        pass
    finally:
        sender.close()
    return 0


def _replay_to_foxglove(rec: Recording, window: FlightWindow | None, args, say) -> int:
    try:
        server = LiveServer(args.foxglove, args.bind)
    except LiveViewError as e:
        say(str(e))
        return 2
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        segment = foxglove_segment(rec, window, server)
        if not segment:
            say(f"{rec.path.name}: no JSON topics in the chosen window")
            return 2
        span = (segment[-1][0] - segment[0][0]) / 1e9
        say(f"{len(segment)} messages over {span:.2f} s of log time at {args.speed:g}x on {server.url}; "
            f"starts when a client subscribes")
        serve_foxglove(segment, server, args.speed, args.loop, say)
        time.sleep(DRAIN_S)
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
