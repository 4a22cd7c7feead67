"""Watch a flight with MAVSDK: the armed state, position and attitude, twice a second for a few seconds.

    sitl-run --lockstep &                          # a vehicle on UDP 127.0.0.1:14550
    python examples/watch_mavsdk.py &              # or: python examples/watch_mavsdk.py PORT --seconds 10
    python examples/drive_vehicle.py               # something to watch (or agent-fly --udp 14550)

MAVSDK 4.1.0, the native Python binding (no mavsdk_server; `pip install mavsdk==4.1.0`, part of
this project's test extra). The vehicle serves every peer that writes to it (docs/design.md,
section 3), so MAVSDK connects with ``udpout://`` — the same way it would reach a PX4 SITL — and
watches without ever taking control: a pilot can fly at the same time.
"""
from __future__ import annotations

import argparse
import sys
import threading
import time

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.telemetry import Telemetry


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("port", nargs="?", type=int, default=14550, help="the vehicle's UDP port (default 14550)")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--seconds", type=float, default=5.0, help="how long to watch (default 5)")
    args = ap.parse_args(argv)

    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    mavsdk.add_any_connection(f"udpout://{args.host}:{args.port}")
    system = mavsdk.first_autopilot(10.0)                 # seconds: waits for the vehicle's HEARTBEAT
    if system is None:
        print(f"watch_mavsdk: no autopilot at {args.host}:{args.port} within 10 s", file=sys.stderr)
        mavsdk.destroy()
        return 1
    print(f"connected: system {system.get_system_id()} at {args.host}:{args.port}", flush=True)

    latest: dict = {}                                     # the newest value of each subscription
    lock = threading.Lock()

    def keep(name):
        def callback(value, user_data=None):              # MAVSDK calls these from its own thread
            with lock:
                latest[name] = value
        return callback

    telemetry = Telemetry(system)
    telemetry.subscribe_armed(keep("armed"))
    telemetry.subscribe_position_velocity_ned(keep("ned"))
    telemetry.subscribe_attitude_euler(keep("attitude"))

    samples, end = 0, time.monotonic() + args.seconds
    while time.monotonic() < end:
        time.sleep(min(0.5, max(0.0, end - time.monotonic())))
        with lock:
            if len(latest) < 3:
                continue                                  # not everything heard yet
            armed, ned, att = latest["armed"], latest["ned"].position, latest["attitude"]
        samples += 1
        print(f"armed {bool(armed)}  position N {ned.north_m:.3f} E {ned.east_m:.3f} D {ned.down_m:.3f} m  "
              f"attitude roll {att.roll_deg:.1f} pitch {att.pitch_deg:.1f} yaw {att.yaw_deg:.1f} deg", flush=True)
    print(f"watched {args.seconds:g} s: {samples} samples", flush=True)
    mavsdk.destroy()
    return 0 if samples else 1


if __name__ == "__main__":
    sys.exit(main())
