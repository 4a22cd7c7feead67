"""Drive the vehicle from your own code, in lockstep: a reset, 1 s of climb, 1 s of braking.

    sitl-run --lockstep &                      # the vehicle on UDP 127.0.0.1:14550
    python examples/drive_vehicle.py           # or: python examples/drive_vehicle.py PORT

Everything MAVLink is in ``sitl.wire``: ``encode_*`` build the commands, ``decode_*`` turn the
vehicle's messages into SI named tuples (NED, FRD). The rules used here (docs/design.md, section 3):
a reset (COMMAND_LONG 31010) places and arms the vehicle and is answered by COMMAND_ACK, then the
state; a SET_ATTITUDE_TARGET carrying the three coefficients (c_T, c_My, c_Mx) and stamped with
the current sim time advances exactly one control period (20 ms), and the reply carries the new
stamp. A lost datagram is harmless: the same command is sent again with the same stamp.
"""
from __future__ import annotations

import argparse
import socket
import sys
import time

from sitl import wire                      # first: selects MAVLink 2 before pymavlink loads

START_NED = (0.0, 10.0, -30.0)             # m: 10 m east of home, 30 m up
TARGET_NED = (0.0, 0.0, -30.0)             # m: the target the flight is scored against
CLIMB = 0.2                                # c_T of the first half of the flight; its negative brakes
RESEND_S = 0.5                             # no answer this long: send the same datagram again


class Vehicle:
    """One UDP socket to a vehicle; every wait ends by ``deadline`` (monotonic seconds)."""

    def __init__(self, host: str, port: int, deadline: float):
        self.addr, self.deadline = (host, port), deadline
        self.mav = wire.mavlink2.MAVLink(None, 255, 190)      # MAVLink 2, a ground station's ids
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(0.05)
        self.pending: list = []                               # messages received but not yet read

    def request(self, datagram: bytes | None, accept):
        """Send ``datagram`` (None: nothing) until a message with ``accept(m)`` true comes back; return it."""
        sent = -RESEND_S
        while (now := time.monotonic()) < self.deadline:
            if datagram is not None and now - sent >= RESEND_S:
                self.sock.sendto(datagram, self.addr)
                sent = now
            while self.pending:
                m = self.pending.pop(0)
                if accept(m):
                    return m
            try:
                data, _ = self.sock.recvfrom(65535)
            except socket.timeout:
                continue
            self.pending = wire.parse_datagram(self.mav, data)
        sys.exit(f"drive_vehicle: no answer from {self.addr[0]}:{self.addr[1]} in time "
                 "(is `sitl-run --lockstep` running on that port?)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("port", nargs="?", type=int, default=14550, help="the vehicle's UDP port (default 14550)")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--steps", type=int, default=100, help="control periods to fly (default 100: 2 s)")
    ap.add_argument("--timeout", type=float, default=20.0, help="give up after this many seconds (default 20)")
    args = ap.parse_args(argv)
    v = Vehicle(args.host, args.port, time.monotonic() + args.timeout)

    # Lockstep or not? The vehicle's settings are MAVLink parameters.
    lockstep = v.request(wire.encode_param_read(v.mav, "SIM_LOCKSTEP"),
                         lambda m: m.get_type() == "PARAM_VALUE" and wire.decode_param_value(m).name == "SIM_LOCKSTEP")
    if wire.decode_param_value(lockstep).value != 1.0:
        print("drive_vehicle: the vehicle runs in real time; start it with `sitl-run --lockstep`", file=sys.stderr)
        return 2
    print(f"vehicle at {args.host}:{args.port}, lockstep")

    # Reset: teleport to START_NED at rest, level, armed; a new flight begins.
    ack = v.request(wire.encode_reset(v.mav, START_NED, 0.0, TARGET_NED),
                    lambda m: m.get_type() == "COMMAND_ACK" and m.command == wire.MAV_CMD_RESET)
    if wire.decode_command_ack(ack).result != wire.Result.ACCEPTED:
        print(f"drive_vehicle: reset refused: {wire.decode_command_ack(ack).result}", file=sys.stderr)
        return 1
    state = wire.decode_local_position(v.request(None, lambda m: m.get_type() == "LOCAL_POSITION_NED"))
    print(f"reset accepted: start N {state.x:.2f} E {state.y:.2f} D {state.z:.2f} m, sim time {state.t_ms} ms")

    # Lockstep steps, no moments: c_T = 0 is exactly hover thrust, +0.2 climbs (1.8 m/s² up), -0.2 brakes.
    for step in range(1, args.steps + 1):
        c_T = CLIMB if step <= args.steps // 2 else -CLIMB
        command = wire.encode_coefficients(v.mav, state.t_ms, c_T, 0.0, 0.0)
        stamp = state.t_ms
        state = wire.decode_local_position(
            v.request(command, lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms > stamp))
        if step % 25 == 0 or step == args.steps:
            print(f"step {step}: sim time {state.t_ms} ms  position N {state.x:.3f} E {state.y:.3f} "
                  f"D {state.z:.3f} m  velocity {state.x_dot:.3f} {state.y_dot:.3f} {state.z_dot:.3f} m/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
