"""Lockstep and reset over the link (DESIGN §3 "Reset / teleport", "Clock"), against a real sitl-run."""
from __future__ import annotations

import math
import random
import time
from importlib import resources

import pytest
import yaml

from sitl import wire
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

STATE = ("LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION")
VEH = yaml.safe_load((resources.files("sitl") / "configs" / "vehicle.yaml").read_text())["vehicle"]
CTRL_MS = 20


class Pilot:
    """A lockstep client: each command waits for the three replies of the step it causes."""

    def __init__(self, link):
        self.link = link
        self.t_ms = None
        self.others: list = []          # messages that came beside the replies (streams, STATUSTEXT)

    def reset(self, start, yaw=0.0, target=None):
        self.link.drain()
        self.link.send(wire.encode_reset(self.link.mav, start, yaw, target))
        ack = self.link.wait("COMMAND_ACK", 2.0, lambda m: m.command == wire.MAV_CMD_RESET)
        if ack.result == wire.Result.ACCEPTED:
            self.t_ms = self.link.wait("LOCAL_POSITION_NED", 1.0).time_boot_ms
        return ack

    def replies(self, timeout=2.0):
        """The next lockstep reply: one datagram of LOCAL_POSITION_NED, ATTITUDE, ATTITUDE_QUATERNION.

        (A stream tick carries more messages, so it is never mistaken for a reply.)
        """
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msgs = self.link.recv(0.1)
            if [m.get_type() for m in msgs] == list(STATE):
                return msgs
            self.others += msgs
        raise AssertionError("no lockstep reply")

    def step(self, c_T=0.0, c_My=0.0, c_Mx=0.0, stamp=None):
        """Send one command (stamped with the last state's time unless ``stamp``); its reply."""
        self.link.send(wire.encode_coefficients(self.link.mav, self.t_ms if stamp is None else stamp, c_T, c_My, c_Mx))
        lp, att, q = self.replies()
        self.t_ms = lp.time_boot_ms
        return lp, att, q

    def texts(self) -> list[str]:
        return [wire.decode_statustext(m) for m in self.others if m.get_type() == "STATUSTEXT"]


@pytest.fixture
def pilot(sitl):
    v = sitl("--lockstep", "--no-record")
    link = v.link()
    p = Pilot(link)
    p.vehicle = v
    return p


def numbers(lp, att):
    return (lp.x, lp.y, lp.z, lp.vx, lp.vy, lp.vz, att.roll, att.pitch, att.yaw,
            att.rollspeed, att.pitchspeed, att.yawspeed)


def test_reset_acks_first_then_sends_the_new_state(pilot):
    link = pilot.link
    t_before = link.wait("LOCAL_POSITION_NED", 1.0).time_boot_ms
    link.drain()
    link.send(wire.encode_reset(link.mav, (3.0, -4.0, -12.0), 0.5, (1.0, 2.0, -8.0)))
    order = []
    end = time.monotonic() + 2.0
    while len(order) < 4 and time.monotonic() < end:
        order += [m for m in link.recv(0.1) if m.get_type() in ("COMMAND_ACK",) + STATE]
    ack, lp, att, q = order[:4]
    assert ack.get_type() == "COMMAND_ACK" and ack.result == wire.Result.ACCEPTED and ack.command == 31010
    assert [m.get_type() for m in (lp, att, q)] == list(STATE)
    assert (lp.x, lp.y, lp.z, lp.vx, lp.vy, lp.vz) == (3.0, -4.0, -12.0, 0.0, 0.0, 0.0)
    assert (att.roll, att.pitch, att.yaw) == (0.0, 0.0, pytest.approx(0.5))
    assert (att.rollspeed, att.pitchspeed, att.yawspeed) == (0.0, 0.0, 0.0)
    assert lp.time_boot_ms >= t_before                                 # sim time never goes back
    tgt = link.wait("POSITION_TARGET_LOCAL_NED", 1.0)
    assert (tgt.x, tgt.y, tgt.z) == (1.0, 2.0, -8.0)
    hb = link.wait("HEARTBEAT", 1.0)
    assert wire.decode_heartbeat(hb).armed                              # a reset arms


@pytest.mark.parametrize("start,yaw,target,why", [
    ((math.nan, 0, -10), 0.0, None, "non-finite"),
    ((0, math.inf, -10), 0.0, None, "non-finite"),
    ((0, 0, -10), math.nan, None, "non-finite"),
    ((0, 0, 1.0), 0.0, None, "below the ground"),
    ((5000, 0, -10), 0.0, None, "beyond the reset range"),
    ((0, 0, -10), 0.0, (0, 0, 3), "target"),
    ((0, 0, -10), 10.0, None, "yaw"),
])
def test_invalid_reset_is_denied_and_changes_nothing(pilot, start, yaw, target, why):
    assert pilot.reset((1.0, 1.0, -5.0)).result == wire.Result.ACCEPTED
    lp0, att0, _ = pilot.step()
    link = pilot.link
    link.drain()
    if target is not None:
        link.send(wire.encode_reset(link.mav, start, yaw, target))
    else:
        link.send(link.mav.command_long_encode(1, 1, 31010, 0, *start, yaw, math.nan, math.nan, math.nan).pack(link.mav))
    ack = link.wait("COMMAND_ACK", 1.0)
    assert ack.result == wire.Result.DENIED
    assert why in wire.decode_statustext(link.wait("STATUSTEXT", 1.0))
    lp = link.wait("LOCAL_POSITION_NED", 1.0)
    assert lp.time_boot_ms == lp0.time_boot_ms and (lp.x, lp.y, lp.z) == (lp0.x, lp0.y, lp0.z)
    tgt = link.wait("POSITION_TARGET_LOCAL_NED", 1.0)
    assert (tgt.x, tgt.y, tgt.z) == (0.0, 0.0, -10.0)
    att = link.wait("ATTITUDE", 1.0)                           # the attitude did not change either
    assert (att.time_boot_ms, att.roll, att.pitch, att.yaw) == (att0.time_boot_ms, att0.roll, att0.pitch, att0.yaw)


def test_a_step_advances_exactly_one_control_period(pilot):
    pilot.reset((0.0, 0.0, -20.0))
    t0 = pilot.t_ms
    lp, att, q = pilot.step(c_T=1.0)                                   # full thrust for one period
    assert lp.time_boot_ms == att.time_boot_ms == q.time_boot_ms == t0 + CTRL_MS
    # ideal rotors: T_max at once; a = (T_max - m g) / m upward for exactly 20 ms (eq 3.20)
    a = (VEH["T_max_N"] - VEH["mass_kg"] * VEH["g_mps2"]) / VEH["mass_kg"]
    dt = CTRL_MS / 1000
    assert lp.vz == pytest.approx(-a * dt, rel=1e-5)
    assert lp.z == pytest.approx(-20.0 - 0.5 * a * dt * dt, abs=1e-5)
    assert (lp.x, lp.y, att.roll, att.pitch) == (0.0, 0.0, 0.0, 0.0)
    lp2, _, _ = pilot.step()                                           # c_T = 0 is the hover thrust
    assert lp2.time_boot_ms == t0 + 2 * CTRL_MS and lp2.vz == pytest.approx(lp.vz, rel=1e-5)


def test_stale_duplicate_and_future_stamps_never_step(pilot):
    pilot.reset((0.0, 0.0, -20.0))
    t0 = pilot.t_ms
    lp1, _, _ = pilot.step(c_T=1.0)
    for stamp in (t0, t0 - CTRL_MS, t0 + 5 * CTRL_MS, lp1.time_boot_ms + 1):  # duplicate, stale, future, off-grid
        lp, _, _ = pilot.step(c_T=1.0, stamp=stamp)
        assert lp.time_boot_ms == lp1.time_boot_ms and (lp.z, lp.vz) == (lp1.z, lp1.vz)
    lp2, _, _ = pilot.step(c_T=1.0)
    assert lp2.time_boot_ms == lp1.time_boot_ms + CTRL_MS


def test_actuator_carrier_steps_like_the_attitude_carrier(pilot):
    pilot.reset((0.0, 0.0, -20.0))
    link = pilot.link
    link.send(wire.encode_actuator_coefficients(link.mav, pilot.t_ms, 1.0, 0.0, 0.0))
    lp, _, _ = pilot.replies()
    assert lp.time_boot_ms == pilot.t_ms + CTRL_MS and lp.vz < 0


def test_rejected_or_disarmed_commands_do_not_step_and_say_why(pilot):
    link = pilot.link
    pilot.reset((0.0, 0.0, -20.0))
    t = pilot.t_ms
    link.drain()
    link.send(link.mav.set_attitude_target_encode(t, 1, 1, 132, [1, 0, 0, 0], math.nan, 0, 0, 0.5).pack(link.mav))
    lp, att, _ = pilot.replies()
    assert lp.time_boot_ms == t and all(math.isfinite(v) for v in numbers(lp, att))
    assert any("body_roll_rate" in x for x in pilot.texts() + statustexts_for(link, 0.3))
    link.send(link.mav.set_attitude_target_encode(t, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(link.mav))
    assert pilot.replies()[0].time_boot_ms == t                         # type_mask 7 is not ours
    assert link.command(wire.CMD_ARM_DISARM, 0).result == wire.Result.ACCEPTED
    time.sleep(1.1)                                                    # past the warning hold-off
    link.drain()
    pilot.others = []
    link.send(wire.encode_coefficients(link.mav, t, 0.5, 0, 0))
    assert pilot.replies()[0].time_boot_ms == t
    assert any("disarmed" in x for x in pilot.texts() + statustexts_for(link, 0.3))


def test_commands_for_another_vehicle_are_ignored(pilot):
    pilot.reset((0.0, 0.0, -20.0))
    link = pilot.link
    t = pilot.t_ms
    for target in ((2, 1), (1, 5)):
        link.drain()
        link.send(wire.encode_coefficients(link.mav, t, 1.0, 0, 0, target=target))
        msgs = link.collect(0.2)
        assert all(m.time_boot_ms == t for m in msgs if m.get_type() == "LOCAL_POSITION_NED")
    assert pilot.step()[0].time_boot_ms == t + CTRL_MS


def test_replies_go_to_the_controller_only(pilot):
    watcher = pilot.vehicle.link()
    pilot.reset((0.0, 0.0, -20.0))
    watcher.drain()
    t_end = time.monotonic() + 1.0
    steps = 0
    while time.monotonic() < t_end:
        pilot.step()
        steps += 1
    seen = [m for m in watcher.collect(0.05) if m.get_type() == "LOCAL_POSITION_NED"]
    assert steps > 100 and 10 <= len(seen) <= 26                       # 20 Hz stream, not the steps
    watcher.close()


def test_replies_are_one_datagram_and_mavutil_reads_them(sitl, tmp_path):
    v = sitl("--lockstep", "--no-record")
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{v.port}", source_system=255, source_component=190)
    try:
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
        conn.write(wire.encode_reset(conn.mav, (0, 0, -10), 0.0))
        lp = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=5)
        t = lp.time_boot_ms
        got = []
        for _ in range(20):
            conn.write(wire.encode_coefficients(conn.mav, t, 0.0, 0.0, 0.0))
            seen = set()
            end = time.monotonic() + 2
            while len(seen) < 3 and time.monotonic() < end:
                m = conn.recv_match(type=list(STATE), blocking=True, timeout=1)
                if m is not None and m.time_boot_ms == t + CTRL_MS:
                    seen.add(m.get_type())
            got.append(seen)
            t += CTRL_MS
        assert all(s == set(STATE) for s in got)
    finally:
        conn.close()
    # one datagram holds the three replies (a new client: the reply goes to whoever sent the command)
    client = v.link(wait=False)
    client.send(wire.encode_coefficients(client.mav, t, 0.0, 0.0, 0.0))
    end = time.monotonic() + 3
    while time.monotonic() < end:
        kinds = [m.get_type() for m in client.recv(0.5)]          # the messages of one datagram
        if kinds and kinds[0] == "LOCAL_POSITION_NED" and "HEARTBEAT" not in kinds and len(kinds) == 3:
            assert kinds == list(STATE)
            break
    else:
        pytest.fail("no single-datagram reply")


def run_flight(pilot, commands):
    pilot.reset((2.0, -3.0, -15.0), 0.3, (0.0, 0.0, -10.0))
    return [numbers(*pilot.step(*c)[:2]) for c in commands]


def test_same_reset_and_commands_give_bit_identical_states(pilot):
    rng = random.Random(7)
    commands = [(rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2)) for _ in range(60)]
    first = run_flight(pilot, commands)
    # something unrelated in between: another flight, a crash, a disarm
    pilot.reset((0.0, 0.0, -1.0))
    for _ in range(40):
        pilot.step(-1.0, 0.5, -0.5)
    pilot.link.command(wire.CMD_ARM_DISARM, 0)
    second = run_flight(pilot, commands)
    assert first == second                                             # exact float equality
    assert first[-1] != first[0]                                       # and the flight did move


def test_crash_ends_the_flight_and_needs_a_reset(pilot):
    link = pilot.link
    pilot.reset((0.0, 0.0, -1.0), 0.0, (0.0, 0.0, -1.0))
    pilot.others = []
    for _ in range(50):                                  # c_T = -1: ~9 m/s^2 down, hits the ground at > 4 m/s
        t = pilot.t_ms
        if pilot.step(-1.0)[0].time_boot_ms == t:
            break                                        # no step any more: crashed, disarmed
    else:
        pytest.fail("never crashed")
    events = pilot.texts() + statustexts_for(link, 0.3)
    ends = [wire.parse_flight_event(t) for t in events if wire.parse_flight_event(t)]
    assert any(e.kind == "end" and e.reason == "crash" and e.reached for e in ends)   # started on the target
    assert any(t.startswith("CRASH") for t in events) and any("crashed, reset first" in t for t in events)
    hb = link.wait("HEARTBEAT", 1.5)
    assert hb.system_status == mavlink2.MAV_STATE_EMERGENCY and not wire.decode_heartbeat(hb).armed
    assert link.command(wire.CMD_ARM_DISARM, 1).result == wire.Result.DENIED
    assert pilot.reset((0.0, 0.0, -5.0)).result == wire.Result.ACCEPTED
    hb = link.wait("HEARTBEAT", 1.5)
    assert hb.system_status == mavlink2.MAV_STATE_ACTIVE and wire.decode_heartbeat(hb).armed


def statustexts_for(link, seconds):
    return [wire.decode_statustext(m) for m in link.collect(seconds) if m.get_type() == "STATUSTEXT"]


def test_flight_outcome_is_announced_on_reset(pilot):
    link = pilot.link
    pilot.reset((0.0, 0.0, -10.0), 0.0, (3.0, 4.0, -10.0))
    link.drain()
    pilot.reset((0.0, 0.0, -10.0), 0.0, (0.0, 0.0, -10.0))
    ends = [wire.parse_flight_event(t) for t in statustexts_for(link, 0.5)]
    end = next(e for e in ends if e and e.kind == "end")
    assert (end.reason, end.final_distance_m, end.min_distance_m, end.reached) == ("reset", 5.0, 5.0, False)
    starts = [e for e in ends if e and e.kind == "start"]
    assert starts and starts[0].flight == end.flight + 1


def test_streams_in_lockstep_show_the_paused_state(pilot):
    pilot.reset((1.0, 2.0, -10.0))
    lp, _, _ = pilot.step(0.3)
    pilot.link.drain()
    msgs = [m for m in pilot.link.collect(0.6) if m.get_type() == "LOCAL_POSITION_NED"]
    assert 8 <= len(msgs) <= 16 and all((m.time_boot_ms, m.z) == (lp.time_boot_ms, lp.z) for m in msgs)


def test_recording_keeps_every_step_and_one_message_per_datagram(sitl):
    from sitl.recorder.reader import LogFile
    v = sitl("--lockstep")                                             # recording on
    pilot = Pilot(v.link())
    pilot.reset((0.0, 0.0, -10.0))
    sent = 0
    for _ in range(50):
        pilot.step(0.1)
        sent += 1
    peer = f"127.0.0.1:{pilot.link.sock.getsockname()[1]}"
    assert v.stop() == 0
    (path,) = v.log_dir.glob("*.mcap")
    log = LogFile(path)
    states = [m.value for m in log.messages("/vehicle/state")]
    assert len(states) >= 51 and states[-1]["t_s"] == pytest.approx(pilot.t_ms / 1000)
    assert [s["z"] for s in states[-3:]] == sorted(s["z"] for s in states[-3:])[::-1]     # climbing (z down)
    ins = [m for m in log.messages("/mavlink/in") if m.channel_metadata.get("peer") == peer]
    commands = [m for m in ins if any(x.get_type() == "SET_ATTITUDE_TARGET"
                                      for x in mavlink2.MAVLink(None).parse_buffer(m.data) or [])]
    assert len(commands) == sent                                       # one MCAP message per datagram
    outs = [m for m in log.messages("/mavlink/out") if m.channel_metadata.get("peer") == peer]
    replies = [[x.get_type() for x in mavlink2.MAVLink(None).parse_buffer(m.data) or []] for m in outs]
    assert sum(r == list(STATE) for r in replies) >= sent              # each reply datagram: one message
    flights = log.flights()
    assert len(flights) == 1 and flights[0].outcome == "shutdown"


def test_recording_in_lockstep_keeps_every_state_with_the_viz_bounded_by_the_wall_clock(sitl):
    """sim.log_viz_wall_hz (50): at full lockstep speed /tf and /vehicle/pose come at most 50 times per
    second of wall clock, not once per step; /vehicle/state keeps every step."""
    from sitl.recorder.reader import LogFile
    v = sitl("--lockstep")                                             # recording on
    pilot = Pilot(v.link())
    pilot.reset((0.0, 0.0, -10.0))
    t0 = time.monotonic()
    for _ in range(400):
        pilot.step(0.0)
    wall_s = time.monotonic() - t0
    assert v.stop() == 0
    (path,) = v.log_dir.glob("*.mcap")
    log = LogFile(path)
    states = [m.value for m in log.messages("/vehicle/state")]
    assert [round(s["t_s"] * 1000) for s in states][-401:] == list(range(pilot.t_ms - 400 * CTRL_MS,
                                                                          pilot.t_ms + 1, CTRL_MS))
    for name in ("/tf", "/vehicle/pose"):
        n = sum(1 for _ in log.messages(name))
        assert n <= 50 * wall_s + 3, (name, n, wall_s)                # + flight start, rounding of the wall tick
        assert n < 400 or wall_s > 7.5                                 # decimated (unless this host crawls)
