"""Issue 5, the pilot's side: lost replies, a vehicle that stops answering, a vehicle restarted under us.

A UDP relay (a real socket pair in a thread) sits between the pilot and a real `sitl-run`; it can
drop chosen datagrams from the vehicle, go silent, or switch to another vehicle process.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from agent.vehicles.link import Link, LinkLost, VehicleRestarted
from sitl import wire

DT_MS = 20
_LOCAL_POSITION = wire.message_id("LOCAL_POSITION_NED")


class UdpRelay:
    """client <-> relay port <-> vehicle port; ``drop(datagram) -> bool`` filters vehicle->client."""

    def __init__(self, upstream_port: int):
        self.upstream = ("127.0.0.1", upstream_port)
        self.down = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.down.bind(("127.0.0.1", 0))
        self.port = self.down.getsockname()[1]
        self.up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.up.bind(("127.0.0.1", 0))
        self.client = None
        self.drop = lambda data: False
        self.silent = False
        self.dropped = 0
        self.commands = 0                   # client datagrams forwarded
        self._stop = False
        self._threads = [threading.Thread(target=self._pump_down, daemon=True),
                         threading.Thread(target=self._pump_up, daemon=True)]
        for t in self._threads:
            t.start()

    def _pump_down(self):                   # client -> vehicle
        self.down.settimeout(0.05)
        while not self._stop:
            try:
                data, addr = self.down.recvfrom(65535)
            except (socket.timeout, OSError):
                continue
            self.client = addr
            if not self.silent:
                self.commands += 1
                self.up.sendto(data, self.upstream)

    def _pump_up(self):                     # vehicle -> client
        self.up.settimeout(0.05)
        while not self._stop:
            try:
                data, _ = self.up.recvfrom(65535)
            except (socket.timeout, OSError):
                continue
            if self.silent or self.client is None:
                continue
            if self.drop(data):
                self.dropped += 1
                continue
            self.down.sendto(data, self.client)

    def close(self):
        self._stop = True
        for t in self._threads:
            t.join(1.0)
        self.down.close()
        self.up.close()


def _stamps(data: bytes) -> list[int]:
    """time_boot_ms of the LOCAL_POSITION_NED frames in a datagram (the lockstep reply carries one)."""
    mav = wire.mavlink2.MAVLink(None)
    mav.robust_parsing = True
    return [wire.decode_local_position(m).t_ms for m in (mav.parse_buffer(data) or [])
            if m.get_msgId() == _LOCAL_POSITION]


@pytest.fixture
def relay_factory():
    made = []

    def make(port):
        r = UdpRelay(port)
        made.append(r)
        return r
    yield make
    for r in made:
        r.close()


def _fly(link: Link, n: int):
    """Reset and n fixed commands (a tilting climb), returning the states."""
    link.reset((1.0, 2.0, -20.0), 0.3, (0.0, 0.0, -30.0))
    return [link.step(0.4, 0.2 * (i % 3 - 1), 0.1) for i in range(n)]


def test_dropped_replies_are_retried_with_the_same_stamp_and_never_double_step(sitl, relay_factory):
    vehicle = sitl("--lockstep", "--no-record")
    direct = Link(vehicle.port, reply_timeout_s=0.2)
    direct.connect()
    reference = _fly(direct, 30)
    direct.close()

    relay = relay_factory(vehicle.port)
    lossy = Link(relay.port, reply_timeout_s=0.1, retries=8)
    lossy.connect()
    # streams off for this peer: the lockstep reply (and a retry's answer) is then the only
    # source of the new state, so a dropped reply must be retried
    for name in ("LOCAL_POSITION_NED", "ATTITUDE"):
        lossy._send(wire.encode_message_interval(lossy._mav, name, -1, lossy.target))
        assert lossy.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.result == 0, 2.0) is not None
    lost = set()

    def drop_some(data):                     # every reply to the 5th, 12th and 20th step, once each
        for t in _stamps(data):
            k = (t - start_ms) // DT_MS
            if k in (5, 12, 20) and k not in lost:
                lost.add(k)
                return True
        return False
    start_ms = lossy.reset((1.0, 2.0, -20.0), 0.3, (0.0, 0.0, -30.0)).t_ms
    relay.drop = drop_some
    states = [lossy.step(0.4, 0.2 * (i % 3 - 1), 0.1) for i in range(30)]
    assert lost == {5, 12, 20} and lossy.retried >= 3
    # one control period per command in spite of the retries ...
    assert [s.t_ms - start_ms for s in states] == [DT_MS * (i + 1) for i in range(30)]
    # ... and the very same flight as without losses (determinism: same reset, same commands)
    assert [s[1:] for s in states] == [s[1:] for s in reference]
    lossy.close()


def test_a_silent_vehicle_raises_link_lost_then_reconnects(sitl, relay_factory):
    vehicle = sitl("--lockstep", "--no-record")
    relay = relay_factory(vehicle.port)
    link = Link(relay.port, reply_timeout_s=0.1, retries=3, log=lambda text: None)
    link.connect()
    link.reset((0.0, 0.0, -20.0), 0.0)
    relay.silent = True
    t0 = time.monotonic()
    with pytest.raises(LinkLost, match="stopped answering"):
        link.step(0.0, 0.0, 0.0)
    assert time.monotonic() - t0 < 2.0                     # bounded: 4 tries x 0.1 s
    threading.Timer(0.5, lambda: setattr(relay, "silent", False)).start()
    messages = []
    link._log = messages.append
    info = link.reconnect(wait_s=10.0)
    assert info.sysid == 1 and any("not answering" in m for m in messages) and any("back" in m for m in messages)
    s = link.reset((0.0, 0.0, -20.0), 0.0)
    assert link.step(0.0, 0.0, 0.0).t_ms == s.t_ms + DT_MS
    link.close()


def test_reconnect_gives_up_after_its_bound(free_port):
    link = Link(free_port(), reply_timeout_s=0.1, log=lambda text: None)
    with pytest.raises(LinkLost, match="did not come back"):
        link.reconnect(wait_s=1.0)


def test_a_restarted_vehicle_raises_vehicle_restarted(sitl, relay_factory):
    first = sitl("--lockstep", "--no-record")
    second = sitl("--lockstep", "--no-record")        # a fresh process: sim time 0, disarmed at home
    relay = relay_factory(first.port)
    link = Link(relay.port, reply_timeout_s=0.1, retries=3)
    link.connect()
    link.reset((0.0, 0.0, -20.0), 0.0)
    for _ in range(10):
        link.step(0.0, 0.0, 0.0)
    relay.upstream = ("127.0.0.1", second.port)        # the vehicle "restarts" under the pilot
    with pytest.raises(VehicleRestarted, match="went back"):
        link.step(0.0, 0.0, 0.0)
    link.close()


def test_training_discards_the_interrupted_episode_and_continues(sitl, relay_factory, tmp_path):
    """agent-train across a vehicle restart: the episode in flight is dropped, training finishes."""
    first = sitl("--lockstep", "--no-record")
    second = sitl("--lockstep", "--no-record")
    relay = relay_factory(first.port)
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text("agent:\n  actor_hidden: [16, 16]\n  critic_hidden: [16, 16]\n  warmup_steps: 100\n"
                   "  batch_size: 32\n")
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "agent.cli.train", "--udp", str(relay.port), "--config", str(cfg),
                             "--steps", "2500", "--out", str(out), "--eval-every", "0", "--progress-every", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        deadline = time.monotonic() + 60
        while relay.commands < 600 and time.monotonic() < deadline:   # well into training
            time.sleep(0.05)
        relay.upstream = ("127.0.0.1", second.port)
        output, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, output
    assert "restarted" in output and "episode discarded" in output
    rows = (out / "episodes.csv").read_text().splitlines()[1:]
    episodes = [int(r.split(",")[0]) for r in rows]
    assert episodes == list(range(1, len(episodes) + 1))       # counted without a gap or a duplicate
    from agent.learner import checkpoint
    flown = checkpoint.read(out / "last.pt")["env_steps"]
    assert flown >= 2500 and int(rows[-1].split(",")[1]) <= flown   # the whole budget flown (the last
    # episode in flight is cut at the end and not counted as an episode)
