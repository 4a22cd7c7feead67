"""Real-time clock against the real wall clock, through a real sitl-run: held commands and the failsafe
(DESIGN §3 "Clock"). Speed-up, the failsafe's timing and t_min action are tested on a fake clock
(tests/test_endpoint_clock.py), where host load cannot move them."""
from __future__ import annotations

import time

import pytest

from sitl import wire
from pymavlink.dialects.v20 import common as mavlink2


def texts(msgs) -> list[str]:
    return [wire.decode_statustext(m) for m in msgs if m.get_type() == "STATUSTEXT"]


def test_held_command_and_failsafe_hover(sitl):
    link = sitl("--no-record").link()
    link.send(wire.encode_reset(link.mav, (0.0, 0.0, -10.0), 0.0))
    assert link.wait("COMMAND_ACK", 1.0).result == wire.Result.ACCEPTED
    link.send(wire.encode_coefficients(link.mav, 0, 0.0, 0.01, -0.01))  # pitch up, roll left: held
    t_cmd = time.monotonic()
    failsafe_at, msgs = None, []
    end = t_cmd + 3.0
    while time.monotonic() < end and failsafe_at is None:
        for m in link.recv(0.05):
            msgs.append(m)
            if m.get_type() == "STATUSTEXT" and wire.decode_statustext(m).startswith("FAILSAFE"):
                failsafe_at = time.monotonic()
    assert failsafe_at is not None, texts(msgs)
    assert 0.9 <= failsafe_at - t_cmd <= 2.0                           # 1.0 s of sim time at speed-up 1
    tilted = [m for m in msgs if m.get_type() == "ATTITUDE"][-1]
    assert tilted.pitch > 0.1 and tilted.roll < -0.1                   # the held command acted
    hb = link.wait("HEARTBEAT", 1.5)
    assert hb.system_status == mavlink2.MAV_STATE_CRITICAL and wire.decode_heartbeat(hb).armed
    st = link.wait("SYS_STATUS", 1.5)
    assert st.onboard_control_sensors_enabled & mavlink2.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    # the PD levels it (~1 s of sim) and holds the height
    link.wait("ATTITUDE", 5.0, lambda m: abs(m.pitch) < 0.03 and abs(m.roll) < 0.03)
    time.sleep(0.5)
    link.drain()
    lp = link.wait("LOCAL_POSITION_NED", 1.0)
    assert abs(lp.vz) < 0.5 and -12.0 < lp.z < -8.0
    link.send(wire.encode_coefficients(link.mav, 0, 0.0, 0.0, 0.0))  # a valid command takes over again
    assert "control resumed" in [wire.decode_statustext(link.wait("STATUSTEXT", 1.0))]
    hb = link.wait("HEARTBEAT", 1.5)
    assert hb.system_status == mavlink2.MAV_STATE_ACTIVE


def test_commands_while_disarmed_are_refused(sitl):
    link = sitl("--no-record").link()
    link.send(wire.encode_coefficients(link.mav, 0, 1.0, 0.0, 0.0))
    assert "command ignored: disarmed" in wire.decode_statustext(link.wait("STATUSTEXT", 1.0))
    link.drain()
    act = link.wait("ACTUATOR_CONTROL_TARGET", 1.0)
    lp = link.wait("LOCAL_POSITION_NED", 1.0)
    assert wire.decode_applied_coefficients(act) == (0.0, 0.0, 0.0) and lp.z == 0.0


@pytest.mark.parametrize("mode,accepted", [(1.0, True), (0.0, False)])
def test_coefficient_mode_parameter_selects_the_carriers(sitl, mode, accepted):
    link = sitl("--no-record").link()
    link.send(link.mav.param_set_encode(1, 1, b"SIM_COEF_MODE", mode, 9).pack(link.mav))
    assert link.wait("PARAM_VALUE", 1.0).param_value == mode
    link.send(wire.encode_reset(link.mav, (0.0, 0.0, -10.0), 0.0))
    link.wait("COMMAND_ACK", 1.0)
    link.drain()
    link.send(wire.encode_coefficients(link.mav, 0, 0.5, 0.0, 0.0))
    msgs = link.collect(0.3)
    applied = wire.decode_applied_coefficients([m for m in msgs if m.get_type() == "ACTUATOR_CONTROL_TARGET"][-1])
    assert (applied[0] == 0.5) == accepted
    assert any("SIM_COEF_MODE is 0" in t for t in texts(msgs)) != accepted
    link.send(wire.encode_actuator_coefficients(link.mav, 0, 0.0, 0.2, 0.0))   # accepted in both modes
    msgs = link.collect(0.3)
    applied = wire.decode_applied_coefficients([m for m in msgs if m.get_type() == "ACTUATOR_CONTROL_TARGET"][-1])
    assert applied == pytest.approx((0.0, 0.2, 0.0))


def test_a_speedup_beyond_the_cpu_is_reported_and_the_link_stays_alive(sitl):
    # 16 vehicles at the largest speed-up ask 800,000 vehicle-steps/s of wall clock, beyond any CPU
    # this runs on (one vehicle at 1000x, 50,000 steps/s, is within a Zen 5 core's reach)
    v = sitl("--speedup", "1000", "--vehicles", "16", "--no-record")
    link = v.link()
    link.send(wire.encode_reset(link.mav, (0.0, 0.0, -500.0), 0.0))   # all of them in the air: every step integrates
    assert link.wait("COMMAND_ACK", 1.0).result == wire.Result.ACCEPTED
    link.drain()
    msgs = link.collect(2.5)
    assert sum(m.get_type() == "LOCAL_POSITION_NED" for m in msgs) >= 25     # streams not starved
    assert link.command(wire.CMD_REQUEST_MESSAGE, 148, timeout=0.5).result == wire.Result.ACCEPTED
    assert "cannot keep up with speed-up 1000" in v.stderr()
