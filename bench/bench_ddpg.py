"""Learner cost on this machine: update and actor-inference cost of the presets, side by side.

    python bench/bench_ddpg.py [--presets thesis fast td3] [--updates 200] [--threads 1 2]

For each preset (agent/configs/ddpg_<name>.yaml) and torch thread count it fills a replay buffer
with random transitions of the observation size that preset flies with (the thesis's 12, the
default 24), then times

* one update (critic(s); the actor and the soft updates on the updates that have them, so a TD3
  update is the mean over its delay cycle; median of --updates, after a warm-up),
* one single-observation action, greedy and exploring (median of 2,000),
* the learning cost per env step: act + update × gradient_steps / update_every,

and prints the ratios against the first preset. No link, no vehicle: the pure learning cost.
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from agent.learner.config import load_preset, read_preset
from agent.learner.ddpg import DDPG
from agent.observation import ObservationBuilder
from agent.task import load_task_config

ACT_DIM = 3


def median_time(fn, n: int) -> float:
    """Median seconds of ``fn()`` over ``n`` calls."""
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench(preset: str, threads: int, n_updates: int) -> dict:
    cfg = load_preset(preset, {"agent": {"torch_threads": threads, "warmup_steps": 0}})
    OBS_DIM = ObservationBuilder(load_task_config(preset=read_preset(preset))).obs_dim
    agent = DDPG(OBS_DIM, ACT_DIM, cfg, seed=0)
    rng = np.random.default_rng(0)
    for _ in range(max(10_000, cfg.batch_size)):
        o = rng.uniform(-1, 1, OBS_DIM).astype(np.float32)
        agent.replay.add(o, rng.uniform(-1, 1, ACT_DIM), float(rng.standard_normal()), o, False)
    for _ in range(20):                                         # warm-up (allocator, Adam state)
        agent.update()
    cycle = cfg.policy_delay                                    # TD3: critic-only and actor updates alternate
    update_s = median_time(lambda: [agent.update() for _ in range(cycle)], n_updates) / cycle
    obs = rng.uniform(-1, 1, OBS_DIM).astype(np.float32)
    greedy_s = median_time(lambda: agent.act(obs, explore=False), 2000)
    explore_s = median_time(lambda: agent.act(obs, explore=True), 2000)
    per_step = explore_s + update_s * cfg.gradient_steps / cfg.update_every
    return {"preset": preset, "threads": threads, "obs": OBS_DIM, "nets": f"{'-'.join(map(str, cfg.actor_hidden))}",
            "batch": cfg.batch_size, "schedule": f"{cfg.gradient_steps}/{cfg.update_every}",
            "update_ms": update_s * 1e3, "act_us": greedy_s * 1e6, "act_explore_us": explore_s * 1e6,
            "per_env_step_ms": per_step * 1e3}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", nargs="+", default=["thesis", "fast", "td3"])
    ap.add_argument("--updates", type=int, default=200)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()
    rows = [bench(p, t, args.updates) for t in args.threads for p in args.presets]
    print(f"torch {torch.__version__}, {torch.get_num_interop_threads()} interop threads; act {ACT_DIM}")
    head = f"{'preset':<8} {'thr':>3} {'obs':>3} {'nets':>8} {'batch':>5} {'grad/env':>8} {'update ms':>9} " \
           f"{'act us':>7} {'act+noise us':>12} {'learn ms/env step':>17} {'env steps/s':>11}"
    print(head)
    for r in rows:
        print(f"{r['preset']:<8} {r['threads']:>3} {r['obs']:>3} {r['nets']:>8} {r['batch']:>5} {r['schedule']:>8} "
              f"{r['update_ms']:>9.2f} {r['act_us']:>7.0f} {r['act_explore_us']:>12.0f} "
              f"{r['per_env_step_ms']:>17.2f} {1e3 / r['per_env_step_ms']:>11.0f}")
    base = rows[0]
    for r in rows[1:]:
        print(f"{r['preset']} ({r['threads']} thr) vs {base['preset']} ({base['threads']} thr): "
              f"update x{r['update_ms'] / base['update_ms']:.2f}, act x{r['act_us'] / base['act_us']:.2f}, "
              f"learning cost per env step x{r['per_env_step_ms'] / base['per_env_step_ms']:.2f}")


if __name__ == "__main__":
    main()
