"""The flight modes of the px4 identity (DESIGN §3 "Standard autopilot face"): :class:`Autopilot`,
the mode logic that turns the current mode into a setpoint of the onboard cascade (sitl/control.py)
every control period. PX4's mode encoding and the parameters the modes read: sitl/px4.py.

Modes (each flies the cascade toward a point or along a speed):

* **HOLD** holds a point: where the vehicle stops (entered while moving: the point its velocity
  loop brakes to), or where DO_REPOSITION sent it. On the ground it idles (the rotors at the
  thrust floor) unless its point is above the ground.
* **TAKEOFF** climbs at MPC_TKO_SPEED to MIS_TAKEOFF_ALT (or the command's altitude) above home,
  then HOLD there. Accepted while disarmed (QGroundControl sends it, then arms).
* **LAND** flies to its point at the current height, descends (MPC_Z_V_AUTO_DN, MPC_LAND_SPEED
  below MPC_LAND_ALT2), touches down, and disarms COM_DISARM_LAND s later (then HOLD).
* **RTL** climbs to RTL_RETURN_ALT (if lower), flies home at MPC_XY_CRUISE, lands as LAND does.
* **MISSION** flies the uploaded items from the current one (sitl/mission.py lists what is
  flown), with MISSION_CURRENT and MISSION_ITEM_REACHED events, then HOLD (or RTL for an RTL
  item, or disarmed after a LAND item). A waypoint is reached within NAV_ACC_RAD (the item's
  acceptance radius if it has one) and NAV_MC_ALT_RAD, then held its hold time; the last one
  only once the vehicle has stopped there. Started on the ground it first climbs vertically.
* **OFFBOARD** follows the last setpoint: the three coefficients (the node holds them as it always
  did: :meth:`Autopilot.command` returns None), or a standard setpoint (position, velocity,
  acceleration, attitude + thrust, body rates + thrust). A standard setpoint older than
  COM_OF_LOSS_T (sim time) loses offboard: HOLD or LAND (COM_OBL_RC_ACT). The node calls this in
  real time only; lockstep has no offboard-loss failsafe.

Home is the ground point below the vehicle where it was last armed on the ground (the origin at
first). Yaw is not controlled (sitl/control.py): yaw setpoints and headings are not followed.
The object is socket-free: the node feeds it the vehicle state and the requests, runs
:meth:`Autopilot.command` each control period and acts on the :class:`Event` s it returns.

Over 500 lines on purpose: one class whose six modes share one state (the point flown to, home,
the speed, the mission cursor, the landing timer); split by mode they would hand it around.
"""
from __future__ import annotations

import math
from typing import NamedTuple

from sitl.control import Cascade, ControlGains, Limits
from sitl.frames import geodetic_to_ned
from sitl.mission import (DO_CHANGE_SPEED, NAV_DELAY, NAV_LAND, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH,
                          NAV_TAKEOFF, NAV_WAYPOINT, MissionStore)
from sitl.px4 import SPEED_RANGES, AutopilotSettings, Mode
from sitl.vehicle import VehicleParams
from sitl.wire import RELATIVE_ALT_FRAMES, AttitudeTarget, LandedState, MissionItem, MissionState, PositionTarget

# -- events ---------------------------------------------------------------------------------------

class Event(NamedTuple):
    """What the node must act on: ``kind`` 'mode' (``value`` the new Mode, ``text`` why), 'current'
    (the current mission item ``value``), 'reached' (item ``value``), 'disarm' (after a landing),
    'warning' (``text`` to announce)."""
    kind: str
    value: object = None
    text: str = ""


_IDLE = (-1.0, 0.0, 0.0)
_OFFBOARD = Mode.OFFBOARD   # flies_coefficients runs once a vehicle a lockstep step: no enum lookup there
STOPPED_MPS = 0.3            # the last mission waypoint is reached only this slow (horizontally)
_FLOWN_TO = frozenset((NAV_WAYPOINT, NAV_LOITER_TIME, NAV_TAKEOFF, NAV_LAND))   # items with a point to fly to


class Autopilot:
    """The mode logic of one vehicle (module docstring). Times ``t`` are sim time in s; ``s`` is the
    vehicle's current `sitl.vehicle.VehicleState`."""

    def __init__(self, params: VehicleParams, gains: ControlGains, settings: AutopilotSettings, dt_s: float,
                 origin: tuple[float, float, float], store: MissionStore, max_height_m: float):
        self.p = params
        self.max_height_m = max_height_m        # takeoff and reposition heights above home at most this
        self.cascade = Cascade(params, gains, dt_s)
        self.settings = settings
        self.origin = origin
        self.store = store
        self.mode = Mode.HOLD
        self.home = (0.0, 0.0, 0.0)
        self._events: list[Event] = []
        self._target: tuple[float, float, float] = (0.0, 0.0, 0.0)   # the point the mode flies to
        self._speed_xy: float | None = None                         # DO_CHANGE_SPEED / reposition speed
        self._climb: float | None = None
        self._descent: float | None = None
        self._phase = ""                                            # within a mode: 'climb', 'return', 'land', ...
        self._landed_at: float | None = None                        # sim time of a landing's touchdown
        self._wait_until: float | None = None                       # a mission item's hold time
        self._sp: PositionTarget | AttitudeTarget | None = None     # the last standard offboard setpoint ...
        self._sp_t = -math.inf                                      # ... and its sim time
        self._coefficients_t = -math.inf                            # the last coefficient command
        self._offboard_kind = "coefficients"                        # what OFFBOARD follows
        self._item: MissionItem | None = None                       # the mission item being flown
        self._liftoff_z = 0.0                                       # a mission's vertical takeoff first
        self._mission_done = False                                  # the last mission run ended

    # -- requests ---------------------------------------------------------------------------------
    def set_mode(self, mode: Mode, s, t: float, reason: str = "commanded") -> str | None:
        """Switch to ``mode`` as a GCS asks (DO_SET_MODE, SET_MODE): None, or why not (unchanged)."""
        why = self._refusal(mode, s, t)
        if why is not None:
            return why
        self._speed_xy = self._climb = self._descent = None
        if mode == Mode.HOLD:
            self._hold_here(s)
        elif mode == Mode.TAKEOFF:
            self._takeoff_to(s, self.settings.takeoff_alt_m)
        elif mode == Mode.LAND:
            self._land_at(s, s.x, s.y)
        elif mode == Mode.RTL:
            self._enter_rtl(s)
        elif mode == Mode.MISSION:
            self._mission_done = False
            self._start_item(s, t)
        elif mode == Mode.OFFBOARD:
            self._offboard_kind = "standard" if self._sp_t >= self._coefficients_t else "coefficients"
        self._switch(mode, reason)
        if mode == Mode.MISSION:
            self._events.append(Event("current", self.store.current))
        return None

    def _refusal(self, mode: Mode, s, t: float) -> str | None:
        if s.crashed:
            return "crashed: reset first"
        if mode == Mode.RTL and (s.on_ground or not s.armed):
            return "RTL: landed"
        if mode == Mode.MISSION and not self.store.mission:
            return "mission: no mission uploaded"
        if mode == Mode.OFFBOARD and t - max(self._sp_t, self._coefficients_t) > self.settings.offboard_loss_s:
            return f"offboard: no setpoint in the last {self.settings.offboard_loss_s:g} s (COM_OF_LOSS_T)"
        return None

    def takeoff(self, s, t: float, height_m: float) -> str | None:
        """NAV_TAKEOFF to ``height_m`` above home (NaN: MIS_TAKEOFF_ALT): None, or why not."""
        if s.crashed:
            return "takeoff: crashed, reset first"
        if math.isnan(height_m):
            height_m = self.settings.takeoff_alt_m
        if not 0.0 < height_m <= self.max_height_m:
            return f"takeoff: height {height_m:g} m above home not in (0, {self.max_height_m:g}]"
        self._speed_xy = self._climb = self._descent = None
        self._takeoff_to(s, height_m)
        self._switch(Mode.TAKEOFF, "takeoff")
        return None

    def land(self, s, t: float, n: float = math.nan, e: float = math.nan) -> str | None:
        """NAV_LAND at NED (n, e) (NaN: here)."""
        if s.crashed:
            return "land: crashed, reset first"
        self._land_at(s, s.x if math.isnan(n) else n, s.y if math.isnan(e) else e)
        self._switch(Mode.LAND, "land")
        return None

    def reposition(self, s, t: float, ned: tuple[float, float, float], speed_mps: float,
                   change_mode: bool) -> str | None:
        """DO_REPOSITION to NED ``ned`` (NaN components: the current ones) at ``speed_mps`` (NaN or
        < 0: MPC_XY_CRUISE), then hold there."""
        if s.crashed:
            return "reposition: crashed, reset first"
        if not s.armed or s.on_ground:
            return "reposition: not flying (take off first)"
        if self.mode != Mode.HOLD and not change_mode:
            return "reposition: not in HOLD and the change-mode flag is not set"
        n, e, d = (c if math.isfinite(c) else cur for c, cur in zip(ned, (s.x, s.y, s.z)))
        if not -self.max_height_m <= d <= 0.0:
            return f"reposition: height {-d:g} m above home not in [0, {self.max_height_m:g}]"
        self._target = (n, e, d)
        if math.isfinite(speed_mps) and speed_mps > 0:
            self._speed_xy = min(speed_mps, self.p.v_max_x_mps, self.p.v_max_y_mps)
        if self.mode != Mode.HOLD:
            self._switch(Mode.HOLD, "reposition")
        return None

    def mission_start(self, s, t: float, first: int, last: int) -> str | None:
        """MISSION_START from item ``first`` (``last`` is not used: the mission flies to its end)."""
        if not self.store.mission:
            return "mission: no mission uploaded"
        if not self.store.set_current(first):
            return f"mission: no item {first}"
        return self.set_mode(Mode.MISSION, s, t, "mission start")

    def set_current(self, s, t: float, seq: int) -> str | None:
        """The current mission item (MISSION_SET_CURRENT, DO_SET_MISSION_CURRENT); flown at once in MISSION."""
        if not self.store.set_current(seq):
            return f"mission: no item {seq}"
        self._events.append(Event("current", seq))
        if self.mode == Mode.MISSION:
            self._start_item(s, t)
        return None

    def change_speed(self, speed_type: int, speed_mps: float) -> str | None:
        """DO_CHANGE_SPEED for the flight under way: type 0, 1 horizontal, 2 climb, 3 descent; -1: default."""
        default = speed_mps == -1.0
        limits = {0: (self.p.v_max_x_mps, "_speed_xy"), 1: (self.p.v_max_x_mps, "_speed_xy"),
                  2: (SPEED_RANGES["climb_speed_mps"][1], "_climb"), 3: (SPEED_RANGES["descent_speed_mps"][1], "_descent")}
        if speed_type not in limits:
            return f"change speed: speed type {speed_type} unknown"
        top, attr = limits[speed_type]
        if not (default or (math.isfinite(speed_mps) and 0.0 < speed_mps <= top)):
            return f"change speed: {speed_mps:g} m/s not in (0, {top:g}]"
        setattr(self, attr, None if default else speed_mps)
        return None

    def rtl(self, s, t: float) -> str | None:
        return self.set_mode(Mode.RTL, s, t, "return")

    def offboard_setpoint(self, sp: PositionTarget | AttitudeTarget, t: float) -> None:
        """A standard setpoint (decoded and checked by the wire); flown in OFFBOARD, and what lets
        OFFBOARD be entered (a setpoint must stream first, as PX4 wants)."""
        self._sp = sp
        self._sp_t = t
        if self.mode == Mode.OFFBOARD:
            self._offboard_kind = "standard"

    def coefficients(self, s, t: float) -> None:
        """A coefficient command was applied (any armed mode): the vehicle is in OFFBOARD under it."""
        self._coefficients_t = t
        self._offboard_kind = "coefficients"
        if self.mode != Mode.OFFBOARD:
            self._switch(Mode.OFFBOARD, "coefficients")

    def on_reset(self, s, t: float) -> None:
        """A reset (31010): OFFBOARD under the coefficients, as training needs."""
        self._landed_at = None
        self.coefficients(s, t)

    def on_arm(self, s) -> None:
        """Armed: home is the ground point below, if it is on the ground."""
        if s.on_ground:
            self.home = (s.x, s.y, 0.0)

    def on_disarm(self, s) -> None:
        self._landed_at = None

    def mission_changed(self, s, t: float) -> None:
        """The mission list was replaced or cleared: restart from its current item, or HOLD."""
        if self.mode != Mode.MISSION:
            return
        if not self.store.mission:
            self._hold_here(s)
            self._switch(Mode.HOLD, "mission cleared")
        else:
            self._start_item(s, t)

    def events(self) -> list[Event]:
        out, self._events = self._events, []
        return out

    # -- what the node shows ----------------------------------------------------------------------
    @property
    def flies_coefficients(self) -> bool:
        """OFFBOARD under the coefficients: the node holds the last coefficient command (and its
        failsafe, SIM_FS_*, watches that stream) as the generic vehicle does."""
        return self.mode is _OFFBOARD and self._offboard_kind == "coefficients"

    def landed_state(self, s) -> LandedState:
        if s.on_ground:
            return LandedState.ON_GROUND
        if self.mode == Mode.TAKEOFF or self._phase == "takeoff":
            return LandedState.TAKEOFF
        if self.mode in (Mode.LAND, Mode.RTL, Mode.MISSION) and self._phase == "descend":
            return LandedState.LANDING
        return LandedState.IN_AIR

    def mission_state(self) -> MissionState:
        """MISSION_CURRENT.mission_state."""
        if not self.store.mission:
            return MissionState.NO_MISSION
        if self.mode == Mode.MISSION:
            return MissionState.ACTIVE
        if self._mission_done:
            return MissionState.COMPLETE
        return MissionState.PAUSED if self._item is not None else MissionState.NOT_STARTED

    def target(self):
        """(position NED or None, velocity NED or None) of what the mode flies to now."""
        if self.mode == Mode.OFFBOARD:
            sp = self._sp
            if self._offboard_kind == "standard" and isinstance(sp, PositionTarget) and not sp.body:
                return sp.pos, sp.vel
            return None, None
        return self._target, None

    # -- every control period ---------------------------------------------------------------------
    def command(self, s, t: float):
        """(c_T, c_My, c_Mx) for this control period, or None (OFFBOARD under the coefficients:
        the node's held command flies). Advances the mode (reached points, landings, timeouts)."""
        mode = self.mode
        if mode == Mode.OFFBOARD:
            return self._offboard(s, t)
        if not s.armed:
            return None
        if mode == Mode.HOLD:
            return self._fly_to(s, self._target)
        if mode == Mode.TAKEOFF:
            if abs(s.z - self._target[2]) < self.settings.alt_acceptance_m:
                self._switch(Mode.HOLD, "takeoff altitude reached")
            return self._fly_to(s, self._target, up=self._climb or self.settings.takeoff_speed_mps)
        if mode == Mode.LAND:
            return self._landing(s, t, on_touchdown=None)
        if mode == Mode.RTL:
            return self._rtl(s, t)
        return self._mission(s, t)

    # -- modes ------------------------------------------------------------------------------------
    def _limits(self, up: float | None = None, down: float | None = None) -> Limits:
        st = self.settings
        return Limits(self._speed_xy or st.cruise_speed_mps, up or self._climb or st.climb_speed_mps,
                      down or self._descent or st.descent_speed_mps)

    def _fly_to(self, s, target, up: float | None = None):
        if s.on_ground and target[2] > -self.settings.alt_acceptance_m:
            return _IDLE                          # a point on the ground: rest there
        return self.cascade.position(s, target[0], target[1], target[2], self._limits(up=up))

    def _hold_here(self, s) -> None:
        """HOLD's point: where the velocity loop brakes to (x + v / k_v), or the ground point when landed."""
        k = self.cascade.k
        if s.on_ground:
            self._target = (s.x, s.y, 0.0)
        else:
            self._target = (s.x + s.x_dot / k.velocity_k_xy_per_s, s.y + s.y_dot / k.velocity_k_xy_per_s,
                            min(s.z + s.z_dot / k.velocity_k_z_per_s, 0.0))
        self._phase = ""

    def _takeoff_to(self, s, height_m: float) -> None:
        self._target = (s.x, s.y, min(-height_m, s.z if not s.on_ground else 0.0))
        self._phase = ""

    def _land_at(self, s, n: float, e: float) -> None:
        self._target = (n, e, s.z)
        self._phase = "approach" if math.hypot(n - s.x, e - s.y) > self.settings.acceptance_radius_m else "descend"
        self._landed_at = None

    def _switch(self, mode: Mode, reason: str) -> None:
        if mode != self.mode:
            self.mode = mode
            self._events.append(Event("mode", mode, reason))

    def _landing(self, s, t: float, on_touchdown):
        """Fly to the land point at the current height, descend, touch down, disarm later."""
        st = self.settings
        n, e, _ = self._target
        if s.on_ground:
            if self._landed_at is None:
                self._landed_at = t
                if on_touchdown is not None:
                    on_touchdown()
            if st.disarm_land_s >= 0 and t - self._landed_at >= st.disarm_land_s:
                self._landed_at = None
                self._events.append(Event("disarm", None, "landed"))
                self._target = (s.x, s.y, 0.0)
                self._switch(Mode.HOLD, "landed and disarmed")
            return _IDLE
        if self._phase == "approach":
            if math.hypot(n - s.x, e - s.y) <= st.acceptance_radius_m:
                self._phase = "descend"
            else:
                return self.cascade.position(s, n, e, self._target[2], self._limits())
        self._phase = "descend"
        height = -s.z
        v_down = (self._descent or st.descent_speed_mps) if height > st.land_slow_alt_m else st.land_speed_mps
        return self.cascade.position(s, n, e, None, self._limits(), (0.0, 0.0, v_down))

    def _enter_rtl(self, s) -> None:
        """RTL's first phase: climb where it is to RTL_RETURN_ALT (or stay higher)."""
        self._target = (s.x, s.y, min(s.z, -self.settings.rtl_return_alt_m))
        self._phase = "climb"

    def _rtl(self, s, t: float):
        st = self.settings
        hx, hy, _ = self.home
        if self._phase == "climb":
            if abs(s.z - self._target[2]) > st.alt_acceptance_m:
                return self._fly_to(s, self._target)
            self._phase = "return"
            self._target = (hx, hy, self._target[2])
        if self._phase == "return":
            if math.hypot(hx - s.x, hy - s.y) > st.acceptance_radius_m:
                return self._fly_to(s, self._target)
            self._land_at(s, hx, hy)
        return self._landing(s, t, on_touchdown=None)

    # -- mission ----------------------------------------------------------------------------------
    def _item_ned(self, item: MissionItem, s) -> tuple[float, float, float]:
        """The NED point of a mission item; lat = lon = 0: here; altitude relative to home or AMSL."""
        if item.x == 0.0 and item.y == 0.0:
            n, e = s.x, s.y
        else:
            n, e, _ = geodetic_to_ned(self.origin, item.x, item.y, self.origin[2])
        if item.frame in RELATIVE_ALT_FRAMES or item.frame not in (0, 5):
            d = -item.z                                  # relative to home (on the ground, z = 0), or terrain
        else:
            d = self.origin[2] - item.z                  # AMSL
        return (n, e, min(d, 0.0))

    def _start_item(self, s, t: float) -> None:
        """Begin the current mission item."""
        items = self.store.mission
        self._wait_until = None
        if not items:
            return
        item = items[self.store.current]
        self._item = item
        cmd = item.command
        if cmd in (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_TAKEOFF, NAV_LAND):
            self._target = self._item_ned(item, s)
        if cmd == NAV_TAKEOFF:
            self._target = (s.x, s.y, self._target[2]) if item.x == 0.0 and item.y == 0.0 else self._target
            self._phase = "takeoff"
        elif cmd == NAV_LAND:
            self._land_at(s, self._target[0], self._target[1])
        elif cmd == NAV_DELAY:
            self._target = (s.x, s.y, s.z)
            self._phase = ""
        else:
            self._phase = ""
        if s.on_ground and cmd in (NAV_WAYPOINT, NAV_LOITER_TIME):
            # started on the ground: a vertical takeoff first, as PX4 inserts one
            self._phase = "liftoff"
            self._liftoff_z = min(self._target[2], -self.settings.takeoff_alt_m)

    def _mission(self, s, t: float):
        items = self.store.mission
        if not items:
            self._hold_here(s)
            self._switch(Mode.HOLD, "mission cleared")
            return self._fly_to(s, self._target)
        item = items[self.store.current]
        if item is not self._item:
            self._start_item(s, t)
        st = self.settings
        cmd = item.command
        if self._phase == "liftoff":
            if s.z <= self._liftoff_z + st.alt_acceptance_m:
                self._phase = ""
            else:
                return self.cascade.position(s, s.x, s.y, self._liftoff_z,
                                             self._limits(up=st.takeoff_speed_mps))
        if cmd == DO_CHANGE_SPEED:
            speed_type = int(item.param1) if math.isfinite(item.param1) and item.param1 in (0, 1, 2, 3) else 1
            self.change_speed(speed_type, item.param2)
            return self._item_done(s, t)
        if cmd == NAV_RETURN_TO_LAUNCH:            # the mission ends in RTL (no MISSION_ITEM_REACHED, as PX4)
            self._speed_xy = None
            self._mission_done = True
            self._enter_rtl(s)
            self._switch(Mode.RTL, "mission: return to launch")
            return self._rtl(s, t)
        if cmd == NAV_LAND:
            return self._landing(s, t, on_touchdown=self._landed_item)
        target = self._target
        if cmd == NAV_DELAY:
            wait = item.param1 if math.isfinite(item.param1) else 0.0
            return self._hold_then_next(s, t, wait, target)
        radius = item.param2 if cmd == NAV_WAYPOINT and math.isfinite(item.param2) and item.param2 > 0 \
            else st.acceptance_radius_m
        up = st.takeoff_speed_mps if cmd == NAV_TAKEOFF else None
        near = (math.hypot(target[0] - s.x, target[1] - s.y) <= radius
                and abs(target[2] - s.z) <= st.alt_acceptance_m)
        if near and not any(it.command in _FLOWN_TO for it in items[self.store.current + 1:]):
            near = math.hypot(s.x_dot, s.y_dot) <= STOPPED_MPS     # the mission ends stopped there, as PX4's
        if near or self._wait_until is not None:
            wait = item.param1 if cmd in (NAV_WAYPOINT, NAV_LOITER_TIME) and math.isfinite(item.param1) else 0.0
            return self._hold_then_next(s, t, wait, target, up)
        return self.cascade.position(s, target[0], target[1], target[2], self._limits(up=up))

    def _hold_then_next(self, s, t: float, wait_s: float, target, up: float | None = None):
        if self._wait_until is None:
            self._wait_until = t + wait_s
        if t >= self._wait_until - 1e-9:
            return self._item_done(s, t)
        return self.cascade.position(s, target[0], target[1], target[2], self._limits(up=up))

    def _landed_item(self) -> None:
        self._events.append(Event("reached", self.store.current))
        self._mission_done = True

    def _item_done(self, s, t: float):
        """MISSION_ITEM_REACHED, then the next item, or the end of the mission: HOLD."""
        seq = self.store.current
        self._events.append(Event("reached", seq))
        self._wait_until = None
        if seq + 1 < len(self.store.mission):
            self.store.set_current(seq + 1)
            self._events.append(Event("current", seq + 1))
            self._start_item(s, t)
            return self._mission(s, t)
        self._phase = ""
        self._mission_done = True
        self._switch(Mode.HOLD, "mission complete")
        return self._fly_to(s, self._target)

    # -- offboard ---------------------------------------------------------------------------------
    def _offboard(self, s, t: float):
        if self._offboard_kind == "coefficients":
            return None
        st = self.settings
        if t - self._sp_t > st.offboard_loss_s:
            action = st.offboard_loss_action
            self._events.append(Event("warning", None, f"FAILSAFE: offboard setpoints lost for "
                                                       f"{st.offboard_loss_s:g} s, {action.upper()}"))
            if action == "land" and not s.on_ground:
                self._land_at(s, s.x, s.y)
                self._switch(Mode.LAND, "offboard lost")
            else:
                self._hold_here(s)
                self._switch(Mode.HOLD, "offboard lost")
            return self.command(s, t)
        if not s.armed:
            return None
        sp = self._sp
        if isinstance(sp, AttitudeTarget):
            c_T = 2.0 * sp.thrust - 1.0
            if sp.kind == "attitude":
                return self.cascade.attitude(s, sp.phi, sp.theta, c_T)
            return self.cascade.rates(s, sp.P, sp.Q, c_T)
        pos, vel, acc = sp.pos, sp.vel, sp.acc
        if sp.body:                                   # along the heading: turned into NED by yaw
            c, si = math.cos(s.psi), math.sin(s.psi)
            turn = lambda v: None if v is None else (c * v[0] - si * v[1], si * v[0] + c * v[1], v[2])  # noqa: E731
            vel, acc = turn(vel), turn(acc)
        if pos is not None and pos[2] > 0.0:
            pos = (pos[0], pos[1], 0.0)               # not below the ground
        p = self.p
        return self.cascade.track(s, pos, vel, acc, Limits(min(p.v_max_x_mps, p.v_max_y_mps),
                                                          st.climb_speed_mps, st.descent_speed_mps))

