"""sitl-run: the simulated quadcopter behind a MAVLink 2 UDP endpoint (DESIGN §3).

    sitl-run                         # UDP 127.0.0.1:14550, real time, recording into logs/
    sitl-run --lockstep              # the pilot's commands drive sim time (training)
    sitl-run --instance 2            # port 14570, sysid 3, its own log file
    sitl-run --lockstep --vehicles 16   # 16 vehicles (sysids 1..16) on one port, stepped together
    sitl-run --out 192.168.1.20:14550 --bind 0.0.0.0   # also push telemetry to a remote QGroundControl

    sitl-run --lockstep --foxglove   # also the live view for Foxglove on ws://127.0.0.1:8765

Exit status: 0 after SIGINT/SIGTERM, 2 for a bad command line or configuration (one line naming
the key), 1 if the UDP or the --foxglove port cannot be bound, or if it did not finish within
STOP_DEADLINE_S of the signal (it prints every thread's stack to stderr first). SIGUSR1 prints
every thread's stack to stderr and the vehicle goes on (for one that seems stuck).
"""
from __future__ import annotations

import argparse
import faulthandler
import ipaddress
import signal
import socket
import sys
import time
from pathlib import Path

from sitl import config, wire
from sitl.config import ConfigError
from sitl.endpoint import MAX_VEHICLES, Endpoint
from sitl.recorder import Recorder, RecorderError, make_run_name
from sitl.settings import load_sim_settings
from sitl.launch import FOXGLOVE_PORT, LISTENING, PORT_TAKEN, exit_without_teardown, parse_address
from sitl.control import load_control_gains
from sitl.px4 import load_autopilot_settings
from sitl.vehicle import load_vehicle_params

BASE_PORT = 14550
STOP_DEADLINE_S = 8.0      # SIGINT/SIGTERM to exit at most (before a launcher's SIGKILL, 10 s, loses the stacks)
EXIT_HANDLERS_S = 2.0      # the atexit handlers' share of it, once the recording is closed
SECTIONS = ("vehicle", "control", "autopilot", "sim")


def _host_port(text: str) -> tuple[str, int]:
    """--out HOST:PORT, resolved to an IPv4 address."""
    try:
        host, port = parse_address(text, default_host=None)
        info = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    except socket.gaierror as e:
        raise argparse.ArgumentTypeError(f"cannot resolve {text.rpartition(':')[0]!r}: {e.strerror}") from None
    return info[0][4]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sitl-run", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--port", type=int, help="UDP port to bind (default 14550 + 10 x instance)")
    p.add_argument("--bind", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1; anything else is reachable from the network)")
    p.add_argument("--out", type=_host_port, action="append", default=[], metavar="HOST:PORT",
                   help="also stream telemetry to a ground station listening there (repeatable)")
    p.add_argument("--instance", type=int, default=0, metavar="I",
                   help="instance number: port 14550 + 10 I, sysid I + 1, own log file (default 0)")
    p.add_argument("--vehicles", type=int, default=1, metavar="N",
                   help="N vehicles in this process on one port, MAVLink systems SYSID..SYSID+N-1, "
                        "one recording each (default 1)")
    p.add_argument("--sysid", type=int, metavar="B",
                   help="MAVLink system id of the first vehicle (default instance + 1)")
    p.add_argument("--lockstep", action="store_true", default=None,
                   help="sim time advances only on control messages (sim.lockstep)")
    p.add_argument("--speedup", type=float, metavar="X", help="real time: sim runs X times the wall clock (sim.speedup)")
    p.add_argument("--identity", choices=("px4", "generic"), default="px4",
                   help="px4 (default): HEARTBEAT autopilot PX4 with its custom modes, the onboard controllers' "
                        "flight modes, missions and offboard setpoints (QGroundControl, MAVSDK); generic: "
                        "autopilot GENERIC, the coefficients only")
    p.add_argument("--config", metavar="FILE",
                   help="YAML file with sections vehicle:, control:, autopilot: and sim: overriding the defaults")
    p.add_argument("--log-dir", default="logs", help="directory of the MCAP recordings (default logs/)")
    p.add_argument("--no-record", action="store_true", help="do not record")
    p.add_argument("--foxglove", nargs="?", type=int, const=FOXGLOVE_PORT, metavar="PORT",
                   help=f"serve the live view to Foxglove on ws://BIND:PORT (default {FOXGLOVE_PORT})")
    p.add_argument("--signing-key", metavar="FILE",
                   help="require MAVLink 2 signing for every command that changes state; FILE holds "
                        "64 hex digits or a passphrase (SHA-256 of it, as MAVProxy's 'signing setup')")
    return p


def _error(msg: str) -> int:
    print(f"sitl-run: error: {msg}", file=sys.stderr)
    return 2


def _log(msg: str) -> None:
    print(f"sitl-run: {msg}", file=sys.stderr, flush=True)


def _run_names(args, instance: int, sysids: list[int], wall_start_ns: int) -> list[str]:
    """One recording per vehicle: logs/sitl-YYYYMMDD-HHMMSS-i<I>.mcap for one vehicle; for many,
    ...-i<I>-s<SYSID>.mcap (three digits, so a fleet's files sort by vehicle), _2, _3 … if taken."""
    if len(sysids) == 1:
        return [make_run_name(instance, wall_start_ns, args.log_dir)]
    base, k = make_run_name(instance, wall_start_ns), 1
    while True:
        stem = base if k == 1 else f"{base}_{k}"
        names = [f"{stem}-s{sysid:03d}" for sysid in sysids]
        if not any((Path(args.log_dir) / f"{n}{ext}").exists() for n in names for ext in (".mcap", ".mcap.part")):
            return names
        k += 1


def _open_recorders(args, instance: int, sim, config_dict: dict, sysids: list[int],
                    wall_start_ns: int) -> list[Recorder | None]:
    """The MCAP recorder of each vehicle of this run, or Nones with --no-record."""
    if args.no_record:
        return [None] * len(sysids)
    recorders = []
    try:
        for i, (sysid, name) in enumerate(zip(sysids, _run_names(args, instance, sysids, wall_start_ns))):
            run = {**config_dict["run"], "sysid": sysid, "vehicle": i}
            recorders.append(Recorder(args.log_dir, name, config={**config_dict, "run": run},
                                      wall_start_ns=wall_start_ns, origin=sim.origin, instance=instance,
                                      run_info=run, target_radius_m=sim.target_radius_m,
                                      rotate_mb=sim.log_rotate_mb, rotate_minutes=sim.log_rotate_minutes,
                                      writer=sim.log_writer,
                                      viz_wall_hz=sim.log_viz_wall_hz if sim.lockstep else None))
    except BaseException:
        for rec in recorders:
            rec.close()
        raise
    return recorders


def preload() -> None:
    """Read now what every vehicle's start reads the same way (the shipped vehicle and sim files):
    the fork server (sitl/forks.py) calls it once, so its vehicles start without it."""
    load_vehicle_params()
    load_control_gains()
    load_autopilot_settings()
    load_sim_settings()


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    instance = args.instance
    if not 0 <= instance <= 249:
        return _error(f"--instance: must be in 0..249 (sysid = instance + 1), got {instance}")
    n = args.vehicles
    if not 1 <= n <= MAX_VEHICLES:
        return _error(f"--vehicles: must be in 1..{MAX_VEHICLES}, got {n}")
    sysid = args.sysid if args.sysid is not None else instance + 1
    if not 1 <= sysid or sysid + n - 1 > MAX_VEHICLES:
        return _error(f"--sysid: the vehicles' sysids {sysid}..{sysid + n - 1} must lie in 1..{MAX_VEHICLES}")
    sysids = list(range(sysid, sysid + n))
    port = args.port if args.port is not None else BASE_PORT + 10 * instance
    if not 0 < port < 65536:
        return _error(f"--port: must be in 1..65535, got {port}")
    if args.foxglove is not None and not 0 <= args.foxglove < 65536:
        return _error(f"--foxglove: must be in 0..65535 (0: any free port), got {args.foxglove}")
    try:
        user = {}
        if args.config:
            user = config.read_yaml(args.config)
            config.check_sections(user, SECTIONS, args.config)
        params = load_vehicle_params(user)
        gains, autopilot = load_control_gains(user), load_autopilot_settings(user)
        sim = load_sim_settings(user, {"lockstep": args.lockstep, "speedup": args.speedup})
    except ConfigError as e:
        return _error(str(e))
    signing = None
    if args.signing_key:
        try:
            signing = wire.Signing(wire.load_signing_key(args.signing_key))
        except (OSError, ValueError) as e:
            return _error(f"--signing-key: {e}")
    try:
        bind_ip = str(ipaddress.ip_address(args.bind))
    except ValueError:
        return _error(f"--bind: not an IPv4 address: {args.bind!r}")
    if not ipaddress.ip_address(bind_ip).is_loopback:
        _log(f"WARNING: binding {bind_ip}: the vehicle is reachable from the network"
             + ("" if signing else " and accepts unsigned commands (see --signing-key)"))

    px4 = args.identity == "px4"
    config_dict = {"vehicle": config.to_dict(params),
                   **({"control": config.to_dict(gains), "autopilot": config.to_dict(autopilot)} if px4 else {}),
                   "sim": config.to_dict(sim),
                   "run": {"instance": instance, "sysid": sysid, "vehicles": n, "port": port, "bind": bind_ip,
                           "outs": [f"{h}:{p}" for h, p in args.out], "signing": bool(signing),
                           "identity": args.identity, "argv": sys.argv[1:] if argv is None else list(argv)}}
    try:
        ep = Endpoint(params, sim, bind=(bind_ip, port), outs=args.out, sysid=sysid, vehicles=n, signing=signing,
                      log=_log, identity=args.identity, gains=gains, autopilot=autopilot)
    except OSError as e:
        print(f"sitl-run: error: {PORT_TAKEN} {bind_ip}:{port}: {e.strerror or e}", file=sys.stderr)
        return 1
    wall_start_ns = time.time_ns()         # the time origin of the recording and of the live view
    live = None
    if args.foxglove is not None:          # foxglove-sdk is loaded only for a live view (~20-35 ms of a start)
        from sitl.live import LiveView, LiveViewError, tee
        try:                               # after the bind, so a busy port leaves no recording behind
            live = LiveView(config_dict, wall_start_ns, port=args.foxglove, host=bind_ip, origin=sim.origin,
                            target_radius_m=sim.target_radius_m)
        except LiveViewError as e:
            ep.sock.close()
            print(f"sitl-run: error: {e}", file=sys.stderr)
            return 1
    try:
        recorders = _open_recorders(args, instance, sim, config_dict, sysids, wall_start_ns)
    except RecorderError as e:
        ep.sock.close()
        if live is not None:
            live.close()
        return _error(f"--log-dir: {e}")
    for node, recorder in zip(ep.nodes, recorders):
        node.rec = recorder
    if live is not None:                   # the live view shows the first vehicle
        ep.nodes[0].rec = tee(recorders[0], live)
    recorder = recorders[0]

    def stop(*_) -> None:
        if not ep.stopping:                # the first signal: a shutdown that hangs ends with the stacks printed
            faulthandler.dump_traceback_later(STOP_DEADLINE_S, exit=True)
        ep.stop()
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    faulthandler.register(signal.SIGUSR1, all_threads=True)    # C-level: answers even if the loop is stuck
    mode = "lockstep" if sim.lockstep else f"real time x{sim.speedup:g}"
    ids = f"sysid {sysid}" if n == 1 else f"{n} vehicles, sysids {sysid}..{sysid + n - 1}"
    print(f"{LISTENING}{bind_ip}:{port} {ids} {mode}"     # the line launchers wait for
          + (f", telemetry out to {', '.join(f'{h}:{p}' for h, p in args.out)}" if args.out else "")
          + (", signing required" if signing else "")
          + (f", recording into {recorder.path.with_suffix('')}" + (f" and {n - 1} more" if n > 1 else "")
             if recorder is not None else ", not recording")
          + (f", live view on {live.server.url}" if live is not None else ""), file=sys.stderr, flush=True)
    try:
        ep.run()
    finally:
        summary = ep.close()
    _log(f"stopped: {summary}")
    return 0


def cli() -> None:
    """The console script: :func:`main` (the recording finished, the socket and live view closed
    there), then out without the interpreter's module teardown (sitl.launch.exit_without_teardown),
    which was most of the time a pilot waits for a spawned vehicle to stop (agent/vehicles/spawn.py)."""
    exit_without_teardown(main(), EXIT_HANDLERS_S)


if __name__ == "__main__":
    cli()
