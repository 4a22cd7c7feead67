"""Pilot benchmarks: link overhead and time-to-skill (prints a table).

1. **Link overhead.** The vehicle's raw lockstep rate (a bare client: one socket, pre-built
   hover commands, nothing but waiting for the reply) against `SitlEnv` over `agent.vehicles.link`
   (target ≥ 90 %). Then the same DDPG training loop (agent/cli/train.py's act → step → store → update,
   the same preset) for ``--steps`` env steps, once over the MAVLink link to a real
   `sitl-run --lockstep` and once against an in-process copy of the vehicle behind the same
   `SitlEnv` (an adapter with the Link's interface around `sitl.vehicle.Vehicle` — only this
   bench builds one; the agent's runtime never imports the dynamics), env alone and with
   learning. Overhead = 1 − rate_link / rate_inproc (target ≤ 10 % for training).
2. **Time to skill** (``--skill``): `agent-train` from scratch with the default preset over the
   link until a held-out evaluation reaches ``--success`` (default 90 %): wall time and env
   steps (target ≤ 30 min on this machine).

    python bench/bench_agent.py [--steps 3000] [--preset td3] [--skill] [--success 0.9]
                                [--skill-config FILE] [--skill-demo-episodes N]
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from agent.learner.config import load_preset
from agent.learner.ddpg import DDPG
from agent.vehicles.env import SitlEnv
from agent.vehicles.link import Link, State, VehicleInfo
from agent.vehicles.stepping import Stepper
from agent.mdp.task import load_task_config
from sitl.settings import load_sim_settings
from sitl.vehicle import Vehicle, load_vehicle_params
from sitl import wire
from sitl.launch import free_udp_port
from sitl.wire import FlightEvent


class InProcessLink:
    """The Link interface (connect/reset/step/info/flight_end) around an in-process Vehicle."""

    address = name = "in-process"

    def __init__(self):
        p = load_vehicle_params()
        physics = load_sim_settings().physics
        self.vehicle = Vehicle(p, physics)
        self.info = VehicleInfo(
            sysid=1, compid=1, mass_kg=p.mass_kg, g_mps2=p.g_mps2, arm_length_m=p.arm_length_m,
            Ixx_kgm2=p.Ixx_kgm2, Iyy_kgm2=p.Iyy_kgm2, Izz_kgm2=p.Izz_kgm2, T_min_N=p.T_min_N, T_max_N=p.T_max_N,
            Mx_max_Nm=p.Mx_max_Nm, My_max_Nm=p.My_max_Nm, v_max_x_mps=p.v_max_x_mps,
            v_max_y_mps=p.v_max_y_mps, v_max_z_mps=p.v_max_z_mps,
            control_period_s=physics.control_period_ms / 1000.0, lockstep=True)
        self.flight_end = None
        self.state = None

    def connect(self) -> VehicleInfo:
        return self.info

    def _state(self) -> State:
        s = self.vehicle.snapshot()
        return State(self.vehicle.sim_time_us // 1000, s.x, s.y, s.z, s.x_dot, s.y_dot, s.z_dot,
                     s.theta, s.phi, s.psi, s.P, s.Q, s.R)

    def reset(self, start_ned, yaw, target_ned=None) -> State:
        self.vehicle.reset(tuple(start_ned), yaw)
        self.flight_end = None
        self.state = self._state()
        return self.state

    def step(self, c_T, c_My, c_Mx) -> State:
        self.vehicle.set_command(c_T, c_My, c_Mx)
        self.vehicle.step_control()
        if self.vehicle.crashed and self.flight_end is None:
            self.flight_end = FlightEvent("end", 0, "crash")
        self.state = self._state()
        return self.state

    def close(self) -> None:
        pass


class InProcessLinks:
    """The stepping interface of agent.vehicles.links.Links (send_steps, wait_steps) over InProcessLinks, so the
    one stepping path (agent/vehicles/stepping.py) flies them: each command is stepped when sent."""

    def __init__(self, links: list[InProcessLink]):
        self.links, self._done = list(links), {}

    def __len__(self) -> int:
        return len(self.links)

    def __getitem__(self, i: int) -> InProcessLink:
        return self.links[i]

    def send_steps(self, rows, coefficients) -> None:
        for r, c in zip(rows, coefficients):
            self._done[r] = self.links[r].step(*c)

    def wait_steps(self):
        done, self._done = self._done, {}
        return done, {}

    def close(self) -> None:
        pass


def in_process_env(task) -> SitlEnv:
    """SitlEnv on one in-process vehicle (the same task code, no link)."""
    return SitlEnv(None, stepper=Stepper(InProcessLinks([InProcessLink()]), task))


def start_vehicle(port: int, log_dir: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "sitl.cli", "--lockstep", "--port", str(port), "--no-record"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=log_dir)


def train_rate(env: SitlEnv, preset: str, steps: int, seed: int = 0) -> float:
    """Env steps/s of the agent-train loop (act, step, store, update) over ``steps`` steps."""
    # no warm-up: every step of the measurement pays for its updates, as in steady training
    cfg = dataclasses.replace(load_preset(preset), warmup_steps=0)
    agent = DDPG(env.observation_space.shape[0], 3, cfg, seed=seed)
    env.reset(seed=seed)
    obs, _ = env.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        a = agent.act(obs, explore=True)
        next_obs, r, terminated, truncated, _ = env.step(a)
        agent.observe(obs, a, r, next_obs, terminated)
        agent.maybe_update()
        obs = next_obs
        if terminated or truncated:
            agent.reset_noise()
            obs, _ = env.reset()
    return steps / (time.perf_counter() - t0)


def bare_client_rate(port: int, steps: int) -> float:
    """The vehicle's raw lockstep rate: a bare client (one socket, no retries, no checks) hovering."""
    mav = wire.mavlink2.MAVLink(None, srcSystem=255, srcComponent=191)
    mav.robust_parsing = True
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(("127.0.0.1", port))
    sock.settimeout(2.0)
    pos_id = wire.message_id("LOCAL_POSITION_NED")

    def until_state(newer_than: int) -> int:
        while True:
            for m in wire.parse_datagram(mav, sock.recv(65535)):
                if m.get_msgId() == pos_id and m.time_boot_ms > newer_than:
                    return m.time_boot_ms
    sock.send(wire.encode_reset(mav, (0.0, 0.0, -20.0), 0.0))
    t_ms = until_state(-1)
    t0 = time.perf_counter()
    for _ in range(steps):
        sock.send(wire.encode_coefficients(mav, t_ms, 0.0, 0.0, 0.0))
        t_ms = until_state(t_ms)
    rate = steps / (time.perf_counter() - t0)
    sock.close()
    return rate


def raw_rate(env: SitlEnv, steps: int) -> float:
    """Lockstep steps/s of the env alone, hovering (c = 0), resetting at the end of each episode."""
    env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(np.zeros(3))
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t0)


def time_to_skill(port: int, preset: str, success: float, max_steps: int,
                  extra_args: list[str]) -> tuple[float, int, float]:
    """agent-train from scratch until held-out success >= ``success``: (wall s, env steps, success)."""
    out = tempfile.mkdtemp(prefix="bench-agent-")
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-m", "agent.cli.train", "--udp", str(port), "--preset", preset,
                    "--steps", str(max_steps), "--out", out, "--eval-every", "10000", "--eval-episodes", "20",
                    "--stop-at-success", str(success), "--progress-every", "60", *extra_args], check=True)
    wall = time.monotonic() - t0
    rows = list(csv.DictReader(open(Path(out) / "evals.csv")))
    last = rows[-1] if rows else {"step": 0, "success_rate": 0}
    return wall, int(last["step"]), float(last["success_rate"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=3000, help="env steps per rate measurement")
    ap.add_argument("--preset", default="td3")
    ap.add_argument("--skill", action="store_true", help="also measure time to held-out success")
    ap.add_argument("--success", type=float, default=0.9)
    ap.add_argument("--skill-max-steps", type=int, default=300_000)
    ap.add_argument("--skill-config", help="agent-train --config for the time-to-skill run")
    ap.add_argument("--skill-demo-episodes", type=int, default=0, help="agent-train --demo-episodes for it")
    args = ap.parse_args()

    task = load_task_config()
    port = free_udp_port()
    with tempfile.TemporaryDirectory() as tmp:
        proc = start_vehicle(port, tmp)
        try:
            link = Link(port)
            link.connect()
            env_link = SitlEnv(link, task)
            env_mem = in_process_env(task)
            rows = []
            bare = bare_client_rate(port, args.steps)
            raw_l, raw_m = raw_rate(env_link, args.steps), raw_rate(env_mem, args.steps)
            rows.append(("env only (hover)", raw_l, raw_m))
            tr_l, tr_m = train_rate(env_link, args.preset, args.steps), train_rate(env_mem, args.preset, args.steps)
            rows.append((f"training, preset {args.preset}", tr_l, tr_m))
            print(f"\n{'loop':<28}{'link [steps/s]':>16}{'in-process [steps/s]':>22}{'link overhead':>16}")
            for name, l, m in rows:
                print(f"{name:<28}{l:>16.0f}{m:>22.0f}{100 * (1 - l / m):>15.1f}%")
            print(f"vehicle's raw lockstep rate (bare client): {bare:.0f} steps/s; SitlEnv over the link reaches "
                  f"{100 * raw_l / bare:.0f} % of it (target >= 90 %)")
            print(f"(retries on the link: {link.retried}; {args.steps} steps each)")
            link.close()
            if args.skill:
                extra = (["--config", args.skill_config] if args.skill_config else []) + \
                    (["--demo-episodes", str(args.skill_demo_episodes)] if args.skill_demo_episodes else [])
                wall, steps, succ = time_to_skill(port, args.preset, args.success, args.skill_max_steps, extra)
                print(f"\ntime to {100 * args.success:.0f} % held-out success (preset {args.preset} {' '.join(extra)}): "
                      f"{wall / 60:.1f} min wall, {steps} env steps (reached {100 * succ:.0f} %)")
        finally:
            proc.terminate()
            proc.wait(timeout=10)


if __name__ == "__main__":
    main()
