"""The PD baseline pilot (agent/pilots/pd_pilot.py) flying the in-process vehicle (sitl/vehicle.py)."""
import math

import numpy as np
import pytest

from agent.pilots.pd_pilot import PDPilot, VehicleInfo
from agent.mdp.task import sample_start
from agent.mdp.tmin import t_min
from sitl.frames import Euler
from sitl.vehicle import PhysicsSettings, Vehicle, load_vehicle_params

PARAMS = load_vehicle_params()
INFO = VehicleInfo.from_params({
    "VEH_MASS": PARAMS.mass_kg, "VEH_G": PARAMS.g_mps2, "VEH_T_MIN": PARAMS.T_min_N, "VEH_T_MAX": PARAMS.T_max_N,
    "VEH_MX_MAX": PARAMS.Mx_max_Nm, "VEH_MY_MAX": PARAMS.My_max_Nm, "VEH_IXX": PARAMS.Ixx_kgm2,
    "VEH_IYY": PARAMS.Iyy_kgm2, "VEH_VX_MAX": PARAMS.v_max_x_mps, "VEH_VY_MAX": PARAMS.v_max_y_mps,
    "VEH_VZ_MAX": PARAMS.v_max_z_mps})
TARGET = (0.0, 0.0, -30.0)
DT = 0.02


def fly(start, yaw, seconds):
    """Fly the PD pilot from rest at ``start``; distances to the target after each control step."""
    veh = Vehicle(PARAMS, PhysicsSettings())
    veh.reset(tuple(start), yaw)
    pilot, dist = PDPilot(INFO), []
    for _ in range(round(seconds / DT)):
        s = veh.snapshot()
        veh.set_command(*pilot.act((s.x, s.y, s.z), (s.x_dot, s.y_dot, s.z_dot), Euler(phi=s.phi, theta=s.theta, psi=s.psi),
                                   (s.P, s.Q, s.R), TARGET))
        veh.step_control()
        s = veh.snapshot()
        assert not s.crashed
        dist.append(math.dist((s.x, s.y, s.z), TARGET))
    return np.array(dist), veh.snapshot()


def test_vehicle_info_from_mavlink_parameters():
    assert INFO.mass_kg == PARAMS.mass_kg and INFO.v_max_mps == (12.0, 12.0, 3.0)
    assert INFO.thrust_to_weight == pytest.approx(PARAMS.T_max_N / (PARAMS.mass_kg * PARAMS.g_mps2))
    with pytest.raises(KeyError, match="VEH_IXX"):
        VehicleInfo.from_params({"VEH_MASS": 1.5, "VEH_G": 9.81, "VEH_T_MIN": 1, "VEH_T_MAX": 28,
                                 "VEH_MX_MAX": 1, "VEH_MY_MAX": 1, "VEH_IYY": 0.03})


@pytest.mark.parametrize("psi", [0.0, math.pi / 2])
def test_first_command_signs(psi):
    pilot, rest = PDPilot(INFO), ((0.0, 0.0, 0.0), (0.0, 0.0, psi), (0.0, 0.0, 0.0))
    level = lambda target: pilot.act((0.0, 0.0, -30.0), rest[0], rest[1], rest[2], target)
    c_T, c_My, c_Mx = level((0.0, 0.0, -30.0))                      # at the target, at rest: hover
    assert c_T == pytest.approx(PARAMS.hover_c_T, abs=1e-9) and c_My == c_Mx == 0.0
    north, east = level((10.0, 0.0, -30.0)), level((0.0, 10.0, -30.0))
    if psi == 0.0:
        assert north[1] < 0 and north[2] == 0.0      # to +X: nose down (c_My < 0 pitches nose up -> -X)
        assert east[2] > 0 and abs(east[1]) < 1e-12  # to +Y: roll right (c_Mx > 0)
    else:                                            # facing east: north is to the left, east is ahead
        assert north[2] < 0 and abs(north[1]) < 1e-12
        assert east[1] < 0 and abs(east[2]) < 1e-12
    assert level((0.0, 0.0, -40.0))[0] > PARAMS.hover_c_T      # climb: more thrust
    assert level((0.0, 0.0, -20.0))[0] < PARAMS.hover_c_T      # descend: less


def test_pd_reaches_the_target_from_sphere_starts_fast_and_holds_it():
    rng = np.random.default_rng(5)
    k = PARAMS.T_max_N / (PARAMS.mass_kg * PARAMS.g_mps2)
    v_max = (PARAMS.v_max_x_mps, PARAMS.v_max_y_mps, PARAMS.v_max_z_mps)
    starts = [np.add(TARGET, d) for d in ((10.0, 0, 0), (0, 0, 10.0), (0, 0, -10.0))]
    starts += [sample_start(rng, TARGET, 10.0, mode) for mode in ("thesis", "uniform", "thesis", "uniform")]
    ratios = []
    for start in starts:
        dist, final = fly(start, rng.uniform(-math.pi, math.pi), seconds=9.0)
        arrived = int(np.argmax(dist <= 0.5))
        assert dist[arrived] <= 0.5
        T = (arrived + 1) * DT
        assert T < 6.0                                      # well under the 30 s limit
        ratios.append(T / t_min(start, TARGET, k, PARAMS.g_mps2, v_max))
        assert dist[arrived:].max() <= 0.5                  # no overshoot out of the terminal sphere
        assert dist[-1] < 0.05 and abs(final.phi) < 0.01 and abs(final.theta) < 0.01   # and it settles there
    assert 1.0 <= min(ratios) and max(ratios) < 2.5
