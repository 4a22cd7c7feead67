"""In-process physics speed and accuracy: RK4 vs the thesis BDF5, side by side (not a test).

    python bench/bench_physics.py [--seconds 20]

For each integrator it flies the same 20 s (default) manoeuvre from the shipped Iris
parameters and sim defaults: a new random command (c_T, c_My, c_Mx in ±0.1 around hover)
every control period, the pattern of a lockstep pilot. It prints physics steps per second of
wall clock on one core (the whole Vehicle.step_physics path: integrator, speed limits, ground
check; mixer once per command) and the position error after the first 2 s against RK4 at 20x
finer steps (later the tumbling flight is chaotic, so errors there measure chaos, not the
integrator), for gentle commands and for commands that fly into the speed limits.
"""
from __future__ import annotations

import argparse
import math
import random
import time

from sitl.vehicle import PhysicsSettings, Vehicle, load_vehicle_params

# (integrator, BDF5 start-up, sub-steps per control period; None = the shipped default)
CASES = [("rk4", "rk4", None), ("rk4", "rk4", 2), ("rk4", "rk4", 10), ("bdf5", "rk4", 10), ("bdf5", "bdf", 10)]
AMPLITUDES = (0.1, 0.5)   # command spread around hover: gentle, and hard enough to fly into the speed limits
ACCURACY_S = 2.0     # s, horizon of the accuracy comparison


def fly(params, physics: PhysicsSettings, seconds: float,
        amplitude: float = 0.1) -> tuple[tuple[float, float, float], float, int]:
    """Final (x, y, z), wall seconds spent stepping, physics steps taken."""
    veh = Vehicle(params, physics)
    veh.reset((0.0, 0.0, -200.0), 0.3)
    rng = random.Random(1)
    periods = round(seconds * 1000 / physics.control_period_ms)
    c0 = params.hover_c_T
    t0 = time.perf_counter()
    for _ in range(periods):
        veh.set_command(max(-1.0, min(1.0, c0 + rng.uniform(-amplitude, amplitude))),
                        rng.uniform(-amplitude, amplitude), rng.uniform(-amplitude, amplitude))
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
    print(f"Iris, control period {base.control_period_ms} ms, default {base.physics_substeps} sub-steps "
          f"(physics dt {base.physics_dt_us} us), {args.seconds:g} s simulated, new command every period")
    print(f"{'integrator':<28}{'steps/s':>10}{'periods/s':>11}{'x realtime':>12}"
          + "".join(f"{f'error ±{a:g}, m':>15}" for a in AMPLITUDES))
    for integrator, startup, substeps in CASES:
        n = substeps or base.physics_substeps
        physics = PhysicsSettings(integrator=integrator, bdf5_startup=startup,
                                  control_period_ms=base.control_period_ms, physics_substeps=n)
        ref_physics = PhysicsSettings(control_period_ms=base.control_period_ms, physics_substeps=20 * n)
        _, wall, steps = fly(params, physics, args.seconds)
        errors = []
        for a in AMPLITUDES:
            ref, _, _ = fly(params, ref_physics, ACCURACY_S, a)
            pos, _, _ = fly(params, physics, ACCURACY_S, a)
            errors.append(math.dist(pos, ref))
        name = integrator if integrator == "rk4" else f"{integrator} ({startup} start)"
        name += f", {n} x {physics.physics_dt_us / 1000:g} ms" + (" (default)" if substeps is None else "")
        print(f"{name:<28}{steps / wall:>10,.0f}{steps / n / wall:>11,.0f}{args.seconds / wall:>12.0f}"
              + "".join(f"{e:>15.1e}" for e in errors))
    print(f"errors: position at {ACCURACY_S:g} s against RK4 at 20x finer steps; commands ±0.1 stay clear of "
          f"the speed limits, ±0.5 fly into them (bound for the default: 1e-6 m at ±0.1)")


if __name__ == "__main__":
    main()
