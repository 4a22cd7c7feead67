"""Learner cost on this machine: the update before and after issue 23, side by side in one run.

    python bench/bench_ddpg.py [--presets td3 thesis] [--updates 200] [--threads 1 2]
                               [--old 76fecaf] [--stack 1 8] [--compile]

For each preset (agent/configs/ddpg_<name>.yaml) and torch thread count it fills a replay buffer
with random transitions of the observation size that preset flies with (the thesis's 12, the
default 24) and times, alternating between the two learners so that both see the same load,

* ``old``: the learner of commit ``--old`` (agent/ddpg.py before it became agent/learner/:
  one nn.Module per critic, torch's default Adam, one gather per replay column), loaded from git;
* ``new``: agent/learner/ (the twin critics one stacked network, fused Adam, one gather a batch,
  the critics' weights left out of the actor's backward, one lerp for the soft updates);

one update each (critic(s); the actor and the soft updates on the updates that have them, so a
TD3 update is the mean over its delay cycle; median over ``--updates`` cycles after a warm-up),
one exploring single-observation action, and the learning cost per env step at the preset's
schedule (act + update × gradient_steps / update_every; ``--utd`` adds the same at L2F's
1 update per 10 steps). ``--stack K …``: K seeds trained side by side in one learner (stacked
networks), the cost of one update round of all K and per seed. ``--compile``: the new learner's
networks through ``torch.compile`` (its compile time and its update). No link, no vehicle: the
pure learning cost. The CPU, the load average and torch's version head the output.
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from agent.learner.config import load_preset, read_preset
from agent.learner.ddpg import DDPG
from agent.mdp.observation import ObservationBuilder
from agent.mdp.task import load_task_config
from machine import cpu_model   # bench/machine.py

ACT_DIM = 3
ROOT = Path(__file__).resolve().parents[1]


def load_old_learner(commit: str):
    """agent/ddpg.py of ``commit`` as a module (its checkpoint import pointed at today's module)."""
    text = subprocess.run(["git", "-C", str(ROOT), "show", f"{commit}:agent/ddpg.py"], capture_output=True,
                          text=True, check=True).stdout
    text = text.replace("from agent import checkpoint\n", "from agent.learner import checkpoint\n")
    text = text.replace("from agent.checkpoint import CheckpointError", "from agent.learner.checkpoint import CheckpointError")
    path = Path(tempfile.mkdtemp(prefix="bench-ddpg-")) / "old_ddpg.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("old_ddpg", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["old_ddpg"] = module                    # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def filled(klass, cfg, obs_dim: int, **kw):
    """A learner of ``klass`` with 10,000 random transitions (the same for old and new) and warm optimizers."""
    agent = klass(obs_dim, ACT_DIM, cfg, **kw)
    rng = np.random.default_rng(0)
    for _ in range(max(10_000, cfg.batch_size)):
        o = rng.uniform(-1, 1, obs_dim).astype(np.float32)
        for buf in getattr(agent, "replays", [agent.replay]):
            buf.add(o, rng.uniform(-1, 1, ACT_DIM), float(rng.standard_normal()), o, False)
    for _ in range(20):                                  # warm-up (allocator, Adam state)
        agent.update()
    return agent


def cycle_time(agent, cycle: int) -> float:
    t0 = time.perf_counter()
    for _ in range(cycle):
        agent.update()
    return (time.perf_counter() - t0) / cycle


def act_time(agent, obs, n: int = 500) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        agent.act(obs, explore=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def side_by_side(agents: dict, cycle: int, n: int, blocks: int = 10) -> dict:
    """Median update time of each learner, measured in alternating blocks (the same load for all)."""
    times = {name: [] for name in agents}
    for _ in range(blocks):
        for name, agent in agents.items():
            times[name] += [cycle_time(agent, cycle) for _ in range(max(1, n // blocks))]
    return {name: statistics.median(t) for name, t in times.items()}


def bench_preset(preset: str, threads: int, n: int, old_module, utd: bool) -> list[dict]:
    cfg = load_preset(preset, {"agent": {"torch_threads": threads, "warmup_steps": 0}})
    obs_dim = ObservationBuilder(load_task_config(preset=read_preset(preset))).obs_dim
    agents = {"new": filled(DDPG, cfg, obs_dim, seed=0)}
    if old_module is not None:
        old_cfg = old_module.DDPGConfig(**{k: getattr(cfg, k) for k in old_module.DDPGConfig.__dataclass_fields__})
        agents["old"] = filled(old_module.DDPG, old_cfg, obs_dim, seed=0)
    torch.set_num_threads(threads)
    update = side_by_side(agents, cfg.policy_delay, n)
    obs = np.random.default_rng(1).uniform(-1, 1, obs_dim).astype(np.float32)
    rows = []
    for name, agent in agents.items():
        act = act_time(agent, obs)
        for ratio, label in [(cfg.gradient_steps / cfg.update_every, f"{cfg.gradient_steps}/{cfg.update_every}")] + \
                ([(0.1, "1/10")] if utd else []):
            rows.append({"preset": preset, "threads": threads, "learner": name, "obs": obs_dim,
                         "nets": "-".join(map(str, cfg.actor_hidden)), "batch": cfg.batch_size, "schedule": label,
                         "update_ms": update[name] * 1e3, "act_us": act * 1e6,
                         "per_env_step_ms": (act + update[name] * ratio) * 1e3})
    return rows


def bench_stack(preset: str, ks: list[int], n: int) -> list[dict]:
    cfg = load_preset(preset, {"agent": {"torch_threads": 1, "warmup_steps": 0}})
    obs_dim = ObservationBuilder(load_task_config(preset=read_preset(preset))).obs_dim
    agents = {k: filled(DDPG, cfg, obs_dim, seeds=list(range(k))) for k in ks}
    update = side_by_side(agents, cfg.policy_delay, n)
    return [{"K": k, "update_ms": update[k] * 1e3, "per_seed_ms": update[k] * 1e3 / k} for k in ks]


def bench_compile(preset: str, n: int) -> dict:
    cfg = load_preset(preset, {"agent": {"torch_threads": 1, "warmup_steps": 0}})
    obs_dim = ObservationBuilder(load_task_config(preset=read_preset(preset))).obs_dim
    eager = filled(DDPG, cfg, obs_dim, seed=0)
    compiled = filled(DDPG, cfg, obs_dim, seed=0)
    t0 = time.perf_counter()
    for name in ("actor", "critic", "actor_target", "critic_target"):
        setattr(compiled, name, torch.compile(getattr(compiled, name)))
    compiled._actor_opt = compiled._critic_opt = None    # the optimizers over the same parameters, made anew
    compiled._actor_opt = torch.optim.Adam(compiled.actor.parameters(), lr=cfg.actor_lr, fused=True)
    compiled._critic_opt = torch.optim.Adam(compiled.critic.parameters(), lr=cfg.critic_lr, fused=True)
    for _ in range(6):                                   # compiles forward and backward of both update kinds
        compiled.update()
    compile_s = time.perf_counter() - t0
    update = side_by_side({"eager": eager, "compiled": compiled}, cfg.policy_delay, n)
    return {"compile_s": compile_s, "eager_ms": update["eager"] * 1e3, "compiled_ms": update["compiled"] * 1e3}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", nargs="+", default=["td3", "thesis"])
    ap.add_argument("--updates", type=int, default=200)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--old", default="76fecaf", help="the commit whose agent/ddpg.py is 'old' ('' to skip)")
    ap.add_argument("--utd", action="store_true", help="also the learning cost per env step at 1 update per 10 steps")
    ap.add_argument("--stack", type=int, nargs="*", default=[], metavar="K", help="seeds side by side (td3)")
    ap.add_argument("--compile", action="store_true", help="measure torch.compile of the new learner's networks (td3)")
    args = ap.parse_args()
    load = os.getloadavg()
    print(f"CPU: {cpu_model()} ({os.cpu_count()} cores); load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; "
          f"torch {torch.__version__}; python {sys.version.split()[0]}")
    old = load_old_learner(args.old) if args.old else None
    rows = [r for t in args.threads for p in args.presets for r in bench_preset(p, t, args.updates, old, args.utd)]
    print(f"{'preset':<8} {'thr':>3} {'learner':<7} {'obs':>3} {'nets':>8} {'batch':>5} {'grad/env':>8} "
          f"{'update ms':>9} {'act+noise us':>12} {'learn ms/env step':>17} {'env steps/s':>11}")
    for r in rows:
        print(f"{r['preset']:<8} {r['threads']:>3} {r['learner']:<7} {r['obs']:>3} {r['nets']:>8} {r['batch']:>5} "
              f"{r['schedule']:>8} {r['update_ms']:>9.2f} {r['act_us']:>12.0f} {r['per_env_step_ms']:>17.3f} "
              f"{1e3 / r['per_env_step_ms']:>11.0f}")
    for r in rows:
        if r["learner"] == "new":
            o = next((x for x in rows if x["learner"] == "old" and x["preset"] == r["preset"]
                      and x["threads"] == r["threads"] and x["schedule"] == r["schedule"]), None)
            if o is not None:
                print(f"{r['preset']} ({r['threads']} thr, {r['schedule']}): new/old update x{r['update_ms'] / o['update_ms']:.2f}, "
                      f"act x{r['act_us'] / o['act_us']:.2f}, learning cost per env step x"
                      f"{r['per_env_step_ms'] / o['per_env_step_ms']:.2f}")
    if args.stack:
        print("seeds side by side (td3, 1 thread): K, one update of all K (ms), per seed (ms), per seed vs K=1")
        st = bench_stack("td3", args.stack, args.updates)
        for r in st:
            print(f"  K={r['K']:<3} {r['update_ms']:8.2f} {r['per_seed_ms']:8.2f}   x{r['per_seed_ms'] / st[0]['per_seed_ms']:.2f}")
    if args.compile:
        c = bench_compile("td3", args.updates)
        print(f"torch.compile (td3, 1 thread): compile {c['compile_s']:.0f} s; update eager {c['eager_ms']:.2f} ms, "
              f"compiled {c['compiled_ms']:.2f} ms (x{c['compiled_ms'] / c['eager_ms']:.2f}); pays after "
              + (f"{c['compile_s'] / ((c['eager_ms'] - c['compiled_ms']) / 1e3):.0f} updates"
                 if c['compiled_ms'] < c['eager_ms'] else "never"))


if __name__ == "__main__":
    main()
