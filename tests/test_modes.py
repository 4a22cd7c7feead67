"""The px4 identity's modes (sitl/modes.py) on the real dynamics, in process: a sitl.vehicle.Vehicle
stepped one control period per Autopilot.command, as the node runs it in real time. Each mode's
path, the mission's events, offboard setpoints and offboard loss, refusals that change nothing,
PX4's custom-mode encoding and parameters."""
from __future__ import annotations

import math

import pytest

from sitl import frames, wire
from sitl.config import ConfigError
from sitl.control import load_control_gains
from sitl.mission import ItemLimits, MissionStore
from sitl.modes import Autopilot
from sitl.px4 import (PX4_PARAMS, Mode, custom_mode_of, load_autopilot_settings, mode_of, mode_of_custom, param_value,
                      set_param)
from sitl.vehicle import PhysicsSettings, Vehicle, load_vehicle_params

M = wire.mavlink2
ORIGIN = (47.397742, 8.545594, 488.0)
P = load_vehicle_params()
DT = PhysicsSettings().control_period_ms / 1000


class Sim:
    """A vehicle, its mission store and its autopilot, stepped together; the node's part (disarm
    on the 'disarm' event) done here."""

    def __init__(self, **settings):
        self.v = Vehicle(P, PhysicsSettings())
        self.store = MissionStore(ItemLimits(ORIGIN, 1000.0, 12.0))
        st = load_autopilot_settings()
        for k, val in settings.items():
            setattr(st, k, val)
        self.ap = Autopilot(P, load_control_gains(), st, DT, ORIGIN, self.store, 1000.0)
        self.t = 0.0
        self.events: list = []
        self.log: list = []            # (t, state, mode, landed state) each period

    @property
    def s(self):
        return self.v.snapshot()

    def arm(self):
        assert self.v.arm()
        self.ap.on_arm(self.s)

    def run(self, seconds: float, until=None, setpoint=None):
        for _ in range(int(round(seconds / DT))):
            if setpoint is not None:
                self.ap.offboard_setpoint(setpoint, self.t)
            cmd = self.ap.command(self.s, self.t)
            if cmd is not None and self.v.armed:
                assert all(math.isfinite(c) and -1 <= c <= 1 for c in cmd)
                self.v.set_command(*cmd)
            self.v.step_control()
            self.t += DT
            for e in self.ap.events():
                self.events.append((round(self.t, 2), e))
                if e.kind == "disarm":
                    self.v.disarm()
                    self.ap.on_disarm(self.s)
            s = self.s
            self.log.append((self.t, s, self.ap.mode, self.ap.landed_state(s)))
            if until is not None and until(s):
                return True
        return False

    def kinds(self, kind):
        return [e.value for _, e in self.events if e.kind == kind]

    def takeoff(self, height=5.0):
        assert self.ap.takeoff(self.s, self.t, height) is None
        self.arm()
        assert self.run(15.0, until=lambda s: self.ap.mode == Mode.HOLD)
        self.run(3.0)


def item(seq, n, e, alt=5.0, command=M.MAV_CMD_NAV_WAYPOINT, **kw):
    lat, lon = (0.0, 0.0) if n is None else frames.ned_to_geodetic(ORIGIN, n, e, 0.0)[:2]   # 0, 0: "here"
    fields = dict(seq=seq, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=command, current=0, autocontinue=1,
                  param1=0.0, param2=math.nan, param3=0.0, param4=math.nan, x=lat, y=lon, z=alt, mission_type=0)
    fields.update(kw)
    return wire.MissionItem(**fields)


def load_mission(sim: Sim, items):
    sim.store.lists[0] = list(items)
    sim.store.current = 0
    sim.store.version += 1


# -- encoding and parameters -------------------------------------------------------------------------

def test_px4_custom_mode_encoding():
    assert Mode.HOLD.custom_mode == 0x03040000 == custom_mode_of(4, 3)
    assert [m.custom_mode for m in (Mode.TAKEOFF, Mode.MISSION, Mode.RTL, Mode.LAND, Mode.OFFBOARD)] == \
        [0x02040000, 0x04040000, 0x05040000, 0x06040000, 0x00060000]
    assert mode_of(6, 0) == mode_of(6, 7) == Mode.OFFBOARD
    assert mode_of(4, 4) == Mode.MISSION and mode_of_custom(0x05040000) == Mode.RTL
    assert mode_of(3, 0) is None and mode_of(2, 0) is None and mode_of(4, 9) is None   # POSCTL, ALTCTL, PRECLAND


def test_px4_parameters_keep_their_meaning_and_are_checked():
    st = load_autopilot_settings()
    names = [n for n, _ in PX4_PARAMS]
    assert {"MIS_TAKEOFF_ALT", "MPC_XY_CRUISE", "RTL_RETURN_ALT", "NAV_ACC_RAD", "COM_OF_LOSS_T"} <= set(names)
    assert param_value(st, "takeoff_alt_m") == 2.5 and param_value(st, "offboard_loss_action") == 5.0
    assert set_param(st, "MIS_TAKEOFF_ALT", "takeoff_alt_m", 7.0) is None and st.takeoff_alt_m == 7.0
    assert "MPC_XY_CRUISE" in set_param(st, "MPC_XY_CRUISE", "cruise_speed_mps", 50.0) and st.cruise_speed_mps == 5.0
    assert set_param(st, "COM_OBL_RC_ACT", "offboard_loss_action", 4.0) is None and st.offboard_loss_action == "land"
    assert "5 (Hold) or 4 (Land)" in set_param(st, "COM_OBL_RC_ACT", "offboard_loss_action", 0.0)
    assert "MPC_Z_V_AUTO_DN" in set_param(st, "MPC_Z_V_AUTO_DN", "descent_speed_mps", 2.5)   # a crash speed
    with pytest.raises(ConfigError, match="autopilot.rtl_return_alt_m"):
        load_autopilot_settings({"autopilot": {"rtl_return_alt_m": -5.0}})
    with pytest.raises(ConfigError, match="autopilot.offboard_loss_action"):
        load_autopilot_settings({"autopilot": {"offboard_loss_action": "posctl"}})


# -- takeoff, hold, goto, land ----------------------------------------------------------------------

def test_takeoff_sent_disarmed_then_armed_climbs_and_holds():
    sim = Sim()
    assert sim.ap.takeoff(sim.s, 0.0, 5.0) is None and sim.ap.mode == Mode.TAKEOFF
    sim.run(1.0)
    assert sim.s.on_ground and sim.s.z == 0.0                   # disarmed: nothing flies
    sim.arm()
    assert sim.run(15.0, until=lambda s: sim.ap.mode == Mode.HOLD)
    climbing = [ls for _, s, _, ls in sim.log if not s.on_ground and sim.ap.mode]
    assert wire.LandedState.TAKEOFF in climbing
    assert max(-s.z_dot for _, s, _, _ in sim.log) <= 1.5 + 0.01      # MPC_TKO_SPEED
    sim.run(4.0)
    s = sim.s
    assert s.z == pytest.approx(-5.0, abs=0.05) and math.hypot(s.x, s.y) < 0.01
    assert sim.kinds("mode") == [Mode.TAKEOFF, Mode.HOLD]
    assert sim.ap.landed_state(s) == wire.LandedState.IN_AIR


def test_takeoff_default_height_is_mis_takeoff_alt_and_refused_when_crashed():
    sim = Sim(takeoff_alt_m=3.0)
    sim.arm()
    assert sim.ap.takeoff(sim.s, 0.0, math.nan) is None
    sim.run(10.0)
    assert sim.s.z == pytest.approx(-3.0, abs=0.05)
    crashed = Sim()
    crashed.v.reset((0.0, 0.0, -10.0), 0.0)
    crashed.v.set_command(-1.0, 0.0, 0.0)
    for _ in range(400):
        crashed.v.step_control()
    assert crashed.s.crashed
    before = crashed.ap.mode
    assert "crashed" in crashed.ap.takeoff(crashed.s, 0.0, 5.0)
    assert "crashed" in crashed.ap.set_mode(Mode.LAND, crashed.s, 0.0)
    assert crashed.ap.mode == before and crashed.ap.events() == []


def test_reposition_goes_ten_metres_north_and_holds_within_a_metre():
    sim = Sim()
    sim.takeoff(5.0)
    assert sim.ap.reposition(sim.s, sim.t, (10.0, math.nan, math.nan), math.nan, True) is None
    start = sim.t
    assert sim.run(10.0, until=lambda s: math.hypot(s.x - 10.0, s.y) < 1.0)
    assert sim.t - start < 4.0
    sim.run(5.0)
    s = sim.s
    assert math.dist((s.x, s.y, s.z), (10.0, 0.0, -5.0)) < 0.05
    assert max(math.hypot(s.x_dot, s.y_dot) for _, s, _, _ in sim.log) <= 5.0 + 0.05    # MPC_XY_CRUISE
    assert sim.ap.change_speed(1, 2.0) is None
    sim.ap.reposition(sim.s, sim.t, (0.0, 0.0, -5.0), math.nan, False)
    n = len(sim.log)
    sim.run(3.0)
    assert max(math.hypot(s.x_dot, s.y_dot) for _, s, _, _ in sim.log[n:]) <= 2.0 + 0.05  # DO_CHANGE_SPEED
    assert "not in (0" in sim.ap.change_speed(1, 40.0) and "speed type" in sim.ap.change_speed(7, 1.0)


def test_reposition_refused_on_the_ground_and_below_it():
    sim = Sim()
    assert "take off first" in sim.ap.reposition(sim.s, 0.0, (10.0, 0.0, -5.0), math.nan, True)
    sim.takeoff(5.0)
    assert "height" in sim.ap.reposition(sim.s, sim.t, (0.0, 0.0, 3.0), math.nan, True)


def test_land_descends_touches_down_gently_and_disarms():
    sim = Sim()
    sim.takeoff(8.0)
    n = len(sim.log)
    assert sim.ap.land(sim.s, sim.t) is None
    assert sim.run(30.0, until=lambda s: not s.armed)
    log = sim.log[n:]
    touch = next(i for i, (_, s, _, _) in enumerate(log) if s.on_ground)
    assert max(s.z_dot for _, s, _, _ in log) <= 1.5 + 0.01                   # MPC_Z_V_AUTO_DN
    assert log[touch - 1][1].z_dot <= 0.7 + 0.02                               # MPC_LAND_SPEED at the touch
    assert wire.LandedState.LANDING in [ls for *_, ls in log[:touch]]
    disarmed_after = log[-1][0] - log[touch][0]
    assert disarmed_after == pytest.approx(2.0, abs=0.05)                      # COM_DISARM_LAND
    assert not sim.s.crashed and sim.ap.landed_state(sim.s) == wire.LandedState.ON_GROUND
    assert sim.kinds("mode")[-2:] == [Mode.LAND, Mode.HOLD]


def test_rtl_climbs_flies_home_and_lands():
    sim = Sim(rtl_return_alt_m=12.0)
    sim.takeoff(4.0)
    sim.ap.reposition(sim.s, sim.t, (30.0, -20.0, -4.0), math.nan, True)
    sim.run(12.0)
    n = len(sim.log)
    assert sim.ap.rtl(sim.s, sim.t) is None
    assert sim.run(60.0, until=lambda s: not s.armed)
    log = sim.log[n:]
    top = min(s.z for _, s, _, _ in log)
    assert top == pytest.approx(-12.0, abs=0.3)
    up = next(i for i, (_, s, _, _) in enumerate(log) if s.z < -11.5)
    assert math.hypot(log[up][1].x - 30.0, log[up][1].y + 20.0) < 0.1           # climbed where it was first
    back = [s for _, s, _, _ in log[up:] if math.hypot(s.x, s.y) > 3.0]
    assert back and all(s.z < -11.0 for s in back)                              # and flew home high
    s = sim.s
    assert math.hypot(s.x, s.y) < 2.0 and s.on_ground and not s.crashed       # home, within NAV_ACC_RAD
    assert Mode.RTL in sim.kinds("mode")
    ground = Sim()
    assert "landed" in ground.ap.rtl(ground.s, 0.0) and ground.ap.mode == Mode.HOLD


# -- missions -------------------------------------------------------------------------------------------

def test_mission_of_three_waypoints_reports_each_and_ends_in_hold():
    sim = Sim()
    sim.takeoff(5.0)
    load_mission(sim, [item(0, 10, 10), item(1, 0, 10), item(2, 0, 0)])
    assert sim.ap.mission_state() == wire.MissionState.NOT_STARTED
    assert sim.ap.set_mode(Mode.MISSION, sim.s, sim.t) is None
    assert sim.ap.mission_state() == wire.MissionState.ACTIVE
    assert sim.run(40.0, until=lambda s: sim.ap.mode == Mode.HOLD)
    assert sim.kinds("reached") == [0, 1, 2] and sim.kinds("current") == [0, 1, 2]
    assert sim.ap.mission_state() == wire.MissionState.COMPLETE
    sim.run(5.0)
    assert math.dist((sim.s.x, sim.s.y, sim.s.z), (0.0, 0.0, -5.0)) < 0.1


def test_a_mission_ends_stopped_at_its_last_waypoint_even_with_do_items_after_it():
    sim = Sim()
    sim.takeoff(5.0)
    speed = item(2, None, None, 0.0, M.MAV_CMD_DO_CHANGE_SPEED, frame=M.MAV_FRAME_MISSION, param1=1, param2=5.0)
    load_mission(sim, [item(0, 15, 0, param2=3.0), item(1, 15, 15, param2=3.0), speed])   # as MAVSDK uploads them
    sim.ap.set_mode(Mode.MISSION, sim.s, sim.t)
    assert sim.run(40.0, until=lambda s: sim.ap.mode == Mode.HOLD)
    reached = {e.value: t for t, e in sim.events if e.kind == "reached"}
    at = {round(t, 2): s for t, s, _, _ in sim.log}
    assert list(reached) == [0, 1, 2]
    assert math.hypot(at[reached[0]].x_dot, at[reached[0]].y_dot) > 2.0            # flew through the first
    assert math.hypot(at[reached[1]].x_dot, at[reached[1]].y_dot) <= 0.3            # stopped at the last


def test_mission_waypoint_hold_time_speed_item_and_rtl_item():
    sim = Sim(rtl_return_alt_m=6.0)
    sim.takeoff(5.0)
    speed = item(1, None, None, 0.0, M.MAV_CMD_DO_CHANGE_SPEED, frame=M.MAV_FRAME_MISSION, param1=1, param2=2.0)
    load_mission(sim, [item(0, 5, 0, param1=2.0), speed, item(2, 15, 0),
                       item(3, None, None, 0.0, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)])
    sim.ap.set_mode(Mode.MISSION, sim.s, sim.t)
    assert sim.run(80.0, until=lambda s: not s.armed)
    reached_at = dict((e.value, t) for t, e in sim.events if e.kind == "reached")
    assert list(reached_at) == [0, 1, 2]                             # an RTL item is not "reached" (as PX4)
    arrive = next(t for t, s, _, _ in sim.log if math.hypot(s.x - 5.0, s.y) <= 2.0)
    assert reached_at[0] - arrive == pytest.approx(2.0, abs=0.1)    # held param1 s
    leg = [s for t, s, mode, _ in sim.log if reached_at[1] < t < reached_at[2]]
    assert max(math.hypot(s.x_dot, s.y_dot) for s in leg) <= 2.0 + 0.05
    assert Mode.RTL in sim.kinds("mode") and math.hypot(sim.s.x, sim.s.y) < 2.0 and sim.s.on_ground


def test_mission_started_on_the_ground_lifts_off_vertically_and_a_land_item_disarms():
    sim = Sim()
    sim.arm()
    load_mission(sim, [item(0, 10, 0, alt=6.0), item(1, 10, 0, 0.0, M.MAV_CMD_NAV_LAND)])
    assert sim.ap.set_mode(Mode.MISSION, sim.s, sim.t) is None
    assert sim.run(60.0, until=lambda s: not s.armed)
    below = [s for _, s, _, _ in sim.log if -s.z < 2.0 and not s.on_ground and s.x < 5.0]
    assert below and max(abs(s.x) for s in below) < 0.05          # straight up first
    assert sim.kinds("reached") == [0, 1]
    assert math.hypot(sim.s.x - 10.0, sim.s.y) < 2.0 and sim.s.on_ground and not sim.s.crashed


def test_mission_refusals_and_set_current():
    sim = Sim()
    assert "no mission" in sim.ap.set_mode(Mode.MISSION, sim.s, 0.0)
    assert "no mission" in sim.ap.mission_start(sim.s, 0.0, 0, -1)
    load_mission(sim, [item(0, 10, 0), item(1, 0, 10)])
    assert "no item 5" in sim.ap.mission_start(sim.s, 0.0, 5, -1) and sim.ap.mode == Mode.HOLD
    assert sim.ap.set_current(sim.s, 0.0, 1) is None and sim.store.current == 1
    assert "no item 2" in sim.ap.set_current(sim.s, 0.0, 2) and sim.store.current == 1


# -- offboard -------------------------------------------------------------------------------------------

def test_offboard_needs_a_setpoint_first_then_follows_velocity():
    sim = Sim()
    sim.takeoff(5.0)
    assert "COM_OF_LOSS_T" in sim.ap.set_mode(Mode.OFFBOARD, sim.s, sim.t) and sim.ap.mode == Mode.HOLD
    east = wire.PositionTarget(0, False, None, (0.0, 1.5, 0.0), None)
    sim.ap.offboard_setpoint(east, sim.t)
    assert sim.ap.set_mode(Mode.OFFBOARD, sim.s, sim.t) is None
    y0 = sim.s.y
    sim.run(4.0, setpoint=east)
    assert 4.0 <= sim.s.y - y0 <= 8.0 and sim.s.y_dot == pytest.approx(1.5, abs=0.02)
    assert sim.ap.target() == (None, (0.0, 1.5, 0.0))


def test_offboard_position_attitude_rates_and_body_velocity():
    sim = Sim()
    sim.takeoff(5.0)
    goal = wire.PositionTarget(0, False, (3.0, -4.0, -8.0), None, None)
    sim.ap.offboard_setpoint(goal, sim.t)
    sim.ap.set_mode(Mode.OFFBOARD, sim.s, sim.t)
    sim.run(10.0, setpoint=goal)
    assert math.dist((sim.s.x, sim.s.y, sim.s.z), goal.pos) < 0.05
    tilt = wire.AttitudeTarget(0, "attitude", 0.1, -0.05, 0.0, 0.0, 0.5, 7)
    sim.run(1.0, setpoint=tilt)
    assert (sim.s.phi, sim.s.theta) == pytest.approx((0.1, -0.05), abs=1e-3)
    spin = wire.AttitudeTarget(0, "rates", 0.0, 0.0, 0.0, 0.5, 0.5, 128)
    sim.run(0.2, setpoint=spin)
    assert sim.s.Q == pytest.approx(0.5, abs=1e-3)
    level = Sim()
    level.v.reset((0.0, 0.0, -10.0), 1.0)                       # heading 1 rad: forward is north-east
    fwd = wire.PositionTarget(0, True, None, (2.0, 0.0, 0.0), None)
    level.ap.on_reset(level.s, 0.0)
    level.ap.offboard_setpoint(fwd, 0.0)
    level.run(4.0, setpoint=fwd)
    s = level.s
    assert (s.x_dot, s.y_dot) == pytest.approx((2.0 * math.cos(1.0), 2.0 * math.sin(1.0)), abs=0.05)


@pytest.mark.parametrize("action, mode", [("hold", Mode.HOLD), ("land", Mode.LAND)])
def test_offboard_loss_goes_to_the_com_obl_rc_act_mode(action, mode):
    sim = Sim(offboard_loss_action=action)
    sim.takeoff(5.0)
    east = wire.PositionTarget(0, False, None, (0.0, 2.0, 0.0), None)
    sim.ap.offboard_setpoint(east, sim.t)
    sim.ap.set_mode(Mode.OFFBOARD, sim.s, sim.t)
    sim.run(2.0, setpoint=east)
    last = sim.t
    sim.run(2.0)
    lost = [(t, e) for t, e in sim.events if e.kind == "warning"]
    assert len(lost) == 1 and "offboard" in lost[0][1].text and action.upper() in lost[0][1].text
    assert lost[0][0] - last == pytest.approx(1.0 + DT, abs=DT + 1e-9)       # COM_OF_LOSS_T
    assert sim.ap.mode == mode
    if mode == Mode.HOLD:
        sim.run(5.0)
        assert math.hypot(sim.s.x_dot, sim.s.y_dot) < 0.02                   # braked and holding


def test_coefficients_put_any_mode_in_offboard_and_fly_as_held():
    sim = Sim()
    sim.takeoff(5.0)
    sim.ap.coefficients(sim.s, sim.t)
    assert sim.ap.mode == Mode.OFFBOARD and sim.ap.command(sim.s, sim.t) is None
    sim.run(3.0)                                                  # no offboard loss for the coefficients here
    assert sim.ap.mode == Mode.OFFBOARD and not [e for _, e in sim.events if e.kind == "warning"]


def test_home_is_where_it_was_armed_on_the_ground():
    sim = Sim()
    sim.v.reset((7.0, -3.0, 0.0), 0.0)
    sim.v.disarm()
    sim.arm()
    assert sim.ap.home == (7.0, -3.0, 0.0)
    sim.v.reset((50.0, 50.0, -10.0), 0.0)             # armed in the air by a reset: home stays
    sim.ap.on_arm(sim.s)
    assert sim.ap.home == (7.0, -3.0, 0.0)
