"""The onboard controller flying a mission in process: the comparison ``agent-fly --mission`` prints
beside the learned pilot's legs (docs/autopilot.md "The learned pilot flies a mission").

    python -m sitl.onboard < spec.json        # one JSON object in, one out

A :class:`sitl.vehicle.Vehicle` and a :class:`sitl.modes.Autopilot` in MISSION mode stepped
together as the node steps them in real time (each control period the mode's command, then the
period's physics steps: VehicleNode.step_real_time), but as fast as the CPU goes and with no
socket in between. Why in process and not a real-time ``sitl-run``: the modes fly in real time
only, where the time of a MISSION_ITEM_REACHED is known to a client only as closely as the
telemetry streams sample it, and where when the mode switch lands after the reset depends on the
wall clock; in process every reach is the sim time of the control period it happened in, and
the same spec gives the same flight to the bit. What is the same as the vehicle's: the code of
the modes, the cascade, the dynamics, the configuration (``config``: a sitl-run --config file,
or the shipped one) and the PX4 parameters given (read from the vehicle over the link).

The vehicle is reset at ``start_ned`` at rest and level (as MAV_CMD_USER_1 places it: armed, in
the air), the mission is the waypoints given (MAV_CMD_NAV_WAYPOINT items, global frame with
altitude relative to home, each item's hold time and acceptance radius), MISSION starts at once.

Spec: ``{"start_ned": [n, e, d], "waypoints": [{"ned": [n, e, d], "hold_s": 0, "radius_m": null}, ...],
"config": FILE or null, "params": {"MPC_XY_CRUISE": 5.0, ...}, "time_limit_s": 120,
"within_m": 0.5}``. Out: ``{"legs": [{"seq", "t_s" (sim time of its MISSION_ITEM_REACHED since
the start), "start_ned" (where the leg began: the start, or where the last reach was), "closest_m" (its closest approach to the waypoint while it was the current item),
"within_s" (first time within ``within_m`` of it, or null)}, ...], "end": "complete" | "crash" |
"timeout", "t_s", "vehicle": {VEH_* and SIM_CTRL_MS, as the vehicle's parameter table gives
them}, "autopilot": {the PX4 parameters flown}}``; ``{"error": why}`` for a bad spec.
"""
from __future__ import annotations

import json
import math
import sys

from sitl import config
from sitl.config import ConfigError
from sitl.control import load_control_gains
from sitl.frames import ned_to_geodetic
from sitl.mission import NAV_WAYPOINT, ItemLimits, MissionStore, check_item
from sitl.modes import Autopilot
from sitl.params import VEHICLE_PARAMS, Parameters
from sitl.px4 import PX4_PARAMS, Mode, load_autopilot_settings, param_value, set_param
from sitl.settings import LiveSettings, load_sim_settings
from sitl.vehicle import Vehicle, load_vehicle_params
from sitl.wire import MissionItem, MissionResult, mavlink2

_FRAME = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def waypoint_items(waypoints, origin) -> list[MissionItem]:
    """The waypoints (``ned``, ``hold_s``, ``radius_m``) as the vehicle stores them: NAV_WAYPOINT
    items in a global frame, altitude relative to home (the ground at z = 0)."""
    items = []
    for seq, w in enumerate(waypoints):
        n, e, d = (float(c) for c in w["ned"])
        lat, lon, _ = ned_to_geodetic(origin, n, e, d)
        radius = w.get("radius_m")
        items.append(MissionItem(seq, _FRAME, NAV_WAYPOINT, int(seq == 0), 1, float(w.get("hold_s") or 0.0),
                                 math.nan if radius is None else float(radius), 0.0, math.nan, lat, lon, -d, 0))
    return items


def fly(spec: dict) -> dict:
    """Fly ``spec`` (module docstring); ConfigError for a bad one."""
    user = config.read_yaml(spec["config"]) if spec.get("config") else None
    params, sim = load_vehicle_params(user), load_sim_settings(user)
    gains, settings = load_control_gains(user), load_autopilot_settings(user)
    for name, field in PX4_PARAMS:
        if name in (spec.get("params") or {}):
            why = set_param(settings, name, field, float(spec["params"][name]))
            if why is not None:
                raise ConfigError(f"params.{name}: {why}")
    store = MissionStore(ItemLimits(sim.origin, sim.reset_range_m, min(params.v_max_x_mps, params.v_max_y_mps)))
    items = waypoint_items(spec["waypoints"], sim.origin)
    for it in items:
        if (result := check_item(it, store.limits)) != MissionResult.ACCEPTED:
            raise ConfigError(f"waypoint {it.seq} {spec['waypoints'][it.seq]['ned']}: refused ({result.name})")
    store.lists[0] = items
    dt = sim.physics.control_period_us / 1e6
    v = Vehicle(params, sim.physics)
    ap = Autopilot(params, gains, settings, dt, sim.origin, store, sim.reset_range_m)
    v.reset(tuple(float(c) for c in spec["start_ned"]), 0.0)
    t0 = v.sim_time_us / 1e6
    ap.on_reset(v.snapshot(), t0)                   # as the node's reset: OFFBOARD under the coefficients ...
    why = ap.set_mode(Mode.MISSION, v.snapshot(), t0, "onboard comparison")   # ... then MISSION at once
    if why is not None:
        raise ConfigError(f"MISSION refused: {why}")
    within_m = float(spec.get("within_m", 0.5))
    points = [tuple(float(c) for c in w["ned"]) for w in spec["waypoints"]]
    legs, closest, within, end = [], math.inf, None, "timeout"
    leg_start = tuple(float(c) for c in spec["start_ned"])
    for _ in range(int(math.ceil(float(spec.get("time_limit_s", 120.0)) / dt))):
        s = v.snapshot()
        cmd = ap.command(s, v.sim_time_us / 1e6)
        if cmd is not None and v.armed:
            v.set_command(*cmd)
        v.step_control()
        s, t = v.snapshot(), v.sim_time_us / 1e6 - t0
        seq = len(legs)
        if seq < len(points):
            d = math.dist((s.x, s.y, s.z), points[seq])
            closest = min(closest, d)
            if within is None and d <= within_m:
                within = t
        for ev in ap.events():
            if ev.kind == "reached" and ev.value == len(legs):
                legs.append({"seq": ev.value, "t_s": round(t, 6), "start_ned": list(leg_start),
                             "closest_m": round(closest, 4), "within_s": None if within is None else round(within, 6)})
                closest, within, leg_start = math.inf, None, (s.x, s.y, s.z)
        if s.crashed:
            end = "crash"
            break
        if len(legs) == len(points):
            end = "complete"
            break
    table = Parameters(params, sim, LiveSettings.from_settings(sim), settings)
    vehicle = {name: table.at(table.index(name))[1] for name, _ in VEHICLE_PARAMS + (("SIM_CTRL_MS", None),)}
    return {"legs": legs, "end": end, "t_s": round(v.sim_time_us / 1e6 - t0, 6), "vehicle": vehicle,
            "autopilot": {name: param_value(settings, field) for name, field in PX4_PARAMS}}


def main() -> int:
    try:
        spec = json.loads(sys.stdin.read())
        out = fly(spec)
    except (ConfigError, KeyError, TypeError, ValueError) as e:
        print(json.dumps({"error": f"{type(e).__name__}: {e}" if not isinstance(e, ConfigError) else str(e)}))
        return 2
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
