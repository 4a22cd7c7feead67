"""Batched physics (DESIGN §3 "Many vehicles in one process"): N vehicles mixed, stepped and framed
together on arrays end bit for bit (and byte for byte on the wire) where each one's own step takes
it, whatever the others do.

Random starts in motion, random commands, and the branches of the step: speed limits, resting on
the ground, lift-off, soft touchdown and crash.
"""
from __future__ import annotations

import math
import random

import numpy as np
import pytest

from sitl import dynamics, wire
from sitl import vehicle as vehicle_module
from sitl.settings import load_sim_settings
from sitl.vehicle import (PhysicsSettings, Vehicle, load_vehicle_params, set_command_batch, state_columns,
                          step_control_batch)

PARAMS = load_vehicle_params()


def _random_flight(rng: random.Random, v: Vehicle) -> None:
    """A reset somewhere (some on the ground), most in motion, some at the speed limits."""
    p = PARAMS
    kind = rng.random()
    if kind < 0.15:                                  # on the ground at rest
        v.reset((rng.uniform(-5, 5), rng.uniform(-5, 5), 0.0), rng.uniform(-3, 3))
        return
    z = -rng.uniform(0.05, 0.6) if kind < 0.35 else -rng.uniform(1, 15)   # some near the ground
    v.reset((rng.uniform(-10, 10), rng.uniform(-10, 10), z), rng.uniform(-3, 3))
    if rng.random() < 0.8:
        edge = rng.random() < 0.3                    # at a speed limit: the clamp's branch
        vel = tuple((lim if edge and rng.random() < 0.5 else rng.uniform(-lim, lim)) * rng.choice((-1, 1))
                    for lim in (p.v_max_x_mps, p.v_max_y_mps, p.v_max_z_mps))
        if kind < 0.35:
            vel = (vel[0], vel[1], abs(vel[2]))       # heading down into the ground: touchdowns and crashes
        v.set_motion(vel, rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-4, 4), rng.uniform(-4, 4))


def _command(rng: random.Random) -> tuple[float, float, float]:
    pick = rng.random()
    if pick < 0.1:
        return (1.0, rng.choice((-1.0, 1.0)), rng.choice((-1.0, 1.0)))      # saturating corners
    return (rng.uniform(-1, 1), rng.uniform(-1, 1) * 0.5, rng.uniform(-1, 1) * 0.5)


@pytest.mark.parametrize("substeps", [1, 4])
def test_batched_vehicles_step_bit_for_bit_as_each_alone(substeps):
    physics = PhysicsSettings(physics_substeps=substeps)
    rng = random.Random(1234 + substeps)
    n = 48
    batch = [Vehicle(PARAMS, physics) for _ in range(n)]
    alone = [Vehicle(PARAMS, physics) for _ in range(n)]
    enc_batch = [wire.Encoder(k + 1) for k in range(n)]
    enc_alone = [wire.Encoder(k + 1) for k in range(n)]
    seen = {"ground": 0, "crash": 0, "limited": 0, "flying": 0, "stepped_states": 0, "stepped_limited": 0}
    for episode in range(3):
        for a, b in zip(batch, alone):
            state = rng.getstate()
            _random_flight(rng, a)
            rng.setstate(state)
            _random_flight(rng, b)
        for _ in range(60):
            cmds = [_command(rng) for _ in range(n)]
            every = rng.random() < 0.3                               # some rounds all of them (the usual lockstep)
            subset = [i for i in range(n) if every or rng.random() < 0.7]   # else not every vehicle steps
            armed = [i for i in subset if batch[i].armed]
            # the mixer on arrays; in half the rounds (at random) its wrenches handed to the step, as the endpoint does
            wrench = set_command_batch([batch[i] for i in armed], [cmds[i] for i in armed])
            for i in armed:
                alone[i].set_command(*cmds[i])
            S = step_control_batch([batch[i] for i in armed], min_batch=2,      # arrays at any size
                                   wrench=wrench if rng.random() < 0.5 else None)
            for i in subset:
                if alone[i].armed:
                    alone[i].step_control()
            if S is not None:                                # the step's own states, as the endpoint frames them
                assert all(np.array_equal(a, b) for a, b in zip(state_columns([batch[i] for i in armed], S).values(),
                                                                state_columns([batch[i] for i in armed]).values()))
                seen["stepped_states"] += 1
                x_dot, y_dot, z_dot = S.ned                  # the speed limit's own NED velocities, some at a limit
                seen["stepped_limited"] += bool(np.any(np.isclose(np.abs(z_dot), PARAMS.v_max_z_mps, rtol=0, atol=1e-9)
                                                      | np.isclose(np.abs(x_dot), PARAMS.v_max_x_mps, rtol=0, atol=1e-9)
                                                      | np.isclose(np.abs(y_dot), PARAMS.v_max_y_mps, rtol=0, atol=1e-9)))
            # the lockstep replies of all n framed together: each vehicle's bytes as its own encoder's
            many = wire.Encoder.state_frames_many(enc_batch, state_columns(batch))
            for k, (a, b) in enumerate(zip(batch, alone)):
                assert many[k] == b"".join(enc_alone[k].state_frames(b.sim_time_us, b.snapshot()))
            for a, b in zip(batch, alone):
                assert a.snapshot() == b.snapshot()
                assert a._s == b._s or list(a._s) == list(b._s)
                s = a.snapshot()
                seen["ground"] += s.on_ground
                seen["crash"] += s.crashed
                seen["flying"] += not s.on_ground
                limits = (PARAMS.v_max_x_mps, PARAMS.v_max_y_mps, PARAMS.v_max_z_mps)
                seen["limited"] += any(abs(abs(c) - lim) < 1e-9 for c, lim in zip((s.x_dot, s.y_dot, s.z_dot), limits))
    assert all(seen.values()), seen          # every branch of the step was exercised


def test_a_fleet_in_the_air_steps_from_its_own_arrays_bit_for_bit():
    """The endpoint's path: every vehicle flying, round after round, the mixer's wrenches handed to the
    step and the step's states to the framing (the arrays of one round start the next)."""
    rng = random.Random(77)
    n = 40
    batch = [Vehicle(PARAMS, PhysicsSettings()) for _ in range(n)]
    alone = [Vehicle(PARAMS, PhysicsSettings()) for _ in range(n)]
    for a, b in zip(batch, alone):
        start = (rng.uniform(-10, 10), rng.uniform(-10, 10), -rng.uniform(20, 40))
        a.reset(start)
        b.reset(start)
    enc_batch = [wire.Encoder(k + 1) for k in range(n)]
    enc_alone = [wire.Encoder(k + 1) for k in range(n)]
    for _ in range(50):
        cmds = [(rng.uniform(0.0, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2)) for _ in range(n)]
        S = step_control_batch(batch, wrench=set_command_batch(batch, cmds))
        assert S is not None                             # all of them integrated together, none landed
        for b, c in zip(alone, cmds):
            b.set_command(*c)
            b.step_control()
        many = wire.Encoder.state_frames_many(enc_batch, state_columns(batch, S))
        for k, (a, b) in enumerate(zip(batch, alone)):
            assert a.snapshot() == b.snapshot()
            assert many[k] == b"".join(enc_alone[k].state_frames(b.sim_time_us, b.snapshot()))
        assert vehicle_module._LAST_ROWS[1] is S.S       # the next round starts from these arrays


def test_array_trig_gives_the_bits_of_math():
    sin, cos = dynamics.array_trig()
    import numpy as np
    x = np.random.default_rng(0).uniform(-10, 10, 10000)
    assert np.array_equal(sin(x), [math.sin(a) for a in x])
    assert np.array_equal(cos(x), [math.cos(a) for a in x])


def test_one_derivative_serves_floats_and_arrays():
    """make_state_derivative on arrays of N gives, lane for lane, what it gives on floats."""
    import numpy as np
    rng = np.random.default_rng(3)
    n = 16
    S = rng.uniform(-2, 2, (12, n))
    W = rng.uniform(0, 20, (4, n))
    fa = dynamics.make_state_derivative(PARAMS, *W)(S)
    for j in range(n):
        ff = dynamics.make_state_derivative(PARAMS, *(float(w) for w in W[:, j]))(list(S[:, j]))
        assert [float(r[j]) for r in fa] == ff


def test_bdf5_vehicles_step_one_by_one_with_the_same_result():
    sim = load_sim_settings({"sim": {"physics": {"integrator": "bdf5", "physics_substeps": 5}}})
    a, b = Vehicle(PARAMS, sim.physics), Vehicle(PARAMS, sim.physics)
    c, d = Vehicle(PARAMS, sim.physics), Vehicle(PARAMS, sim.physics)
    for v in (a, b, c, d):
        v.reset((0.0, 0.0, -10.0))
    for k in range(20):
        for v in (a, b, c, d):
            v.set_command(0.3, 0.1 * math.sin(k), -0.05)
        step_control_batch([a, b], min_batch=2)
        c.step_control()
        d.step_control()
    assert a.snapshot() == c.snapshot() and b.snapshot() == d.snapshot()


def test_flights_of_many_vehicles_track_the_same_distances_as_one_by_one():
    import numpy as np
    from sitl.flights import Flights, sample_many
    rng = np.random.default_rng(5)
    n = 33
    many = [Flights((float(t), 0.0, -30.0)) for t in rng.uniform(-5, 5, n)]
    one = [Flights(f.target_ned) for f in many]
    for k, (a, b) in enumerate(zip(many, one)):
        if k % 4:                                        # some flights not started: they track nothing
            a.start(0.0, 0.0, -20.0)
            b.start(0.0, 0.0, -20.0)
    for _ in range(20):
        x, y, z = rng.uniform(-12, 12, (3, n))
        z = z - 30.0
        sample_many(many, x, y, z)
        for b, xk, yk, zk in zip(one, x.tolist(), y.tolist(), z.tolist()):
            if b.active:
                b.sample(xk, yk, zk)
    assert [(f.active, f.last_distance_m, f.min_distance_m) for f in many] == \
           [(f.active, f.last_distance_m, f.min_distance_m) for f in one]
