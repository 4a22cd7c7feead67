"""The vehicle options of agent-fly and agent-train (--udp, --vehicles, --spawn, --ray, --workers, ...),
agent-fly's --mission ones, and their one-line complaints. Imports nothing heavy: agent-fly parses them and starts its
--spawn vehicles before it imports numpy and the rest, so their start-up overlaps its own."""
from __future__ import annotations

import os

PASS_RADIUS_M = 1.0          # --mission: a sub-goal is passed this close (a waypoint: the task's terminal distance)


def add_vehicle_arguments(p) -> None:
    """Where the vehicles are: --udp (+ --vehicles), --spawn, or --ray with --workers."""
    p.add_argument("--udp", help="vehicle address: PORT or HOST:PORT (sitl-run --lockstep)")
    p.add_argument("--vehicles", type=int, default=1, metavar="N",
                   help="with --udp: fly N vehicles at once: those found on PORT (sitl-run --lockstep --vehicles N), "
                        "then at PORT + 10 i (sitl-run --lockstep --instance i)")
    p.add_argument("--spawn", type=int, metavar="N",
                   help="start sitl-run --lockstep --vehicles N on a free loopback port, fly its N vehicles, "
                        "stop it at exit")
    p.add_argument("--spawn-processes", action="store_true",
                   help="with --spawn: one sitl-run per vehicle instead, each on its own port")
    p.add_argument("--spawn-log-dir", default="logs", metavar="DIR",
                   help="with --spawn: where the spawned vehicles record (default logs/)")
    p.add_argument("--spawn-config", metavar="FILE",
                   help="with --spawn: a sitl-run --config file (vehicle:/sim: sections) for every spawned vehicle")
    p.add_argument("--ray", metavar="ADDRESS",
                   help="fly on Ray workers (pip install '.[ray]'): local (start a local Ray runtime), "
                        "auto or HOST:PORT (join a running cluster)")
    p.add_argument("--workers", type=int, default=2, metavar="N",
                   help="with --ray: Ray workers, each with its own sitl-run on its node (default 2)")


def vehicle_argument_error(args) -> str | None:
    """The one-line complaint about the vehicle options, or None."""
    given = [name for name in ("udp", "spawn", "ray") if getattr(args, name) is not None]
    if len(given) != 1:
        return ("give one of --udp PORT, --spawn N or --ray ADDRESS" if not given else
                f"--{given[0]} and --{given[1]} do not go together")
    for name in ("vehicles", "spawn", "workers"):
        v = getattr(args, name)
        if v is not None and v < 1:
            return f"--{name}: must be >= 1, got {v}"
    if getattr(args, "spawn_processes", False) and args.spawn is None:
        return "--spawn-processes goes with --spawn"
    if getattr(args, "spawn_config", None) is not None:
        if args.spawn is None:
            return "--spawn-config goes with --spawn (a vehicle started by hand takes sitl-run --config itself)"
        if not os.path.isfile(args.spawn_config):
            return f"--spawn-config: no such file: {args.spawn_config}"
    if args.vehicles != 1 and args.udp is None:
        return "--vehicles goes with --udp (--spawn N and --ray --workers N say how many themselves)"
    return None


def add_mission_arguments(p) -> None:
    """agent-fly's mission options (agent/cli/mission.py flies them)."""
    p.add_argument("--mission", nargs="?", const=True, metavar="FILE",
                   help="fly the vehicle's mission leg by leg (with FILE, a QGC .plan or WPL file: upload it first); "
                        "the onboard controller's legs beside")
    p.add_argument("--start", metavar="N,E,D", help="with --mission: the reset point (m, NED); default: above home "
                                                    "at the takeoff height")
    p.add_argument("--pass-radius", type=float, default=PASS_RADIUS_M, metavar="M",
                   help=f"with --mission: a sub-goal is passed this close (default {PASS_RADIUS_M:g} m)")


def mission_argument_error(args) -> str | None:
    """What is wrong with the options of a mission flight, or None."""
    if args.mission is None:
        return ("--start goes with --mission" if args.start is not None else
                "--pass-radius goes with --mission" if args.pass_radius != PASS_RADIUS_M else None)
    if args.ray is not None or args.vehicles != 1 or (args.spawn or 1) != 1 or args.spawn_processes:
        return "--mission flies one vehicle: --udp PORT or --spawn 1"
    for name in ("plot", "optimal"):
        if getattr(args, name):
            return f"--{name} does not go with --mission"
    if args.scenario != "thesis":
        return "--scenario does not go with --mission (each leg starts as the last one left the vehicle)"
    if not args.pass_radius > 0:
        return f"--pass-radius: must be > 0, got {args.pass_radius:g}"
    return None
