"""Seeds side by side (agent/learner/ddpg.py ``seeds=``): K independent learners in one stacked learner.

What is guaranteed, and checked here bit for bit: a seed's data never reaches another seed (its
replay, its noise, its losses and gradients touch its own members only), and a seed starts from
the weights it has alone. What is not promised bit for bit: a seed's *training* alone and beside
others (a batched product of K members may round differently from one of 1), only closely.
"""
import dataclasses

import numpy as np
import torch

from agent.learner.config import DDPGConfig
from agent.learner.ddpg import DDPG
from agent.learner.make import from_checkpoint

CFG = dataclasses.replace(DDPGConfig(), algorithm="td3", actor_hidden=(16, 16), critic_hidden=(16, 16),
                          critic_action_layer="input", policy_delay=2, target_noise=0.2, batch_size=32,
                          replay_size=1000, caps_temporal=0.1, caps_spatial=0.1, noise="gaussian")


def rows(seed: int, n: int = 200, reward_shift: float = 0.0) -> dict:
    rng = np.random.default_rng(seed)
    o = rng.standard_normal((n, 4)).astype(np.float32)
    return {"obs": o, "act": rng.uniform(-1, 1, (n, 2)), "rew": rng.standard_normal(n) + reward_shift,
            "next_obs": rng.standard_normal((n, 4)).astype(np.float32), "done": (rng.random(n) < 0.1).astype(float),
            "discount": np.full(n, 0.99)}


def trained(seeds, data, updates=12) -> DDPG:
    agent = DDPG(4, 2, CFG, seeds=seeds)
    agent.observe_rows(data)
    agent.updates_owed = 0
    for _ in range(updates):
        agent.update()
    return agent


def seed_params(agent: DDPG, k: int) -> list[torch.Tensor]:
    nets = agent.networks(k)
    return [v for name in sorted(nets) for _, v in sorted(nets[name].items())]


def test_a_seeds_data_never_reaches_the_others():
    """Seed 1 given other rewards: seeds 0 and 2 end bit for bit as they would have, seed 1 not."""
    base = trained([41, 42, 43], [rows(1), rows(2), rows(3)])
    other = trained([41, 42, 43], [rows(1), rows(2, reward_shift=5.0), rows(3)])
    for k in (0, 2):
        assert all(torch.equal(a, b) for a, b in zip(seed_params(base, k), seed_params(other, k)))
        for opt in ("actor_opt", "critic_opt"):       # and so are their Adam moments
            mine, theirs = base.state_dict(k=k)[opt]["state"], other.state_dict(k=k)[opt]["state"]
            assert all(torch.equal(mine[i]["exp_avg_sq"], theirs[i]["exp_avg_sq"]) for i in mine)
    assert not all(torch.equal(a, b) for a, b in zip(seed_params(base, 1), seed_params(other, 1)))
    # exploring, a seed's rows get their own noise: seeds 0 and 2 act the same whatever seed 1 sees
    obs = np.random.default_rng(9).standard_normal((3, 5, 4)).astype(np.float32)
    greedy = base.act_batch(obs, explore=False)
    a1 = base.act_batch(obs)
    a2 = other.act_batch(np.concatenate([obs[:1], obs[1:2] * 3, obs[2:]]))
    for k in (0, 2):
        np.testing.assert_array_equal(a1[k], a2[k])
        assert not np.array_equal(a1[k], greedy[k])                    # noisy
    assert not np.array_equal(a1[0] - greedy[0], a1[2] - greedy[2])     # each seed its own stream


def test_a_seed_starts_alone_as_beside_others_and_trains_closely_alike():
    alone = DDPG(4, 2, CFG, seeds=[42])
    beside = DDPG(4, 2, CFG, seeds=[41, 42, 43])
    assert all(torch.equal(a, b) for a, b in zip(seed_params(alone, 0), seed_params(beside, 1)))
    assert DDPG(4, 2, CFG, seed=42).networks()["critic2"]["out.bias"].equal(alone.networks()["critic2"]["out.bias"])
    a = trained([42], [rows(2)])
    b = trained([41, 42, 43], [rows(1), rows(2), rows(3)])
    for x, y in zip(seed_params(a, 0), seed_params(b, 1)):
        torch.testing.assert_close(x, y, rtol=1e-4, atol=1e-5)


def test_each_seed_has_its_own_checkpoint_and_a_stack_resumes_from_them(tmp_path):
    stack = trained([41, 42], [rows(1), rows(2)])
    for k in range(2):
        stack.save(tmp_path / f"seed{k}.pt", include_replay=True, k=k)
    one, _ = from_checkpoint(tmp_path / "seed1.pt")          # one seed of the stack, alone
    assert one.seeds == [42] and len(one.replay) == 200 and one.updates == stack.updates
    assert all(torch.equal(a, b) for a, b in zip(seed_params(one, 0), seed_params(stack, 1)))
    resumed = DDPG(4, 2, CFG, seeds=[41, 42])
    for k in range(2):
        resumed.load(tmp_path / f"seed{k}.pt", k=k)
    resumed.updates_owed = stack.updates_owed = 0
    for _ in range(4):
        stack.update(), resumed.update()
    for k in range(2):                                         # the same next updates: weights, Adam, RNGs, replay
        assert all(torch.equal(a, b) for a, b in zip(seed_params(stack, k), seed_params(resumed, k)))
