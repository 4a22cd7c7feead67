"""The autopilot face's inbound messages (sitl/wire/navigation.py): what a Receiver(autopilot=True)
decodes from frames pymavlink packs, in SI, with bad input rejected naming the field; the
generic receiver decodes them exactly as before; the coefficients decode alike in both."""
from __future__ import annotations

import math

import pytest

from sitl import frames, wire

M = wire.mavlink2
TGT = (1, 1)


def client():
    return M.MAVLink(None, 255, 190)


def decode(frame: bytes, autopilot: bool = True):
    inbound = wire.Receiver(autopilot=autopilot).receive(frame)
    assert len(inbound) == 1
    return inbound[0]


def cmd_long(command: int, *params: float) -> bytes:
    mav = client()
    p = list(params) + [0.0] * (7 - len(params))
    return mav.command_long_encode(*TGT, command, 0, *p).pack(mav)


def cmd_int(command: int, frame: int, x: int, y: int, z: float, *params: float) -> bytes:
    mav = client()
    p = list(params) + [0.0] * (4 - len(params))
    return mav.command_int_encode(*TGT, frame, command, 0, 0, *p, x, y, z).pack(mav)


def test_navigation_commands_decode_in_si():
    nan = math.nan
    r = decode(cmd_long(M.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, nan, nan, nan, 493.0)).request
    assert isinstance(r, wire.Takeoff) and r.alt_amsl_m == 493.0
    r = decode(cmd_long(M.MAV_CMD_NAV_TAKEOFF, *[nan] * 7)).request
    assert math.isnan(r.alt_amsl_m)
    r = decode(cmd_long(M.MAV_CMD_NAV_LAND, 0, 0, 0, nan, 47.5, 8.5, 0)).request
    assert isinstance(r, wire.Land) and (r.lat_deg, r.lon_deg) == (47.5, 8.5)
    assert isinstance(decode(cmd_long(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)).request, wire.ReturnToLaunch)
    r = decode(cmd_long(M.MAV_CMD_MISSION_START, 2, 5)).request
    assert isinstance(r, wire.MissionStart) and (r.first, r.last) == (2, 5)
    r = decode(cmd_long(M.MAV_CMD_DO_CHANGE_SPEED, 1, 3.5, -1)).request
    assert isinstance(r, wire.ChangeSpeed) and (r.speed_type, r.speed_mps) == (1, 3.5)
    r = decode(cmd_long(M.MAV_CMD_DO_SET_MISSION_CURRENT, 3)).request
    assert isinstance(r, wire.SetMissionCurrent) and (r.command, r.seq) == (M.MAV_CMD_DO_SET_MISSION_CURRENT, 3)
    r = decode(cmd_long(M.MAV_CMD_DO_SET_MODE, 129, 4, 3)).request
    assert isinstance(r, wire.SetMode) and (r.base_mode, r.custom_mode, r.sub_mode) == (129, 4, 3)


def test_reposition_from_command_int_and_command_long():
    # MAVSDK's goto_location: COMMAND_INT, global frame, AMSL, change-mode flag
    r = decode(cmd_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, 473978320, 85455940, 493.0, -1, 1, 0, 0)).request
    assert isinstance(r, wire.Reposition) and r.why is None and r.change_mode and not r.alt_relative
    assert (r.lat_deg, r.lon_deg, r.alt_m) == pytest.approx((47.397832, 8.545594, 493.0), abs=1e-9)
    r = decode(cmd_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 2 ** 31 - 1, 2 ** 31 - 1, 7.0,
                       2.0, 0)).request
    assert r.alt_relative and math.isnan(r.lat_deg) and math.isnan(r.lon_deg) and not r.change_mode
    assert r.speed_mps == 2.0
    r = decode(cmd_long(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, 47.4, 8.55, 500.0)).request
    assert (r.lat_deg, r.lon_deg, r.alt_m, r.alt_relative, r.why) == (pytest.approx(47.4), pytest.approx(8.55), 500.0,
                                                                      False, None)
    r = decode(cmd_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_LOCAL_NED, 0, 0, 5.0, -1, 1)).request
    assert "frame 1" in r.why


def test_set_mode_message_is_addressed_by_system_only():
    mav = client()
    ib = decode(mav.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0x03040000).pack(mav))
    assert ib.request == wire.SetModeMessage(1, 0x03040000) and ib.target == (1, 0) and ib.changes_state


def test_mission_protocol_messages():
    mav = client()
    assert decode(mav.mission_count_encode(*TGT, 3, 1).pack(mav)).request == wire.MissionCount(3, 1)
    ib = decode(mav.mission_request_int_encode(*TGT, 2, 0).pack(mav))
    assert ib.request == wire.MissionRequest(2, 0) and not ib.changes_state
    ib = decode(mav.mission_ack_encode(*TGT, 0, 2).pack(mav))
    assert ib.request == wire.MissionAck(0, 2) and not ib.changes_state
    assert decode(mav.mission_clear_all_encode(*TGT, 255).pack(mav)).request == wire.MissionClear(255)
    assert decode(mav.mission_set_current_encode(*TGT, 4).pack(mav)).request == wire.SetMissionCurrent(None, 4)
    item = decode(mav.mission_item_int_encode(*TGT, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
                                              0, 1, 0.5, 2.0, 0.0, math.nan, 473978320, -85455940, 12.5, 0)
                  .pack(mav)).request
    assert isinstance(item, wire.MissionItem) and (item.seq, item.command, item.autocontinue) == (1, 16, 1)
    assert (item.x, item.y, item.z) == pytest.approx((47.397832, -8.545594, 12.5), abs=1e-12)
    local = decode(mav.mission_item_int_encode(*TGT, 0, M.MAV_FRAME_LOCAL_NED, 16, 0, 1, 0, 0, 0, 0, 123456, -5, 3.0,
                                               0).pack(mav)).request
    assert (local.x, local.y) == pytest.approx((12.3456, -0.0005))                 # 1e-4 m
    # what the vehicle sends back (a download) is the item it was sent, byte for byte
    enc = wire.Encoder(1, 1)
    back = wire.parse_datagram(client(), enc.mission_item_int(item, (255, 190)))[0]
    assert (back.x, back.y, back.z, back.param1, back.frame) == (473978320, -85455940, 12.5, 0.5, 6)


def test_position_setpoints_decode_by_mask_and_frame():
    mav = client()

    def sp(mask, frame=M.MAV_FRAME_LOCAL_NED, pos=(1.0, 2.0, -3.0), vel=(0.5, -0.5, 0.0), acc=(0.0, 0.0, 0.0)):
        return decode(mav.set_position_target_local_ned_encode(100, *TGT, frame, mask, *pos, *vel, *acc, 0.7, 0.0)
                      .pack(mav)).request

    assert sp(0x9F8) == wire.PositionTarget(100, False, (1.0, 2.0, -3.0), None, None)     # MAVSDK set_position_ned
    assert sp(0x9C7) == wire.PositionTarget(100, False, None, (0.5, -0.5, 0.0), None)     # set_velocity_ned
    assert sp(0x9C0).pos == (1.0, 2.0, -3.0) and sp(0x9C0).vel == (0.5, -0.5, 0.0)       # position + velocity
    assert sp(0xC3F) == wire.PositionTarget(100, False, None, None, (0.0, 0.0, 0.0))      # acceleration only
    body = sp(0x9C7, frame=M.MAV_FRAME_BODY_NED)
    assert body.body and body.vel == (0.5, -0.5, 0.0)
    for mask, frame, kw, field in [(0x9FB, 1, {}, "type_mask"), (0x9F8 | 512, 1, {}, "type_mask"),
                                   (0xFFF, 1, {}, "type_mask"), (0x9F8, 7, {}, "coordinate_frame"),
                                   (0x9F8, 1, {"pos": (math.nan, 0.0, 0.0)}, "SET_POSITION_TARGET_LOCAL_NED"),
                                   (0x9C7, 1, {"vel": (0.0, math.inf, 0.0)}, "SET_POSITION_TARGET_LOCAL_NED")]:
        r = sp(mask, frame, **kw)
        assert isinstance(r, wire.Rejected) and r.field == field, (mask, frame, r)


def test_attitude_setpoints_decode_to_roll_pitch_and_rates():
    mav = client()
    q = frames.quaternion_from_euler(frames.Euler(phi=0.2, theta=-0.1, psi=1.3))

    def att(mask, q=q, rates=(0.3, -0.2, 0.1), thrust=0.6):
        return decode(mav.set_attitude_target_encode(50, *TGT, mask, q, *rates, thrust).pack(mav)).request

    a = att(7)                                                # MAVSDK set_attitude
    assert a.kind == "attitude" and (a.phi, a.theta) == pytest.approx((0.2, -0.1), abs=1e-6) and a.thrust == \
        pytest.approx(0.6)
    r = att(128)                                              # MAVSDK set_attitude_rate
    assert r.kind == "rates" and (r.P, r.Q) == pytest.approx((0.3, -0.2)) and r.type_mask == 128
    for mask, kw, field in [(7, {"q": (0.9, 0.0, 0.0, 0.0)}, "q"), (7, {"thrust": math.nan}, "thrust"),
                            (7 | 64, {}, "type_mask"), (128 | 3, {}, "type_mask"),
                            (128, {"rates": (math.nan, 0.0, 0.0)}, "body_roll_rate")]:
        got = att(mask, **kw)
        assert isinstance(got, wire.Rejected) and got.field == field, (mask, kw, got)


def test_coefficients_decode_alike_in_both_identities_and_fast_equals_slow():
    mav = client()
    frames_ = [wire.encode_coefficients(mav, 1234, -0.5, 0.25, -0.75),
               wire.encode_actuator_coefficients(mav, 1234, -0.5, 0.25, -0.75),
               mav.set_attitude_target_encode(5, *TGT, 132, [1, 0, 0, 0], 0.0, 0.0, 0.0, 1.5).pack(mav),
               mav.set_attitude_target_encode(5, *TGT, 7, [1, 0, 0, 0], 0.0, 0.0, 0.0, 0.5).pack(mav)]
    for f in frames_[:3]:
        assert repr(decode(f, True)) == repr(decode(f, False))
    fast, slow = wire.Receiver(autopilot=True), wire.Receiver(autopilot=True, fast=False)
    for f in frames_:
        assert repr(fast.receive(f)) == repr(slow.receive(f))


def test_the_generic_receiver_decodes_these_messages_as_before():
    mav = client()
    for command in (M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_DO_REPOSITION,
                    M.MAV_CMD_MISSION_START, M.MAV_CMD_DO_CHANGE_SPEED):
        assert decode(cmd_long(command), False).request == wire.OtherCommand(command)
    for frame in (mav.set_mode_encode(1, 1, 0x03040000).pack(mav), mav.mission_count_encode(*TGT, 3, 0).pack(mav),
                  mav.mission_clear_all_encode(*TGT, 0).pack(mav)):
        assert isinstance(decode(frame, False).request, wire.Ignored)
    r = decode(mav.set_position_target_local_ned_encode(0, *TGT, 1, 0x9C7, *[0.0] * 11).pack(mav), False).request
    assert r == wire.Rejected("SET_POSITION_TARGET_LOCAL_NED", "position setpoints are not supported; send coefficients")
    r = decode(mav.set_attitude_target_encode(0, *TGT, 7, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(mav), False).request
    assert r == wire.Rejected("type_mask", "must be 132 (coefficients), got 7")
