"""sitl.wire: frames checked by pymavlink's independent codec, conventions of DESIGN §3, robustness."""
from __future__ import annotations

import hashlib
import math
import random
import struct
import types

import pytest

from sitl import frames, wire
from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.dialects.v10 import common as mavlink1


def parse(data: bytes, key: bytes | None = None) -> list:
    """Decode with pymavlink (a separate implementation of the format); raises on any bad frame."""
    mav = mavlink2.MAVLink(None, 255, 190)
    if key is not None:
        mav.signing.secret_key = key
    msgs = mav.parse_buffer(data) or []
    assert all(m.get_type() != "BAD_DATA" for m in msgs)
    return msgs


def state(**kw):
    base = dict(x=0.0, y=0.0, z=0.0, x_dot=0.0, y_dot=0.0, z_dot=0.0, theta=0.0, phi=0.0, psi=0.0,
                P=0.0, Q=0.0, R=0.0, c_T=0.0, c_My=0.0, c_Mx=0.0)
    base.update(kw)
    return types.SimpleNamespace(**base)


def client() -> mavlink2.MAVLink:
    return mavlink2.MAVLink(None, 255, 190)


# -- vehicle -> client -----------------------------------------------------------------------

def test_telemetry_fields_in_mavlink_units():
    enc = wire.Encoder(7)
    s = state(x=1.5, y=-2.0, z=-10.0, x_dot=0.5, y_dot=-0.25, z_dot=-1.0, theta=0.1, phi=-0.2, psi=-math.pi / 2,
              P=0.01, Q=0.02, R=0.03)
    t_us = 123_456_000
    lp, att, gp = parse(enc.local_position(t_us, s) + enc.attitude(t_us, s)
                        + enc.global_position(t_us, s, (47.0, 8.0, 400.0)))
    assert lp.get_srcSystem() == 7 and lp.get_srcComponent() == 1
    assert lp.time_boot_ms == 123_456 and (lp.x, lp.y, lp.z) == (1.5, -2.0, -10.0)
    assert (lp.vx, lp.vy, lp.vz) == (0.5, -0.25, -1.0)
    assert att.roll == pytest.approx(-0.2) and att.pitch == pytest.approx(0.1) and att.yaw == pytest.approx(-math.pi / 2)
    assert (att.rollspeed, att.pitchspeed, att.yawspeed) == pytest.approx((0.01, 0.02, 0.03))
    assert gp.relative_alt == 10_000 and gp.alt == 410_000          # mm, AMSL = origin + height
    assert (gp.vx, gp.vy, gp.vz) == (50, -25, -100)                 # cm/s NED
    assert gp.hdg == 27_000                                         # yaw -90 deg = heading west, cdeg
    # flat earth: 1 deg of latitude is R pi / 180 m north
    dlat = 1.5 / (6378137.0 * math.pi / 180)
    assert gp.lat == round((47.0 + dlat) * 1e7)


def test_geodetic_offsets_match_the_spherical_earth():
    R = 6378137.0
    lat, lon, alt = frames.ned_to_geodetic((60.0, 10.0, 100.0), R * math.radians(0.01),
                                         R * math.cos(math.radians(60.0)) * math.radians(0.02), -5.0)
    assert lat == pytest.approx(60.01, abs=1e-12) and lon == pytest.approx(10.02, abs=1e-12) and alt == 105.0


def test_attitude_quaternion_is_the_euler_attitude():
    q = parse(wire.Encoder(1).attitude_quaternion(0, state(psi=math.pi / 2)))[0]
    # yaw 90 deg about z: (cos 45, 0, 0, sin 45)
    assert (q.q1, q.q2, q.q3, q.q4) == pytest.approx((math.sqrt(0.5), 0, 0, math.sqrt(0.5)), abs=1e-7)


def test_heartbeat_identity_and_armed_bit():
    enc = wire.Encoder(1)
    hb_armed, hb_disarmed = parse(enc.heartbeat(True, 4, wire.SystemStatus.ACTIVE)
                                  + enc.heartbeat(False, 0, wire.SystemStatus.STANDBY))
    assert hb_armed.type == mavlink2.MAV_TYPE_QUADROTOR and hb_armed.autopilot == mavlink2.MAV_AUTOPILOT_GENERIC
    assert hb_armed.base_mode == 1 | 128 and hb_armed.custom_mode == 4 and hb_armed.system_status == 4
    assert hb_disarmed.base_mode == 1 and hb_disarmed.system_status == 3
    assert wire.decode_heartbeat(hb_armed).armed and not wire.decode_heartbeat(hb_disarmed).armed


def test_applied_coefficients_echo_uses_the_thrust_convention():
    m = parse(wire.Encoder(1).actuator_target(20_000, -1.0, 0.25, -0.5))[0]
    assert m.group_mlx == 0 and m.time_usec == 20_000
    assert (m.controls[0], m.controls[1], m.controls[3]) == (-0.5, 0.25, 0.0)   # c_T = -1 -> thrust 0
    assert wire.decode_applied_coefficients(m) == (-1.0, 0.25, -0.5)


def test_sequence_numbers_count_per_encoder():
    enc = wire.Encoder(1)
    seqs = [parse(enc.extended_sys_state(True))[0].get_seq() for _ in range(300)]
    assert seqs[:3] == [0, 1, 2] and seqs[256] == 0


def test_statustext_long_text_is_chunked():
    text = "".join(chr(65 + i % 26) for i in range(120))
    chunks = parse(b"".join(wire.Encoder(1).statustext(wire.Severity.WARNING, text)))
    assert [c.chunk_seq for c in chunks] == [0, 1, 2] and len({c.id for c in chunks}) == 1 and chunks[0].id != 0
    assert "".join(wire.decode_statustext(c) for c in chunks) == text
    short = parse(wire.Encoder(1).statustext(wire.Severity.INFO, "hello")[0])[0]
    assert short.id == 0 and short.text == "hello" and short.severity == 6


def test_ftp_nak_answers_open_file_with_file_not_found():
    enc = wire.Encoder(1)
    nak_open = parse(enc.ftp_nak(wire.FtpRequest(seq=41, session=0, opcode=4), (255, 230)))[0]
    nak_other = parse(enc.ftp_nak(wire.FtpRequest(seq=7, session=2, opcode=3), (255, 230)))[0]
    p = nak_open.payload
    assert (p[0] | p[1] << 8, p[3], p[4], p[5], p[12]) == (42, 129, 1, 4, 10)  # seq+1, NAK, size 1, req, FileNotFound
    assert (nak_other.payload[3], nak_other.payload[5], nak_other.payload[12]) == (129, 3, 7)
    assert (nak_open.target_system, nak_open.target_component) == (255, 230)


def test_batch_respects_the_datagram_limit():
    frames = [bytes(100)] * 30
    out = wire.batch(frames, limit=1000)
    assert b"".join(out) == b"".join(frames) and all(len(d) <= 1000 for d in out) and len(out) == 3


# -- client -> vehicle -----------------------------------------------------------------------

def test_coefficient_carriers_decode_to_the_same_command():
    mav = client()
    rx = wire.Receiver()
    inbound = rx.receive(wire.encode_coefficients(mav, 1234, -0.5, 0.25, -0.75)
                         + wire.encode_actuator_coefficients(mav, 1234, -0.5, 0.25, -0.75))
    a, b = (ib.request for ib in inbound)
    assert (a.stamp_ms, a.c_T, a.c_My, a.c_Mx) == (1234, -0.5, 0.25, -0.75) == (b.stamp_ms, b.c_T, b.c_My, b.c_Mx)
    assert a.carrier == wire.CARRIER_ATTITUDE_TARGET and b.carrier == wire.CARRIER_ACTUATOR_CONTROL
    sat = parse(wire.encode_coefficients(client(), 5, 1.0, 0.0, 0.0))[0]
    assert sat.type_mask == 132 and sat.thrust == 1.0 and sat.body_yaw_rate == 0.0
    assert all(ib.target == (1, 1) and ib.changes_state for ib in inbound)


@pytest.mark.parametrize("field,kwargs", [
    ("thrust", dict(thrust=math.nan)), ("thrust", dict(thrust=1.5)), ("body_pitch_rate", dict(body_pitch_rate=math.inf)),
    ("body_roll_rate", dict(body_roll_rate=-1.01)), ("type_mask", dict(type_mask=7)),
])
def test_invalid_attitude_target_is_rejected_naming_the_field(field, kwargs):
    fields = dict(time_boot_ms=0, target_system=1, target_component=1, type_mask=132, q=[1, 0, 0, 0],
                  body_roll_rate=0.0, body_pitch_rate=0.0, body_yaw_rate=0.0, thrust=0.5)
    fields.update(kwargs)
    mav = client()
    req = wire.Receiver().receive(mav.set_attitude_target_encode(**fields).pack(mav))[0].request
    assert isinstance(req, wire.Rejected) and req.field == field


def test_invalid_actuator_target_is_rejected_naming_the_field():
    mav = client()
    bad_group = mav.set_actuator_control_target_encode(0, 1, 1, 1, [0.0] * 8).pack(mav)
    bad_thrust = mav.set_actuator_control_target_encode(0, 0, 1, 1, [0, 0, 0, -0.1, 0, 0, 0, 0]).pack(mav)
    odd_stamp = mav.set_actuator_control_target_encode(1500, 0, 1, 1, [0, 0, 0, 0.5, 0, 0, 0, 0]).pack(mav)
    r = [ib.request for ib in wire.Receiver().receive(bad_group + bad_thrust + odd_stamp)]
    assert r[0].field == "group_mlx" and r[1].field == "controls[3]"
    assert r[2].stamp_ms == -1          # not a whole millisecond: matches no lockstep stamp


def test_reset_command_layout_and_validity():
    mav = client()
    keep, move, partial, inf = (ib.request for ib in wire.Receiver().receive(
        wire.encode_reset(mav, (1, 2, -3), 0.5)
        + wire.encode_reset(mav, (1, 2, -3), 0.5, (4, 5, -6))
        + mav.command_long_encode(1, 1, 31010, 0, 1, 2, -3, 0, math.nan, 1.0, math.nan).pack(mav)
        + wire.encode_reset(mav, (math.inf, 0, -3), 0.0)))
    assert keep == wire.Reset(31010, (1.0, 2.0, -3.0), 0.5, None, True)
    assert move.target_ned == (4.0, 5.0, -6.0) and move.valid
    assert not partial.valid and not inf.valid
    cmd = parse(wire.encode_reset(client(), (1, 2, -3), 0.5, (4, 5, -6)))[0]
    assert (cmd.command, cmd.param1, cmd.param4, cmd.param7) == (31010, 1.0, 0.5, -6.0)


def test_flight_events_fit_a_statustext_and_round_trip():
    for ev in (wire.FlightEvent("start", 1), wire.FlightEvent("end", 999999, "shutdown", 1e9, 12345.6, False),
               wire.FlightEvent("end", 3, "crash", 4.2149, 0.37, True)):
        text = wire.format_flight_event(ev)
        assert len(text) <= wire.STATUSTEXT_LEN
        back = wire.parse_flight_event(text)
        assert (back.kind, back.flight, back.reason, back.reached) == (ev.kind, ev.flight, ev.reason, ev.reached)
    end = wire.parse_flight_event("FLT 3 END crash d=4.21 min=0.37 ok=1")
    assert (end.final_distance_m, end.min_distance_m) == (4.21, 0.37)
    assert wire.parse_flight_event("FAILSAFE: no command") is None


# -- robustness of the receiver ---------------------------------------------------------------

def test_receiver_drops_and_counts_bad_input_but_keeps_good_frames():
    mav = client()
    good = wire.encode_arm(mav, True)
    corrupt = bytearray(wire.encode_arm(mav, True))
    corrupt[-1] ^= 0xFF                                             # CRC
    m1 = mavlink1.MAVLink(None, 255, 190)
    v1 = m1.heartbeat_encode(6, 8, 0, 0, 0).pack(m1)
    unknown = bytearray(good)
    unknown[7:10] = (60123).to_bytes(3, "little")                   # no such message id
    rx = wire.Receiver()
    assert rx.receive(b"") == [] and rx.receive(b"\x01\x02 not mavlink") == []
    assert rx.receive(good[:-3]) == []                              # truncated
    assert rx.receive(bytes(corrupt)) == []
    assert [type(ib.request) for ib in rx.receive(v1 + bytes(unknown) + good)] == [wire.Arm]
    c = rx.counters
    assert (c.malformed, c.mavlink1, c.unknown_id, c.frames) == (4, 1, 1, 1)
    assert c.dropped == 6 and c.datagrams == 5


def test_receiver_counts_a_corrupted_frame_of_an_unhandled_message():
    mav = client()
    frame = bytearray(mav.system_time_encode(1, 2).pack(mav))
    rx = wire.Receiver()
    assert [ib.request for ib in rx.receive(bytes(frame))] == [wire.Ignored("SYSTEM_TIME")]
    frame[11] ^= 1
    assert rx.receive(bytes(frame)) == [] and rx.counters.malformed == 1


def test_random_bytes_never_raise():
    import random
    rng = random.Random(1)
    rx = wire.Receiver()
    good = wire.encode_coefficients(client(), 0, 0, 0, 0)
    for _ in range(3000):
        junk = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 80)))
        if rng.random() < 0.5:                                       # frame-like: a MAVLink 2 magic first
            junk = bytes([0xFD]) + good[1:rng.randrange(1, len(good))] + junk
        rx.receive(junk)
    assert rx.counters.datagrams == 3000 and rx.counters.frames <= 3000


# -- signing ---------------------------------------------------------------------------------

KEY = hashlib.sha256(b"correct horse").digest()


def signed_client(key: bytes = KEY, link_id: int = 1) -> mavlink2.MAVLink:
    mav = client()
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = key, True, link_id
    mav.signing.timestamp = wire.signing_timestamp_now()
    return mav


def test_signed_commands_verify_and_replays_fail():
    rx = wire.Receiver(wire.Signing(KEY))
    frame = wire.encode_arm(signed_client(), True)
    assert rx.receive(frame)[0].signed
    assert rx.receive(frame) == [] and rx.counters.bad_signature == 1          # replayed
    assert rx.receive(wire.encode_arm(signed_client(bytes(32)), True)) == []   # wrong key
    unsigned = rx.receive(wire.encode_arm(client(), True))[0]
    assert not unsigned.signed and unsigned.changes_state                       # the endpoint refuses it
    read = rx.receive(wire.encode_param_read(client(), "VEH_MASS"))[0]
    assert not read.changes_state                                               # reading needs no key
    assert rx.counters.bad_signature == 2


def test_vehicle_signature_verifies_with_pymavlink():
    enc = wire.Encoder(1, signing=wire.Signing(KEY))
    frames = enc.heartbeat(True, 0, wire.SystemStatus.ACTIVE) + enc.local_position(0, state())
    assert [m.get_signed() for m in parse(frames, key=KEY)] == [True, True]
    assert len(parse(frames)) == 2                                  # watchers without the key still read it
    with pytest.raises(mavlink2.MAVError):
        parse(frames, key=bytes(32))


def test_load_signing_key_passphrase_or_hex(tmp_path):
    (tmp_path / "pass").write_text("correct horse\n")
    (tmp_path / "hex").write_text(KEY.hex())
    (tmp_path / "empty").write_text("\n")
    assert wire.load_signing_key(tmp_path / "pass") == KEY == wire.load_signing_key(tmp_path / "hex")
    with pytest.raises(ValueError):
        wire.load_signing_key(tmp_path / "empty")


def test_strip_signatures_removes_signatures_and_keys():
    mav = signed_client()
    setup = mav.setup_signing_encode(1, 1, list(KEY), 123).pack(mav)
    arm = wire.encode_arm(mav, True)
    stripped = wire.strip_signatures(b"junk" + setup + arm)
    assert KEY not in stripped and stripped.startswith(b"junk")
    msgs = parse(stripped[4:])
    assert [m.get_type() for m in msgs] == ["SETUP_SIGNING", "COMMAND_LONG"]
    assert not any(m.get_signed() for m in msgs) and bytes(msgs[0].secret_key) == b"\xff" * 32
    assert msgs[0].initial_timestamp == 123 and msgs[1].command == 400
    assert KEY[-1] != 0                                    # so SETUP_SIGNING's payload is not trimmed
    assert len(stripped) == 4 + len(setup) - 13 + len(arm) - 13     # each 13-byte signature block gone
    unsigned = wire.encode_arm(client(), True)
    assert wire.strip_signatures(unsigned) == unsigned


def test_param_value_is_real32():
    pv = parse(wire.Encoder(1).param_value("VEH_T_MAX", 28.2656, 10, 26))[0]
    assert pv.param_type == mavlink2.MAV_PARAM_TYPE_REAL32 and pv.param_id == "VEH_T_MAX"
    assert pv.param_value == struct.unpack("<f", struct.pack("<f", 28.2656))[0]
    assert wire.decode_param_value(pv) == ("VEH_T_MAX", pv.param_value, 10, 26)


def _control_frames():
    mav = mavlink2.MAVLink(None, 255, 190)
    rng = random.Random(5)
    frames = [mav.set_attitude_target_encode(0, 0, 0, 0, [0, 0, 0, 0], 0, 0, 0, 0).pack(mav),   # all zero: trimmed
              mav.set_actuator_control_target_encode(0, 0, 0, 0, [0.0] * 8).pack(mav)]
    for _ in range(40):
        frames.append(mav.set_attitude_target_encode(
            rng.randrange(2 ** 32), rng.randrange(256), rng.randrange(256), rng.choice((132, 7, 0, 255)),
            [rng.uniform(-1, 1) for _ in range(4)], rng.choice((rng.uniform(-2, 2), math.nan, math.inf)),
            rng.uniform(-2, 2), rng.uniform(-2, 2), rng.choice((rng.uniform(-0.5, 1.5), 0.0))).pack(mav))
        frames.append(mav.set_actuator_control_target_encode(
            rng.choice((rng.randrange(2 ** 40) * 1000, rng.randrange(2 ** 50))), rng.choice((0, 0, 1)),
            rng.randrange(256), rng.randrange(256),
            [rng.choice((rng.uniform(-1.5, 1.5), 0.0, math.nan)) for _ in range(8)]).pack(mav))
    return frames


def test_fast_control_unpacking_equals_pymavlink_decode():
    """The hot-path unpacking of control messages gives what pymavlink's decode gives, request for request."""
    fast, slow = wire.Receiver(), wire.Receiver(fast=False)
    for frame in _control_frames():
        a, b = fast.receive(frame), slow.receive(frame)
        assert len(a) == len(b) == 1
        assert repr(a[0]) == repr(b[0])                    # repr: NaN fields compare equal too
    corrupt = bytearray(_control_frames()[3])
    corrupt[12] ^= 0xFF
    assert fast.receive(bytes(corrupt)) == [] and fast.counters.malformed == 1


def _reply_datagram(enc: wire.Encoder, s, t_us: int) -> bytes:
    return b"".join([enc.local_position(t_us, s), enc.attitude(t_us, s), enc.attitude_quaternion(t_us, s)])


def test_parse_reply_gives_what_pymavlink_decodes():
    """The pilot's fast path (wire.parse_reply) against pymavlink's parse_buffer, on the vehicle's
    own replies: random states, all-zero ones (MAVLink 2 trims the zero payload tail), mixed with
    a heartbeat and a STATUSTEXT in one datagram."""
    rng = random.Random(5)
    enc, mav = wire.Encoder(1), client()
    cases = [state()] + [state(**{k: rng.uniform(-20, 20) for k in ("x", "y", "z", "x_dot", "y_dot", "z_dot",
                                                                    "theta", "phi", "psi", "P", "Q", "R")})
                         for _ in range(50)]
    for n, s in enumerate(cases):
        t_us = n * 20_000
        extra = enc.heartbeat(True, 0, wire.SystemStatus.ACTIVE) + b"".join(enc.statustext(wire.Severity.INFO, "hi"))
        data = (extra + _reply_datagram(enc, s, t_us)) if n % 2 else _reply_datagram(enc, s, t_us)
        slow = parse(data)
        fast = wire.parse_reply(mav, data)
        want = []
        for m in slow:
            if m.get_type() == "LOCAL_POSITION_NED":
                want.append(wire.decode_local_position(m))
            elif m.get_type() == "ATTITUDE":
                want.append(wire.decode_attitude(m))
            elif m.get_type() != "ATTITUDE_QUATERNION":
                want.append(m.get_type())
        got = [m if isinstance(m, tuple) else m.get_type() for m in fast]
        assert got == want


def test_parse_reply_decodes_only_the_frames_kept_besides_the_state():
    enc, mav = wire.Encoder(1), client()
    s = state(x=2.0)
    data = (enc.heartbeat(True, 0, wire.SystemStatus.ACTIVE) + _reply_datagram(enc, s, 40_000)
            + enc.global_position(40_000, s, (47.0, 8.0, 400.0)))
    every = [m if isinstance(m, tuple) else m.get_type() for m in wire.parse_reply(mav, data)]
    assert "GLOBAL_POSITION_INT" in every and "HEARTBEAT" in every
    kept = [m if isinstance(m, tuple) else m.get_type()
            for m in wire.parse_reply(mav, data, keep={wire.message_id("HEARTBEAT")})]
    assert kept == [m for m in every if m != "GLOBAL_POSITION_INT"]


def test_coefficient_commands_are_the_bytes_pymavlink_packs():
    """encode_coefficients builds SET_ATTITUDE_TARGET itself (the pilot's hot path): the same bytes
    as pymavlink's encode + pack, sequence numbers included (wrapping at 256), for any values."""
    rng = random.Random(11)
    ours, theirs = client(), client()
    for n in range(600):
        stamp = rng.choice([0, 20, 2**32 - 20, 2**32 + 40, rng.randrange(2**33)])
        c = [rng.choice([0.0, -0.0, 1.0, -1.0, rng.uniform(-1, 1), math.nan]) for _ in range(3)]
        target = rng.choice([(1, 1), (2, 1), (1, 0)])
        got = wire.encode_coefficients(ours, stamp, *c, target=target)
        want = theirs.set_attitude_target_encode(stamp & 0xFFFFFFFF, target[0], target[1], wire.COEFFICIENT_TYPE_MASK,
                                                 [1.0, 0.0, 0.0, 0.0], c[2], c[1], 0.0, (c[0] + 1.0) / 2.0).pack(theirs)
        theirs.seq = (theirs.seq + 1) % 256
        assert got == want, n
    assert ours.seq == 600 % 256
    decoded = parse(wire.encode_coefficients(ours, 5, 0.5, -0.25, 0.75))[0]
    assert (decoded.thrust, decoded.body_pitch_rate, decoded.body_roll_rate) == (0.75, -0.25, 0.75)


def test_parse_reply_drops_corrupt_frames_and_falls_back_for_signed_ones():
    enc, mav = wire.Encoder(1), client()
    s = state(x=1.5, theta=0.25)
    good = _reply_datagram(enc, s, 20_000)
    corrupt = bytearray(good)
    corrupt[14] ^= 0xFF                                    # inside LOCAL_POSITION_NED's payload
    got = wire.parse_reply(mav, bytes(corrupt))
    assert [type(m) for m in got] == [wire.Attitude]       # the bad frame is gone, the rest kept
    signed = wire.Encoder(1, signing=wire.Signing(KEY))
    data = _reply_datagram(signed, s, 20_000)
    got = wire.parse_reply(mav, data)                      # pymavlink's parser, whole datagram
    assert [m.get_type() for m in got] == ["LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION"]


def test_a_datagram_of_many_commands_decodes_at_once_as_frame_by_frame():
    """Receiver.control_run (a pilot stepping many vehicles) gives exactly the Inbound list and the
    counters of Receiver.receive; anything it does not take (a bad CRC, a NaN, another message, too
    few frames) is left to the frame-by-frame path, with nothing counted."""
    rng = random.Random(5)
    mav = client()
    def datagram(n, **kw):
        return b"".join(wire.encode_coefficients(mav, rng.randrange(1 << 32), rng.uniform(-1, 1), rng.uniform(-1, 1),
                                                 rng.choice((0.0, rng.uniform(-1, 1))), target=(k + 1, 1), **kw)
                        for k in range(n))
    for _ in range(20):
        data = datagram(wire.RUN_MIN + rng.randrange(40))
        fast, slow = wire.Receiver(), wire.Receiver()
        run = fast.control_run(data)
        assert run is not None and run.inbounds() == slow.receive(data)
        assert [getattr(fast.counters, k) for k in ("datagrams", "frames", "malformed")] == \
               [getattr(slow.counters, k) for k in ("datagrams", "frames", "malformed")]
    data = bytearray(datagram(wire.RUN_MIN))
    data[14] ^= 0xFF                                               # a payload byte: its CRC fails
    nan = wire.frame_v2(mavlink2.MAVLink_set_attitude_target_message,
                        (0, 1.0, 0.0, 0.0, 0.0, math.nan, 0.0, 0.0, 0.6, 3, 1, wire.COEFFICIENT_TYPE_MASK), 0, 255, 190)
    for bad in (bytes(data), datagram(wire.RUN_MIN - 1), nan + datagram(wire.RUN_MIN)[len(nan):],
                datagram(wire.RUN_MIN) + wire.encode_heartbeat(mav)):
        r = wire.Receiver()
        assert r.control_run(bad) is None and r.counters.datagrams == r.counters.frames == 0


def test_crc16_rows_is_each_rows_own_crc_at_every_length():
    """sitl.wire.protocol.crc16_rows (the many-vehicle path's CRCs, one table for every length) against
    the one-message CRC, for rows of 0 to 300 bytes and every byte value, longer messages after shorter."""
    import numpy as np

    from sitl.wire.protocol import crc16, crc16_rows
    rng = np.random.default_rng(5)
    for length in (0, 1, 2, 9, 37, 49, 63, 64, 65, 120, 300, 48):
        rows = rng.integers(0, 256, (7, length), dtype=np.uint8)
        rows[0] = 0
        rows[1] = 255
        for extra in (0, 124, 255):
            want = [crc16(bytes(r) + bytes((extra,))) for r in rows]
            assert crc16_rows(rows, extra).tolist() == want
