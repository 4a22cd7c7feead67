"""Learning from scratch, side by side: our defaults vs Stable-Baselines3 SAC and TD3 on the same env.

    pip install -e '.[bench]'            # Stable-Baselines3, for the sb3-* jobs
    python bench/bench_learning.py [--steps 300000] [--seeds 1 2 3] [--algos ours sb3-sac sb3-td3]
                                   [--eval-every 10000] [--eval-episodes 20] [--jobs 2] [--out runs/bench-learning]

Every (algorithm, seed) is one job with its own `sitl-run --lockstep` vehicles on free loopback
ports, all over the real MAVLink link:

* ``ours``: ``agent-train --udp P --steps N --seed S`` with no other option (the defaults:
  the td3 preset on the task's ``train:`` part), its held-out evaluations read from evals.csv;
* ``sb3-sac`` / ``sb3-td3``: SB3's SAC / TD3 on the very same ``SitlEnv`` in training mode (same
  exploring starts, rules, reward, action repeat and moment scale), the same net sizes (64-64),
  batch 256, one gradient step per env step, 1,000 warm-up steps; every ``--eval-every`` env
  steps its deterministic policy flies the same held-out starts under the thesis rules as
  agent-train's evaluations (a second vehicle, so the training episode in flight is untouched).

Prints, per job and per algorithm (median and range over seeds): held-out success after each
evaluation, env steps and wall time to the first evaluation at ≥ 90 % and ≥ 95 %, final
success and mean completion time / T_min; draws ``learning.png`` (success vs env steps and vs
wall time, median line, min-max band over seeds). Jobs run ``--jobs`` at a time: wall times
are comparable only between jobs that ran at the same time on the same machine (one run).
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

HERE = Path(__file__).resolve().parent
ALGOS = ("ours", "sb3-sac", "sb3-td3")


def start_vehicle(port: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "sitl.cli", "--lockstep", "--port", str(port), "--no-record"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def free_port() -> int:
    import socket
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ----------------------------------------------------------------------------- one job (child process)
def run_sb3(algo: str, seed: int, steps: int, eval_every: int, eval_episodes: int, out: Path) -> None:
    """SB3 on SitlEnv (training mode) with held-out evaluations on a second vehicle; evals.csv in ``out``."""
    import torch
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    from agent import evaluate
    from agent.env import SitlEnv
    from agent.link import Link
    from agent.task import load_task_config

    torch.set_num_threads(1)
    ports = [free_port(), free_port()]
    procs = [start_vehicle(p) for p in ports]
    try:
        task = load_task_config()
        train_link, eval_link = (Link(p, connect_timeout_s=30.0) for p in ports)
        train_link.connect()
        eval_link.connect()
        env = SitlEnv(train_link, task, compute_t_min=False, training=True)
        env.reset(seed=seed)
        eval_env = SitlEnv(eval_link, task, compute_t_min=True, training=False)
        eval_env.obs_builder = env.obs_builder       # the same features (fixed scaling: no statistics to share)
        starts = evaluate.heldout_starts(task, eval_episodes, seed)
        common = dict(policy_kwargs={"net_arch": [64, 64]}, batch_size=256, buffer_size=1_000_000,
                      learning_starts=1000, gamma=0.99, train_freq=1, gradient_steps=1, seed=seed, verbose=0,
                      device="cpu")
        if algo == "sb3-sac":
            model = SAC("MlpPolicy", env, learning_rate=1e-3, **common)
        else:
            model = TD3("MlpPolicy", env, learning_rate=1e-3,
                        action_noise=NormalActionNoise(np.zeros(3), 0.1 * np.ones(3)), **common)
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
                    policy = lambda obs, _e: self.model.predict(obs, deterministic=True)[0]   # noqa: E731
                    results = [evaluate.run_episode(eval_env, policy, s) for s in starts]
                    s = evaluate.summarize(results, task)
                    rows.append({"step": self.num_timesteps, "wall_s": time.monotonic() - t0,
                                 "success_rate": s["success_rate"],
                                 "mean_time_over_tmin": s["time_over_tmin"]["mean"]})
                    write_evals(out / "evals.csv", rows)
                return True

        model.learn(total_timesteps=steps, callback=Evaluate())
    finally:
        for p in procs:
            p.terminate()
            p.wait(10)


def run_ours(seed: int, steps: int, eval_every: int, eval_episodes: int, out: Path) -> None:
    """agent-train with its defaults (plus the evaluation cadence of this bench)."""
    port = free_port()
    proc = start_vehicle(port)
    try:
        r = subprocess.run([sys.executable, "-m", "agent.train", "--udp", str(port), "--steps", str(steps),
                            "--seed", str(seed), "--out", str(out), "--eval-every", str(eval_every),
                            "--eval-episodes", str(eval_episodes), "--progress-every", "60"],
                           stdout=subprocess.DEVNULL, stderr=open(out.parent / f"{out.name}.log", "w"))
        if r.returncode != 0:
            raise SystemExit(f"agent-train failed for seed {seed} (see {out.parent / (out.name + '.log')})")
    finally:
        proc.terminate()
        proc.wait(10)


def write_evals(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["step", "wall_s", "success_rate", "mean_time_over_tmin"],
                           extrasaction="ignore")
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


def at_step(rows: list[dict], step: float) -> float:
    """Success of the last evaluation at or before ``step`` (NaN if none)."""
    before = [r["success_rate"] for r in rows if r["step"] <= step + 1e-9]
    return before[-1] if before else float("nan")


def report(out: Path, algos, seeds) -> dict:
    table = {}
    finals = [read_evals(out / f"{a}-s{s}" / "evals.csv") for a in algos for s in seeds]
    common = min((rows[-1]["step"] for rows in finals if rows), default=float("nan"))
    print(f"\n{'algorithm':<10}{'seed':>6}{'evals':>7}{'final success':>15}{'best':>7}"
          f"{'steps to 90%':>14}{'time to 90%':>13}{'steps to 95%':>14}{'time to 95%':>13}{'T/T_min':>9}"
          f"{f'at {common:.0f}':>12}")
    for algo in algos:
        per_seed = {}
        for seed in seeds:
            rows = read_evals(out / f"{algo}-s{seed}" / "evals.csv")
            if not rows:
                continue
            s90, w90 = first_reaching(rows, 0.90)
            s95, w95 = first_reaching(rows, 0.95)
            best = max(r["success_rate"] for r in rows)
            per_seed[seed] = {"rows": rows, "final": rows[-1]["success_rate"], "best": best,
                              "at_common_step": at_step(rows, common), "common_step": common,
                              "steps_90": s90, "wall_90": w90, "steps_95": s95, "wall_95": w95,
                              "tmin_final": rows[-1]["mean_time_over_tmin"]}
            print(f"{algo:<10}{seed:>6}{len(rows):>7}{100 * rows[-1]['success_rate']:>14.0f}%{100 * best:>6.0f}%"
                  f"{s90:>14.0f}{w90:>12.0f}s{s95:>14.0f}{w95:>12.0f}s{rows[-1]['mean_time_over_tmin']:>9.2f}"
                  f"{100 * at_step(rows, common):>11.0f}%")
        table[algo] = per_seed
    return table


def plot(table: dict, png: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for algo, per_seed in table.items():
        if not per_seed:
            continue
        n = min(len(v["rows"]) for v in per_seed.values())
        steps = np.array([r["step"] for r in next(iter(per_seed.values()))["rows"][:n]])
        succ = np.array([[r["success_rate"] for r in v["rows"][:n]] for v in per_seed.values()]) * 100
        wall = np.array([[r["wall_s"] for r in v["rows"][:n]] for v in per_seed.values()]) / 60
        for ax, x in ((axes[0], steps), (axes[1], np.median(wall, axis=0))):
            line, = ax.plot(x, np.median(succ, axis=0), label=f"{algo} (median of {len(per_seed)})")
            ax.fill_between(x, succ.min(axis=0), succ.max(axis=0), alpha=0.2, color=line.get_color())
    axes[0].set_xlabel("env steps (agent decisions)")
    axes[1].set_xlabel("wall time [min] (median over seeds)")
    for ax in axes:
        ax.set_ylabel("held-out success, thesis rules [%]")
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right")
    fig.suptitle("Learning from scratch on SitlEnv over MAVLink (median, min-max band over seeds)")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=300_000)
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--algos", nargs="+", choices=ALGOS, default=list(ALGOS))
    p.add_argument("--eval-every", type=int, default=10_000)
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--jobs", type=int, default=2, help="jobs at a time (each uses about one core)")
    p.add_argument("--out", default="runs/bench-learning")
    p.add_argument("--report-only", action="store_true", help="only read the finished jobs under --out")
    p.add_argument("--job", nargs=2, metavar=("ALGO", "SEED"), help=argparse.SUPPRESS)   # a child process
    args = p.parse_args(argv)
    out = Path(args.out)
    if args.job:
        algo, seed = args.job[0], int(args.job[1])
        job_out = out / f"{algo}-s{seed}"
        if algo == "ours":
            run_ours(seed, args.steps, args.eval_every, args.eval_episodes, job_out)
        else:
            run_sb3(algo, seed, args.steps, args.eval_every, args.eval_episodes, job_out)
        return 0
    out.mkdir(parents=True, exist_ok=True)
    if not args.report_only and any(a.startswith("sb3") for a in args.algos):
        try:
            import stable_baselines3  # noqa: F401
        except ImportError:
            print("bench_learning: the sb3-* jobs need Stable-Baselines3: pip install -e '.[bench]'", file=sys.stderr)
            return 2
    if not args.report_only:
        pending = [(a, s) for s in args.seeds for a in args.algos]
        running: list[tuple[subprocess.Popen, str]] = []
        print(f"bench_learning: {len(pending)} jobs, {args.jobs} at a time, {args.steps} env steps each; "
              f"CPU: {cpu_model()}", flush=True)
        while pending or running:
            while pending and len(running) < args.jobs:
                a, s = pending.pop(0)
                cmd = [sys.executable, str(Path(__file__).resolve()), "--job", a, str(s), "--steps", str(args.steps),
                       "--eval-every", str(args.eval_every), "--eval-episodes", str(args.eval_episodes), "--out", str(out)]
                running.append((subprocess.Popen(cmd, env=dict(os.environ, PYTHONUNBUFFERED="1")), f"{a}-s{s}"))
            time.sleep(2.0)
            for proc, name in list(running):
                if proc.poll() is not None:
                    running.remove((proc, name))
                    print(f"bench_learning: {name} finished (exit {proc.returncode})", flush=True)
    table = report(out, args.algos, args.seeds)
    plot(table, out / "learning.png")
    (out / "summary.json").write_text(json.dumps({a: {s: {k: v for k, v in d.items() if k != "rows"}
                                                      for s, d in t.items()} for a, t in table.items()}, indent=2))
    print(f"\nwrote {out / 'learning.png'}, {out / 'summary.json'}")
    return 0


def cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip() + f", {os.cpu_count()} cores"
    except OSError:
        pass
    return "unknown"


if __name__ == "__main__":
    sys.exit(main())
