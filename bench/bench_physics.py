"""In-process physics speed and accuracy: RK4 vs the thesis BDF5, side by side (not a test).

    python bench/bench_physics.py [--seconds 20]

For each integrator it flies the same 20 s (default) manoeuvre from the shipped Iris
parameters and sim defaults: a new random command (c_T, c_My, c_Mx in ±0.1 around hover)
every control period, the pattern of a lockstep pilot. It prints physics steps per second of
wall clock on one core (the whole Vehicle.step_physics path: integrator, speed limits, ground
check; mixer once per command) and the position error after the first 2 s against RK4 at 20x
finer steps (later the tumbling flight is chaotic, so errors there measure chaos, not the
integrator).
"""
from __future__ import annotations

import argparse
import math
import random
import time

from sitl.vehicle import PhysicsSettings, Vehicle, load_vehicle_params

CASES = [("rk4", "rk4"), ("bdf5", "rk4"), ("bdf5", "bdf")]
ACCURACY_S = 2.0     # s, horizon of the accuracy comparison


def fly(params, physics: PhysicsSettings, seconds: float) -> tuple[tuple[float, float, float], float, int]:
    """Final (x, y, z), wall seconds spent stepping, physics steps taken."""
    veh = Vehicle(params, physics)
    veh.reset((0.0, 0.0, -200.0), 0.3)
    rng = random.Random(1)
    periods = round(seconds * 1000 / physics.control_period_ms)
    c0 = params.hover_c_T
    t0 = time.perf_counter()
    for _ in range(periods):
        veh.set_command(c0 + rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1))
        veh.step_control()
    wall = time.perf_counter() - t0
    s = veh.snapshot()
    return (s.x, s.y, s.z), wall, periods * physics.physics_substeps


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per integrator")
    args = ap.parse_args(argv)
    params = load_vehicle_params()
    base = PhysicsSettings()
    ref_physics = PhysicsSettings(control_period_ms=base.control_period_ms,
                                  physics_substeps=20 * base.physics_substeps)
    ref, _, _ = fly(params, ref_physics, ACCURACY_S)
    print(f"Iris, control period {base.control_period_ms} ms, {base.physics_substeps} sub-steps "
          f"(physics dt {base.physics_dt_us} us), {args.seconds:g} s simulated, new command every period")
    print(f"{'integrator':<18}{'steps/s':>12}{'x realtime':>12}{'error at 2 s, m':>17}")
    for integrator, startup in CASES:
        physics = PhysicsSettings(integrator=integrator, bdf5_startup=startup,
                                  control_period_ms=base.control_period_ms,
                                  physics_substeps=base.physics_substeps)
        _, wall, steps = fly(params, physics, args.seconds)
        pos, _, _ = fly(params, physics, ACCURACY_S)
        name = integrator if integrator == "rk4" else f"{integrator} ({startup} start)"
        print(f"{name:<18}{steps / wall:>12,.0f}{args.seconds / wall:>12.0f}{math.dist(pos, ref):>17.2e}")


if __name__ == "__main__":
    main()
