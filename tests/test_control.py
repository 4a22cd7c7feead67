"""The onboard cascade (sitl/control.py), each loop on its own against the real dynamics: a
sitl.vehicle.Vehicle stepped in process, one control period per command. Step responses within the
stated overshoot and settling time (2 % band), the derivation's exact first-order rate step, no
NaN under saturation, bad setpoints rejected."""
from __future__ import annotations

import math

import pytest

from sitl.config import ConfigError
from sitl.control import Cascade, Limits, load_control_gains
from sitl.vehicle import PhysicsSettings, Vehicle, load_vehicle_params

P = load_vehicle_params()
G = load_control_gains()
PH = PhysicsSettings()
DT = PH.control_period_ms / 1000
LIMITS = Limits(5.0, 3.0, 1.5)


def fly(law, seconds: float, start=(0.0, 0.0, -20.0), yaw: float = 0.0):
    """States after each control period of ``law(cascade, state)``, from a level hover at ``start``."""
    v = Vehicle(P, PH)
    v.reset(start, yaw)
    c = Cascade(P, G, DT)
    out = []
    for _ in range(int(round(seconds / DT))):
        cmd = law(c, v.snapshot())
        assert all(math.isfinite(x) and -1.0 <= x <= 1.0 for x in cmd), cmd
        v.set_command(*cmd)
        v.step_control()
        out.append(v.snapshot())
    return out


def step_metrics(states, get, target: float, start: float):
    """(overshoot in % of the step, 2 % settling time s, final value)."""
    ys = [get(s) for s in states]
    amp = target - start
    peak = max(ys) if amp > 0 else min(ys)
    overshoot = max(0.0, (peak - target) / amp * 100.0)
    settle = 0.0
    for s, y in zip(states, ys):
        if abs(y - target) > 0.02 * abs(amp):
            settle = s.t_s - states[0].t_s + DT
    return overshoot, settle, ys[-1]


# (name, law, measured quantity, start, target, seconds, max overshoot %, max settling s)
STEPS = [
    ("rate P", lambda c, s: c.rates(s, 1.0, 0.0, 0.0), lambda s: s.P, 0.0, 1.0, 0.5, 1.0, 0.15),
    ("rate Q", lambda c, s: c.rates(s, 0.0, 1.0, 0.0), lambda s: s.Q, 0.0, 1.0, 0.5, 1.0, 0.15),
    ("attitude theta", lambda c, s: c.attitude(s, 0.0, 0.3, 0.0), lambda s: s.theta, 0.0, 0.3, 1.5, 2.0, 0.6),
    ("attitude phi", lambda c, s: c.attitude(s, 0.3, 0.0, 0.0), lambda s: s.phi, 0.0, 0.3, 1.5, 2.0, 0.6),
    ("velocity north", lambda c, s: c.velocity(s, 2.0, 0.0, 0.0), lambda s: s.x_dot, 0.0, 2.0, 5.0, 2.0, 1.5),
    ("velocity up", lambda c, s: c.velocity(s, 0.0, 0.0, -1.0), lambda s: s.z_dot, 0.0, -1.0, 3.0, 2.0, 1.2),
    ("position north 2 m", lambda c, s: c.position(s, 2.0, 0.0, -20.0, LIMITS), lambda s: s.x, 0.0, 2.0, 8.0, 6.0,
     4.0),
    ("position north 10 m", lambda c, s: c.position(s, 10.0, 0.0, -20.0, LIMITS), lambda s: s.x, 0.0, 10.0, 10.0,
     4.0, 5.0),
    ("position up 5 m", lambda c, s: c.position(s, 0.0, 0.0, -25.0, LIMITS), lambda s: s.z, -20.0, -25.0, 8.0, 1.0,
     4.0),
]


@pytest.mark.parametrize("name, law, get, start, target, seconds, max_os, max_settle", STEPS,
                         ids=[s[0] for s in STEPS])
def test_step_response_within_overshoot_and_settling(name, law, get, start, target, seconds, max_os, max_settle):
    states = fly(law, seconds)
    overshoot, settle, final = step_metrics(states, get, target, start)
    assert overshoot <= max_os and settle <= max_settle, (name, overshoot, settle)
    assert final == pytest.approx(target, abs=0.002 * abs(target - start))      # no steady-state error


def test_rate_step_is_the_derived_first_order_step():
    # one period of the held moment: P_1 - P_sp = (1 - k dt)(P_0 - P_sp), exactly (R = 0, no saturation)
    s1 = fly(lambda c, s: c.rates(s, 1.0, 0.0, 0.0), DT)[0]
    assert (s1.P - 1.0) / (0.0 - 1.0) == pytest.approx(1.0 - G.rate_k_per_s * DT, abs=1e-9)


def test_horizontal_steps_hold_the_altitude_and_work_at_any_heading():
    for yaw in (0.0, 1.0, -2.5):
        states = fly(lambda c, s: c.position(s, 0.0, 10.0, -20.0, LIMITS), 10.0, yaw=yaw)
        overshoot, settle, final = step_metrics(states, lambda s: s.y, 10.0, 0.0)
        assert overshoot <= 4.0 and settle <= 5.0, (yaw, overshoot, settle)
        assert max(abs(s.z + 20.0) for s in states) < 0.05                     # altitude held
        assert max(abs(s.x) for s in states) < 0.05                            # straight east
        assert max(math.hypot(s.x_dot, s.y_dot) for s in states) <= LIMITS.xy_mps + 0.05


@pytest.mark.parametrize("law, tilt_bounded", [
    (lambda c, s: c.position(s, 1e9, -1e9, -1e9, LIMITS), True),
    (lambda c, s: c.position(s, -1e9, 1e9, 1e9, LIMITS), True),
    (lambda c, s: c.velocity(s, 1e6, -1e6, 1e6), True),
    (lambda c, s: c.acceleration(s, 1e6, 1e6, -1e6), True),
    (lambda c, s: c.acceleration(s, -1e6, 0.0, 1e6), True),
    (lambda c, s: c.attitude(s, 10.0, -10.0, 1.0), True),
    (lambda c, s: c.rates(s, 1e6, -1e6, -1.0), False),
], ids=["position far", "position far down", "velocity huge", "acceleration up", "acceleration down",
        "attitude huge", "rates huge"])
def test_saturation_never_gives_nan_and_respects_the_limits(law, tilt_bounded):
    states = fly(law, 3.0, start=(0.0, 0.0, -500.0))      # fly() checks every command: finite, in [-1, 1]
    for s in states:
        assert all(math.isfinite(x) for x in (s.x, s.y, s.z, s.theta, s.phi, s.P, s.Q))
    if tilt_bounded:                                       # the rate loop alone has no attitude to bound
        tilt = max(math.acos(min(1.0, math.cos(s.theta) * math.cos(s.phi))) for s in states)
        assert tilt <= math.radians(G.tilt_max_deg + 2.0)       # the roll-pitch coupling of eq 3.28 overshoots ~1 deg
        assert max(max(abs(s.P), abs(s.Q)) for s in states) <= G.rate_max_rad_s + 1e-9


@pytest.mark.parametrize("call", [
    lambda c, s: c.position(s, math.nan, 0.0, -5.0, LIMITS),
    lambda c, s: c.position(s, 0.0, math.inf, -5.0, LIMITS),
    lambda c, s: c.velocity(s, 0.0, 0.0, math.nan),
    lambda c, s: c.acceleration(s, math.nan, 0.0, 0.0),
    lambda c, s: c.attitude(s, 0.0, math.nan, 0.0),
    lambda c, s: c.rates(s, math.inf, 0.0, 0.0),
    lambda c, s: c.rates(s, 0.0, 0.0, math.nan),
    lambda c, s: c.track(s, None, None, None, LIMITS),
])
def test_non_finite_setpoints_are_rejected(call):
    v = Vehicle(P, PH)
    v.reset((0.0, 0.0, -10.0), 0.0)
    with pytest.raises(ValueError):
        call(Cascade(P, G, DT), v.snapshot())


def test_gains_are_validated_naming_the_key():
    with pytest.raises(ConfigError, match="control.rate_k_per_s"):
        load_control_gains({"control": {"rate_k_per_s": -1.0}})
    with pytest.raises(ConfigError, match="control.attitude_k_per_s"):
        load_control_gains({"control": {"attitude_k_per_s": 10.0}})        # > rate_k / 4: underdamped
    with pytest.raises(ConfigError, match="control.bogus"):
        load_control_gains({"control": {"bogus": 1.0}})
