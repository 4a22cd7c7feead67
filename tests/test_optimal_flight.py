"""agent/mdp/optimal_flight.py's torch copy of the dynamics flies what sitl.vehicle.Vehicle flies.

bench/optimal_flight.py replays every flight it finds on the vehicle's own code, so a drift would only make it
report fewer flights; this checks the copy itself, against the vehicle, on commands that tilt,
saturate rotors (which yaws the vehicle, 3.40), and hit the speed limits.
"""
from __future__ import annotations

import numpy as np
import torch

from agent.mdp import optimal_flight
from sitl.settings import load_sim_settings
from sitl.vehicle import Vehicle, load_vehicle_params


def _vehicle_positions(params, sim, start, c, repeat, periods):
    v = Vehicle(params, sim)
    v.reset(tuple(start))
    out, speeds = [], []
    for n in range(periods):
        if n % repeat == 0:
            v.set_command(*(float(x) for x in c[n // repeat]))
        v.step_control()
        s = v.snapshot()
        out.append((s.x, s.y, s.z))
        speeds.append((s.x_dot, s.y_dot, s.z_dot))
    return np.array(out), np.array(speeds)


def test_the_torch_dynamics_fly_the_vehicles_flights():
    assert torch.get_default_dtype() == torch.float32     # importing the module changed nothing global
    params, sim = load_vehicle_params(), load_sim_settings()
    rng = np.random.default_rng(3)
    repeat, periods = 2, 120
    starts = np.array([[0.0, 0.0, -30.0], [5.0, -3.0, -25.0]])
    c = np.empty((2, periods // repeat, 3))
    c[:, :, 0] = rng.uniform(0.6, 1.0, size=(2, periods // repeat))      # strong thrust: rotors clamp
    c[:, :, 1:] = rng.uniform(-0.3, 0.3, size=(2, periods // repeat, 2))
    c[1, :10, 1] = -1.0                                                   # pitch hard: a fast dash
    got = optimal_flight.positions(params, torch.as_tensor(starts), torch.as_tensor(c), repeat,
                                   sim.physics.control_period_ms / 1000.0, periods).numpy()
    limited = False
    for b in range(2):
        want, speeds = _vehicle_positions(params, sim, starts[b], c[b], repeat, periods)
        np.testing.assert_allclose(got[:, b], want, rtol=0, atol=1e-9)
        limited |= bool(np.any(np.isclose(np.abs(speeds), [params.v_max_x_mps, params.v_max_y_mps,
                                                           params.v_max_z_mps])))
    assert limited          # a speed limit was reached, so the clamp was compared as well


def test_coefficients_stay_in_the_tasks_range():
    raw = torch.tensor([[[50.0, -50.0, 3.0]]])
    c = optimal_flight.coefficients(raw, 0.5)
    assert c[0, 0, 0] <= 1.0 and c[0, 0, 1] >= -0.5 and 0 < c[0, 0, 2] <= 0.5


def test_parameters_are_the_inverse_of_coefficients():
    """bench/optimal_flight.py starts the search from the PD pilot's decisions turned into parameters."""
    c = np.array([[0.3, -0.2, 0.45], [-0.9, 0.495, 0.0]])
    back = optimal_flight.coefficients(optimal_flight.parameters(c, 0.5), 0.5).numpy()
    np.testing.assert_allclose(back, c, rtol=0, atol=1e-12)
