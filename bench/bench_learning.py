"""Learning from scratch, side by side on one vector env: the new defaults, today's settings, SB3 TD3.

    pip install -e '.[bench]'            # Stable-Baselines3, for the sb3-td3 jobs
    python bench/bench_learning.py [--steps 100000] [--seeds 41 42] [--vehicles 16]
                                   [--algos new today sb3-td3] [--eval-every 10000] [--eval-episodes 20]
                                   [--out runs/bench-learning] [--png docs/learning-curves.png]

Every (algorithm, seed) is one job, one after another (so their wall clocks compare), each on a
``sitl-run --lockstep --vehicles N`` of its own on a free loopback port, flown over the real
MAVLink link as one vector env (agent/vehicles/vector_env.py) in training mode (the task's exploring
starts, rules and reward, action repeat and moment scale), the same step budget (env steps: all
N vehicles' decisions) and the same seeds:

* ``new``: ``agent-train --udp P --vehicles N --steps S --seed s`` with no other option (the td3
  preset's schedule, agent/configs/ddpg_td3.yaml);
* ``today``: the same with the td3 preset as it was before issue 23 (one update per env step on
  batches of 256, TD3's own target smoothing 0.2/0.5, no CAPS, the plain twin minimum, the actor
  flies, no time-to-go potential) — :data:`TODAY`;
* ``sb3-td3``: Stable-Baselines3's TD3 on the same vector env (an SB3 VecEnv over it) at the new
  defaults' ratio (``train_freq`` 5 rounds of N vehicles, ``gradient_steps`` 5 N / ``update_every`` —
  the preset's ratio), batch 256, 64-64, Gaussian exploration 0.1, 1,000 warm-up steps, lr 1e-3.

Every ``--eval-every`` env steps each flies the same held-out starts of its seed under the thesis
rules without noise, on its vehicles (agent/vehicles/rollouts.py), training's episodes in flight cut.
Prints per job and per algorithm (median and range over seeds) the env steps and wall time to the
first evaluation at ≥ 90 % and ≥ 95 %, the best and last success, env steps/s; draws one PNG:
success against env steps and against wall clock, median line, min-max band over seeds.
The CPU, the load average before each job and the scale run head the output.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from machine import cpu_model   # bench/machine.py

ALGOS = ("new", "today", "sb3-td3")
TODAY = ("agent:\n  update_every: 1\n  batch_size: 256\n  caps_temporal: 0.0\n  caps_spatial: 0.0\n"
         "  twin_min_weight: 1.0\n  fly_target_actor: false\n  target_noise: 0.2\n  target_noise_clip: 0.5\n"
         "task:\n  train:\n    rules:\n      time_to_go_gain: 0.0\n      terminal_distance_m: 0.35\n")


def free_port() -> int:
    from sitl.launch import free_udp_port
    return free_udp_port()


def start_vehicles(port: int, n: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "sitl.cli", "--lockstep", "--vehicles", str(n), "--port", str(port),
                             "--no-record"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


# ----------------------------------------------------------------------------- one job
def run_ours(algo: str, seed: int, steps: int, n: int, eval_every: int, eval_episodes: int, out: Path) -> None:
    """agent-train with its defaults (``new``) or today's settings (``today``)."""
    port = free_port()
    proc = start_vehicles(port, n)
    extra = []
    if algo == "today":
        out.mkdir(parents=True, exist_ok=True)
        (out.parent / "today.yaml").write_text(TODAY)
        extra = ["--config", str(out.parent / "today.yaml")]
    try:
        with open(out.parent / f"{out.name}.log", "w") as log:
            r = subprocess.run([sys.executable, "-m", "agent.cli.train", "--udp", str(port), "--vehicles", str(n),
                                "--steps", str(steps), "--seed", str(seed), "--out", str(out), "--eval-every",
                                str(eval_every), "--eval-episodes", str(eval_episodes), "--progress-every", "60",
                                "--no-save-replay", *extra], stdout=subprocess.DEVNULL, stderr=log)
        if r.returncode != 0:
            raise SystemExit(f"agent-train failed for {algo} seed {seed} (see {out.parent / (out.name + '.log')})")
    finally:
        proc.terminate()
        proc.wait(10)


def run_sb3(seed: int, steps: int, n: int, eval_every: int, eval_episodes: int, out: Path) -> None:
    """SB3 TD3 on the vector env (module docstring); evals.csv in ``out`` like agent-train's."""
    import torch
    from stable_baselines3 import TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise, VectorizedActionNoise
    from stable_baselines3.common.vec_env import VecEnv

    from agent.mdp import evaluate
    from agent.vehicles.envs import make_vector_env
    from agent.vehicles.rollouts import evaluation_mode, fly_episodes, vehicle_seed
    from agent.mdp.task import load_task_config
    from agent.learner.config import load_preset

    class SB3Vehicles(VecEnv):
        """agent.vehicles.vector_env.VehicleVectorEnv as an SB3 VecEnv (SAME_STEP autoreset: final_obs → terminal_observation)."""

        def __init__(self, vec):
            super().__init__(vec.num_envs, vec.single_observation_space, vec.single_action_space)
            self.vec, self._actions = vec, None

        def reset(self):
            obs, _ = self.vec.reset()
            return obs

        def step_async(self, actions):
            self._actions = actions

        def step_wait(self):
            obs, reward, terminated, truncated, info = self.vec.step(self._actions)
            done = terminated | truncated
            infos = [{} for _ in range(self.num_envs)]
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = info["final_obs"][i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            return obs, reward.astype(np.float32), done, infos

        def close(self):
            self.vec.close()

        def get_attr(self, attr_name, indices=None):
            return [getattr(self.vec, attr_name, None)] * self.num_envs

        def set_attr(self, attr_name, value, indices=None):
            pass

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [None] * self.num_envs

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * self.num_envs

    torch.set_num_threads(1)
    preset = load_preset("td3")
    every = preset.update_every                      # the defaults' ratio: one per `every` env steps
    port = free_port()
    proc = start_vehicles(port, n)
    try:
        task = load_task_config()
        vec = make_vector_env(n, port, training=True, connect_timeout_s=30.0)
        vec.reset(seed=[vehicle_seed(seed, i) for i in range(n)])
        envs = SB3Vehicles(vec)
        starts = evaluate.heldout_starts(task, eval_episodes, seed)
        model = TD3("MlpPolicy", envs, learning_rate=1e-3, buffer_size=1_000_000, learning_starts=1000, batch_size=preset.batch_size,
                    tau=0.005, gamma=0.99, train_freq=(5, "step"), gradient_steps=max(1, 5 * n // every), policy_delay=2,
                    action_noise=VectorizedActionNoise(NormalActionNoise(np.zeros(3), 0.1 * np.ones(3)), n),
                    policy_kwargs={"net_arch": [64, 64]}, seed=seed, verbose=0, device="cpu")
        out.mkdir(parents=True, exist_ok=True)
        rows: list[dict] = []
        t0 = time.monotonic()

        class Evaluate(BaseCallback):
            def __init__(self):
                super().__init__()
                self.next = eval_every

            def _on_step(self) -> bool:
                if self.num_timesteps >= self.next:
                    self.next += eval_every
                    items = [(j, s, None) for j, s in enumerate(starts)]
                    predict = lambda obs, _envs: self.model.predict(obs, deterministic=True)[0]   # noqa: E731
                    with evaluation_mode(vec.envs):
                        results = fly_episodes(vec.fleet, predict, items)
                    s = evaluate.summarize(results, task)
                    rows.append({"step": self.num_timesteps, "wall_s": time.monotonic() - t0,
                                 "success_rate": s["success_rate"], "mean_time_over_tmin": s["time_over_tmin"]["mean"]})
                    write_evals(out / "evals.csv", rows)
                    vec.fleet.stepper.training[:] = True
                    self.model._last_obs = envs.reset()        # training starts afresh, as agent-train's does
                return True

        model.learn(total_timesteps=steps, callback=Evaluate())
        envs.close()
    finally:
        proc.terminate()
        proc.wait(10)


def write_evals(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["step", "wall_s", "success_rate", "mean_time_over_tmin"], extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def read_evals(path: Path) -> list[dict]:
    if not path.exists():
        return []

    def num(v):
        return float(v) if v not in ("", "None", None) else float("nan")
    with open(path, newline="") as f:
        return [{k: num(r[k]) for k in ("step", "wall_s", "success_rate", "mean_time_over_tmin")}
                for r in csv.DictReader(f)]


# ----------------------------------------------------------------------------- the report
def first_reaching(rows: list[dict], rate: float) -> tuple[float, float]:
    for r in rows:
        if r["success_rate"] >= rate - 1e-9:
            return r["step"], r["wall_s"]
    return float("nan"), float("nan")


def report(out: Path, algos, seeds) -> dict:
    table = {}
    print(f"\n{'algorithm':<9}{'seed':>6}{'evals':>6}{'last':>6}{'best':>6}{'steps to 90%':>13}{'s to 90%':>9}"
          f"{'steps to 95%':>13}{'s to 95%':>9}{'steps/s':>9}{'T/T_min':>8}")
    for algo in algos:
        per_seed = {}
        for seed in seeds:
            rows = read_evals(out / f"{algo}-s{seed}" / "evals.csv")
            if not rows:
                continue
            s90, w90 = first_reaching(rows, 0.90)
            s95, w95 = first_reaching(rows, 0.95)
            best = max(r["success_rate"] for r in rows)
            rate = rows[-1]["step"] / rows[-1]["wall_s"]
            per_seed[seed] = {"rows": rows, "last": rows[-1]["success_rate"], "best": best, "steps_90": s90,
                              "wall_90": w90, "steps_95": s95, "wall_95": w95, "steps_per_s": rate,
                              "tmin_last": rows[-1]["mean_time_over_tmin"]}
            print(f"{algo:<9}{seed:>6}{len(rows):>6}{100 * rows[-1]['success_rate']:>5.0f}%{100 * best:>5.0f}%"
                  f"{s90:>13.0f}{w90:>9.0f}{s95:>13.0f}{w95:>9.0f}{rate:>9.0f}{rows[-1]['mean_time_over_tmin']:>8.2f}")
        if per_seed:
            for key in ("best", "steps_per_s"):
                v = [d[key] for d in per_seed.values()]
                print(f"{algo:<9} {key}: median {np.median(v):.3g}, range {min(v):.3g}-{max(v):.3g}")
        table[algo] = per_seed
    return table


def plot(table: dict, png: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for algo, per_seed in table.items():
        if not per_seed:
            continue
        n = min(len(v["rows"]) for v in per_seed.values())
        steps = np.array([r["step"] for r in next(iter(per_seed.values()))["rows"][:n]]) / 1000
        succ = np.array([[r["success_rate"] for r in v["rows"][:n]] for v in per_seed.values()]) * 100
        wall = np.array([[r["wall_s"] for r in v["rows"][:n]] for v in per_seed.values()])
        for ax, x in ((axes[0], steps), (axes[1], np.median(wall, axis=0))):
            line, = ax.plot(x, np.median(succ, axis=0), label=f"{algo} (median of {len(per_seed)} seeds)")
            ax.fill_between(x, succ.min(axis=0), succ.max(axis=0), alpha=0.2, color=line.get_color())
    axes[0].set_xlabel("env steps, all vehicles [thousands]")
    axes[1].set_xlabel("wall clock [s] (median over seeds)")
    for ax in axes:
        ax.set_ylabel("held-out success, thesis rules [%]")
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=100_000, help="env steps per job (all vehicles' decisions)")
    p.add_argument("--seeds", type=int, nargs="+", default=[41, 42])
    p.add_argument("--vehicles", type=int, default=16)
    p.add_argument("--algos", nargs="+", choices=ALGOS, default=list(ALGOS))
    p.add_argument("--eval-every", type=int, default=10_000)
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--out", default="runs/bench-learning")
    p.add_argument("--png", default=None, help="the figure (default OUT/learning.png)")
    p.add_argument("--report-only", action="store_true", help="only read the finished jobs under --out")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.report_only and "sb3-td3" in args.algos:
        try:
            import stable_baselines3  # noqa: F401
        except ImportError:
            print("bench_learning: sb3-td3 needs Stable-Baselines3: pip install -e '.[bench]'", file=sys.stderr)
            return 2
    scale = (f"{len(args.seeds)} seeds x {args.steps} env steps on sitl-run --lockstep --vehicles {args.vehicles}, "
             f"one job at a time; CPU: {cpu_model()}, {os.cpu_count()} cores")
    print(f"bench_learning: {scale}", flush=True)
    loads = {}
    if not args.report_only:
        for seed in args.seeds:
            for algo in args.algos:
                name = f"{algo}-s{seed}"
                loads[name] = os.getloadavg()[0]
                t0 = time.monotonic()
                if algo == "sb3-td3":
                    run_sb3(seed, args.steps, args.vehicles, args.eval_every, args.eval_episodes, out / name)
                else:
                    run_ours(algo, seed, args.steps, args.vehicles, args.eval_every, args.eval_episodes, out / name)
                print(f"bench_learning: {name} done in {time.monotonic() - t0:.0f} s (load before: {loads[name]:.2f})",
                      flush=True)
    table = report(out, args.algos, args.seeds)
    png = Path(args.png) if args.png else out / "learning.png"
    plot(table, png, f"Learning from scratch over MAVLink, {scale.split('; CPU')[0]} "
                     f"(median, min-max over seeds)\n{cpu_model()}, {os.cpu_count()} cores")
    summary = {"scale": scale, "loads": loads,
               "algos": {a: {s: {k: v for k, v in d.items() if k != "rows"} for s, d in t.items()} for a, t in table.items()}}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"\nwrote {png}, {out / 'summary.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
