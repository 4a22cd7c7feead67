"""Train Stable-Baselines3's TD3 on the registered environment against a `sitl-run` you started.

    sitl-run --lockstep &                               # the vehicle on UDP 127.0.0.1:14550
    python examples/train_sb3.py --steps 5000           # or: --udp PORT --steps N --max-seconds S

``quadsitl/Goto-v0`` is a gymnasium environment (agent/vehicles/envs.py): ``gymnasium.make`` connects to the
vehicle, ``training=True`` gives the task's training part (exploring starts, some in motion,
training's rules and reward). SB3 takes it as any gymnasium environment. When the step budget
(or ``--max-seconds`` of wall clock) is spent, the learned policy flies ``--eval-episodes``
held-out starts under the thesis rules (10 m away, at rest), and the script prints how they ended.
A few thousand steps teach little: learning the task takes ~150k (docs/learning.md); this shows
the loop. ``pip install stable-baselines3`` first (the ``test`` and ``bench`` extras have it).
"""
from __future__ import annotations

import argparse
import sys
import time

import gymnasium as gym
import numpy as np

import agent.vehicles.envs  # noqa: F401  (registers quadsitl/Goto-v0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--udp", default="14550", help="the vehicle: PORT or HOST:PORT (default 14550)")
    ap.add_argument("--steps", type=int, default=5000, help="env steps (agent decisions) to train (default 5000)")
    ap.add_argument("--max-seconds", type=float, default=300.0, help="stop training after this wall time (default 300)")
    ap.add_argument("--eval-episodes", type=int, default=5, help="held-out episodes flown after training (default 5)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--save", metavar="PATH", help="save the SB3 model there (.zip)")
    args = ap.parse_args(argv)
    try:
        from stable_baselines3 import TD3
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.noise import NormalActionNoise
    except ImportError:
        sys.exit("train_sb3: needs Stable-Baselines3: pip install stable-baselines3")

    class WallClock(BaseCallback):
        """Stop learning once ``limit_s`` of wall clock have passed."""

        def __init__(self, limit_s: float):
            super().__init__()
            self.deadline = time.monotonic() + limit_s

        def _on_step(self) -> bool:
            return time.monotonic() < self.deadline

    env = gym.make("quadsitl/Goto-v0", udp=args.udp, training=True)
    model = TD3("MlpPolicy", env, learning_rate=1e-3, buffer_size=200_000, batch_size=256,
                learning_starts=min(1000, args.steps // 2), gamma=0.99,
                action_noise=NormalActionNoise(np.zeros(3), 0.15 * np.ones(3)),
                policy_kwargs={"net_arch": [64, 64]}, seed=args.seed, verbose=0)
    t0 = time.monotonic()
    model.learn(total_timesteps=args.steps, callback=WallClock(args.max_seconds))
    trained_s = time.monotonic() - t0
    print(f"TD3 trained {model.num_timesteps} steps in {trained_s:.1f} s "
          f"({model.num_timesteps / trained_s:.0f} steps/s, {len(model.ep_info_buffer)} recent episodes)")
    if args.save:
        model.save(args.save)
        print(f"saved {args.save}")
    env.close()

    # evaluation: the thesis task on held-out starts, the policy without exploration noise
    evaluation = gym.make("quadsitl/Goto-v0", udp=args.udp)
    outcomes = []
    for k in range(args.eval_episodes):
        obs, _ = evaluation.reset(seed=10_000 + args.seed * 1000 + k)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = evaluation.step(action)
            done = terminated or truncated
        outcomes.append(info)
        t_min = f", T_min {info['T_min']:.2f} s" if "T_min" in info else ""
        print(f"episode {k + 1}: {info['reason']}, {info['t']:.2f} s, final distance {info['distance']:.2f} m{t_min}")
    evaluation.close()
    wins = sum(info["success"] for info in outcomes)
    print(f"evaluation: {wins} of {len(outcomes)} held-out episodes reached the target")
    return 0


if __name__ == "__main__":
    sys.exit(main())
