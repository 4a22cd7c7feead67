"""The recording's schemas (DESIGN §4): jsonschemas of our topics and of the Foxglove well-known types.

Plain data and small builder functions, importable alone (the recorder and a live viewer use the
same ones). Foxglove recognises its types by the schema *name* (``foxglove.<Type>``, encoding
``jsonschema``) with times as ``{"sec", "nsec"}``; the schemas here are written for the fields we
emit. :func:`dumps` is the JSON encoder of every JSON topic (orjson; non-finite floats -> null).
"""
from __future__ import annotations

from typing import Any

import orjson


def _num(description: str) -> dict:
    return {"type": "number", "description": description}


_TIME = {"type": "object", "title": "time", "description": "sim time anchored at the run's wall-clock start",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}


def _obj(title: str, description: str, **props: dict) -> dict:
    return {"title": title, "description": description, "type": "object", "properties": props,
            "required": list(props)}


_VEC3 = _obj("foxglove.Vector3", "vector [m]", x=_num("x"), y=_num("y"), z=_num("z"))
_QUAT = _obj("foxglove.Quaternion", "unit quaternion", x=_num("x"), y=_num("y"), z=_num("z"), w=_num("w"))
_POSE = _obj("foxglove.Pose", "position [m] and orientation", position=_VEC3, orientation=_QUAT)
_COLOR = _obj("foxglove.Color", "RGBA in [0, 1]", r=_num("red"), g=_num("green"), b=_num("blue"),
              a=_num("alpha"))
_STR = {"type": "string"}


def _array(item: dict, description: str) -> dict:
    return {"type": "array", "items": item, "description": description}


def _entity_schema() -> dict:
    sized = dict(pose=_POSE, size=_VEC3, color=_COLOR)
    return _obj(
        "foxglove.SceneEntity", "a visual element of the 3D scene",
        timestamp=_TIME, frame_id=_STR, id=_STR,
        lifetime={"type": "object", "title": "duration", "description": "0 = until replaced",
                  "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        frame_locked={"type": "boolean", "description": "follow frame_id as it moves"},
        metadata=_array(_obj("foxglove.KeyValuePair", "key/value", key=_STR, value=_STR), "metadata"),
        arrows=_array(_obj("foxglove.ArrowPrimitive", "arrow", pose=_POSE, shaft_length=_num("m"),
                           shaft_diameter=_num("m"), head_length=_num("m"), head_diameter=_num("m"),
                           color=_COLOR), "arrows"),
        cubes=_array(_obj("foxglove.CubePrimitive", "box", **sized), "boxes"),
        spheres=_array(_obj("foxglove.SpherePrimitive", "sphere, size = diameters", **sized), "spheres"),
        cylinders=_array(_obj("foxglove.CylinderPrimitive", "cylinder along z", **sized,
                              bottom_scale=_num("0-1"), top_scale=_num("0-1")), "cylinders"),
        lines=_array({"type": "object"}, "unused"),
        triangles=_array({"type": "object"}, "unused"),
        texts=_array(_obj("foxglove.TextPrimitive", "label", pose=_POSE, billboard={"type": "boolean"},
                          font_size=_num("px when scale_invariant"), scale_invariant={"type": "boolean"},
                          color=_COLOR, text=_STR), "labels"),
        models=_array({"type": "object"}, "unused"))


FOXGLOVE_SCHEMAS: dict[str, dict] = {
    "foxglove.FrameTransform": _obj(
        "foxglove.FrameTransform", "pose of base_link (FLU) in map (ENU)", timestamp=_TIME,
        parent_frame_id=_STR, child_frame_id=_STR, translation=_VEC3, rotation=_QUAT),
    "foxglove.PoseInFrame": _obj(
        "foxglove.PoseInFrame", "vehicle pose in map (ENU)", timestamp=_TIME, frame_id=_STR, pose=_POSE),
    "foxglove.PosesInFrame": _obj(
        "foxglove.PosesInFrame", "trail of the current flight in map (ENU)", timestamp=_TIME,
        frame_id=_STR, poses=_array(_POSE, "trail points, oldest first, mm resolution, identity orientation")),
    "foxglove.SceneUpdate": _obj(
        "foxglove.SceneUpdate", "target and drone markers",
        deletions=_array({"type": "object"}, "unused"), entities=_array(_entity_schema(), "entities")),
    "foxglove.LocationFix": _obj(
        "foxglove.LocationFix", "vehicle position (WGS-84) from the geodetic origin", timestamp=_TIME,
        frame_id=_STR, latitude=_num("[deg]"), longitude=_num("[deg]"), altitude=_num("[m] AMSL"),
        position_covariance=_array({"type": "number"}, "[m^2] ENU, row-major, 9 values"),
        position_covariance_type={"type": "integer", "description": "0 UNKNOWN (exact sim truth)"}),
    "foxglove.Log": _obj(
        "foxglove.Log", "events: STATUSTEXT, arming, failsafe, errors", timestamp=_TIME,
        level={"type": "integer", "description": "1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL"},
        message=_STR, name=_STR, file=_STR, line={"type": "integer", "minimum": 0}),
}

# The flat state fields of VehicleState.to_dict() (sitl.vehicle), with units for the Plot panel.
STATE_FIELDS: dict[str, str] = {
    "t_s": "sim time [s]",
    "x": "position north, NED [m]", "y": "position east, NED [m]",
    "z": "position down, NED [m] (z < 0 above the ground)",
    "u": "velocity along body x (forward), FRD [m/s]", "v": "velocity along body y (right), FRD [m/s]",
    "w": "velocity along body z (down), FRD [m/s]",
    "x_dot": "velocity north [m/s] (eq 3.25)", "y_dot": "velocity east [m/s]", "z_dot": "velocity down [m/s]",
    "theta": "pitch θ [rad]", "phi": "roll φ [rad]", "psi": "yaw ψ [rad]",
    "P": "roll rate, body x [rad/s]", "Q": "pitch rate, body y [rad/s]", "R": "yaw rate, body z [rad/s]",
    "omega1": "rotor R1 (front) speed [rad/s]", "omega2": "rotor R2 (right) speed [rad/s]",
    "omega3": "rotor R3 (rear) speed [rad/s]", "omega4": "rotor R4 (left) speed [rad/s]",
    "c_T": "applied thrust coefficient [-1, 1] (eq 3.34)", "c_My": "applied pitching-moment coefficient [-1, 1]",
    "c_Mx": "applied rolling-moment coefficient [-1, 1]",
    "T_N": "total thrust T [N] (eq 3.37)", "M_x_Nm": "rolling moment M_x [N·m]",
    "M_y_Nm": "pitching moment M_y [N·m]", "M_z_Nm": "yawing moment M_z [N·m]",
    # added by the recorder
    "distance_to_target_m": "distance to the current target [m] (null without a target)",
}
STATE_FLAGS: dict[str, str] = {"armed": "motors armed", "on_ground": "resting on the ground",
                               "crashed": "touched the ground too fast", "saturated": "a rotor at its limit"}

STATE_SCHEMA = {
    "title": "quadsitl.VehicleState",
    "description": "full vehicle state every control step; SI units, NED/FRD frames; null = not finite",
    "type": "object",
    "properties": {**{k: {"type": ["number", "null"], "description": d} for k, d in STATE_FIELDS.items()},
                   **{k: {"type": ["integer", "boolean"], "description": d + " (1/0)"} for k, d in STATE_FLAGS.items()},
                   "flight": {"type": "integer", "description": "current flight number (0 before the first)"}},
}

FLIGHT_SCHEMA = {
    "title": "quadsitl.FlightEvent",
    "description": "flight boundaries and outcome; positions NED [m], angles [rad], times sim [s]",
    "type": "object",
    "properties": {
        "event": {"type": "string", "enum": ["start", "target", "end", "mode", "split"]},
        "flight": {"type": "integer"}, "t_s": _num("sim time [s]"),
        "start_ned": _array({"type": "number"}, "start position N, E, D [m]"),
        "yaw_rad": _num("start yaw ψ [rad]"),
        "velocity_ned": _array({"type": "number"}, "start velocity N, E, D [m/s] (reset in motion)"),
        "roll_rad": _num("start roll φ [rad]"), "pitch_rad": _num("start pitch θ [rad]"),
        "rates_frd": _array({"type": "number"}, "start body rates P, Q, R [rad/s], FRD"),
        "target_ned": _array({"type": "number"}, "target position N, E, D [m]"),
        "reason": {"type": "string", "description": "why the flight ended, or why the mode changed"},
        "mode": {"type": "string", "description": "the new flight mode, PX4's name (mode events, --identity px4)"},
        "duration_s": _num("sim time since the start [s]"),
        "final_distance_m": _num("distance to the target at the end [m]"),
        "min_distance_m": _num("closest approach to the target [m]"),
        "reached": {"type": "boolean", "description": "target reached"},
    },
    "required": ["event", "flight", "t_s"],
}

LOG_LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


def dumps(obj: Any) -> bytes:
    return orjson.dumps(obj, default=_json_default, option=orjson.OPT_SERIALIZE_NUMPY)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (tuple, set, frozenset)):
        return list(obj)
    try:
        return float(obj)
    except (TypeError, ValueError):
        return str(obj)


