"""Recording cost per call and per lockstep control step (DESIGN §4, budget: ≤ 10 % of a step at ≥ 4,000 steps/s).

Run: ``python bench/bench_recorder.py [--steps N]``. One lockstep step records: the state
(every step; the viz topics at their sim-time rates), the command datagram in, the reply out
(LOCAL_POSITION_NED + ATTITUDE + ATTITUDE_QUATERNION, as one datagram and, to bound it, as three)
and the share of the 20 Hz wall-clock streams that falls on one step at 4,000 steps/s.
States are real snapshots of a flying :class:`sitl.vehicle.Vehicle` (full-precision floats, as
recorded). Times are CPU time (``time.process_time``), best of ``--repeat`` runs.
"""
from __future__ import annotations

import argparse
import random
import tempfile
import time

import orjson
from mcap.writer import CompressionType, Writer
from pymavlink.dialects.v20 import common as mavlink2

from sitl import wire
from sitl.recorder.mcap_writer import McapWriter as _McapWriter
from sitl.recorder.recorder import Recorder
from sitl.schemas import dumps as _dumps
from sitl.vehicle import PhysicsSettings, Vehicle, load_vehicle_params

BUDGET_STEPS_PER_S = 4000
FLIGHT_STEPS = 1500                             # 30 s flights (DESIGN §5 time limit) at 20 ms
STREAM_DATAGRAMS_PER_S = 20 * 10 + 1 + 1       # ~10 streams at 20 Hz, HEARTBEAT, 1 Hz status to one peer


def flight_states(n: int) -> list:
    """n consecutive control-step snapshots of a vehicle flying random commands, reset every FLIGHT_STEPS."""
    veh = Vehicle(load_vehicle_params(), PhysicsSettings())
    rng = random.Random(1)
    out = []
    for i in range(n):
        if i % FLIGHT_STEPS == 0 or veh.crashed or veh.on_ground:
            veh.reset((0.0, 0.0, -20.0), 0.3)
        if i % 25 == 0:
            veh.set_command(rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2))
        veh.step_control()
        out.append((veh.sim_time_us, veh.snapshot()))
    return out


def best(fn, repeat: int) -> float:
    """Best CPU seconds of ``repeat`` calls of fn()."""
    times = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="control steps per run (default 20000 = 400 s sim)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    n = args.steps
    snaps = flight_states(n)
    rows = [s.to_dict() for _, s in snaps]
    enc = wire.Encoder(1)
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)     # the pilot's SET_ATTITUDE_TARGET
    cmd = mav.set_attitude_target_encode(123456, 1, 1, 132, [1.0, 0.0, 0.0, 0.0], 0.1, -0.1, 0.0, 0.6).pack(mav)
    t_us0, s0 = snaps[0]
    reply = [enc.local_position(t_us0, s0), enc.attitude(t_us0, s0), enc.attitude_quaternion(t_us0, s0)]
    reply_one = b"".join(reply)
    payload = _dumps(rows[0])
    peer = ("127.0.0.1", 14551)
    print(f"{n} control steps, state JSON {len(payload)} B, command {len(cmd)} B, reply {len(reply_one)} B")
    tmp = tempfile.TemporaryDirectory()
    runs = iter(range(10**6))

    def per_call(label: str, seconds: float, count: int) -> float:
        us = seconds / count * 1e6
        print(f"  {label:<52s} {us:7.2f} µs")
        return us

    print("per call:")
    # Reference: the mcap library's writer vs the recorder's lean writer, same pre-encoded payload.
    def mcap_writer():
        with open(f"{tmp.name}/ref{next(runs)}.mcap", "wb") as f:
            w = Writer(f, chunk_size=512 * 1024, compression=CompressionType.ZSTD)
            w.start()
            cid = w.register_channel("/a", "json", w.register_schema("s", "jsonschema", b"{}"))
            for i in range(n):
                w.add_message(cid, i, payload, i)
            w.finish()
    per_call("mcap.Writer.add_message (pre-encoded, zstd)", best(mcap_writer, args.repeat), n)

    def lean_writer():
        with open(f"{tmp.name}/lean{next(runs)}.mcap", "wb") as f:
            w = _McapWriter(f, 512 * 1024, "bench")
            cid = w.register_channel("/a", "json", w.register_schema("s", "jsonschema", b"{}"), {})
            for i in range(n):
                w.add(cid, i, payload)
            w.finish()
    per_call("recorder _McapWriter.add (pre-encoded, zstd)", best(lean_writer, args.repeat), n)
    def encode():
        for r in rows:
            orjson.dumps(r)
    per_call("orjson.dumps(state dict)", best(encode, args.repeat), n)

    sizes = []

    def recorder(calls):
        def run():
            rec = Recorder(tmp.name, f"rec{next(runs)}", {"vehicle": {"arm_length_m": 0.25}}, time.time_ns(),
                           origin=(47.397742, 8.545594, 488.0))
            calls(rec)
            sizes.append(rec.close().stat().st_size)
        return run

    def flights(rec, i, t_us):
        if i % FLIGHT_STEPS == 0:
            rec.flight_end(t_us, i // FLIGHT_STEPS, "time_limit", 5.0, 1.0, False)
            rec.flight_start(t_us, i // FLIGHT_STEPS + 1, (0.0, 0.0, -20.0), 0.3, (5.0, 5.0, -25.0))

    def states(rec):
        for i, ((t_us, _), row) in enumerate(zip(snaps, rows)):
            flights(rec, i, t_us)
            rec.state(t_us, row)
    c_state = per_call("Recorder.state (state + decimated viz, 30 s flights)", best(recorder(states), args.repeat), n)

    def ins(rec):
        for t_us, _ in snaps:
            rec.mavlink_in(t_us, cmd, peer)
    c_in = per_call("Recorder.mavlink_in", best(recorder(ins), args.repeat), n)

    def outs(rec):
        for t_us, _ in snaps:
            rec.mavlink_out(t_us, reply_one, peer)
    c_out = per_call("Recorder.mavlink_out", best(recorder(outs), args.repeat), n)

    def polls(rec):
        for _ in range(n):
            rec.poll()
    c_poll = per_call("Recorder.poll (no flush due)", best(recorder(polls), args.repeat), n)

    stream_share = STREAM_DATAGRAMS_PER_S / BUDGET_STEPS_PER_S
    budget_us = 0.1 * 1e6 / BUDGET_STEPS_PER_S

    def lockstep(reply_datagrams):
        def calls(rec):
            for i, ((t_us, _), row) in enumerate(zip(snaps, rows)):
                flights(rec, i, t_us)
                rec.mavlink_in(t_us, cmd, peer)
                rec.state(t_us, row)
                for d in reply_datagrams:
                    rec.mavlink_out(t_us, d, peer)
                rec.poll()
        return calls
    print(f"per lockstep step (budget {budget_us:.0f} µs = 10 % of a step at {BUDGET_STEPS_PER_S} steps/s):")
    for label, datagrams in (("reply as 1 datagram", [reply_one]), ("reply as 3 datagrams", reply)):
        total = best(recorder(lockstep(datagrams)), args.repeat) / n * 1e6 + stream_share * c_out
        print(f"  {label:<52s} {total:7.2f} µs  ({100 * total / budget_us:.0f} % of the budget), "
              f"{sizes[-1] / n:.0f} B/step on disk")
    print(f"  (sum of the parts, 1 datagram: {c_state + c_in + c_out + c_poll + stream_share * c_out:.2f} µs; "
          f"streams add {stream_share:.3f} datagrams per step)")

    veh = Vehicle(load_vehicle_params(), PhysicsSettings())
    veh.reset((0.0, 0.0, -100.0), 0.0)
    t_phys = best(lambda: [veh.step_control() for _ in range(2000)], 1)
    ph = veh.physics
    print(f"reference: Vehicle.step_control {t_phys / 2000 * 1e6:.1f} µs per control step "
          f"({ph.physics_substeps} {ph.integrator} sub-steps)")
    tmp.cleanup()


if __name__ == "__main__":
    main()
