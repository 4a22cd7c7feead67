"""Learning from demonstrations, agent/learner/demos.py beside the learner (DDPGfD, Vecerik et al. 2017; Nair et al. 2018; TD3+BC)."""
import copy
import dataclasses

import numpy as np
import pytest
import torch

from agent.learner.config import DDPGConfig, load_preset
from agent.learner.demos import DemoDDPG as DDPG, demo_bc_loss
from agent.learner.make import from_checkpoint, learner_class
from agent.learner.replay import ReplayBuffer
from sitl.config import ConfigError

SMALL = dataclasses.replace(DDPGConfig(), actor_hidden=(32, 32), critic_hidden=(32, 32), replay_size=4000,
                            batch_size=64)


def add_rows(target, n, demo, rng, obs_dim=4, act_dim=2):
    """``n`` random transitions into an agent (observe) or a ReplayBuffer (add)."""
    for _ in range(n):
        o = rng.standard_normal(obs_dim).astype(np.float32)
        a = rng.uniform(-1, 1, act_dim)
        args = (o, a, float(rng.standard_normal()), rng.standard_normal(obs_dim).astype(np.float32), False, demo)
        (target.observe if isinstance(target, DDPG) else target.add)(*args)


class HandCritic(torch.nn.Module):
    """Q(s, a) = −scale · ‖a − s[:2]‖²: the best action in s is s[:2] (a hand-built critic, one of
    it a seed: [K, 1, B] for [K, B, ·] inputs, [1, B] for [B, ·], as agent.learner.networks.Critics)."""

    def __init__(self):
        super().__init__()
        self.scale = torch.nn.Parameter(torch.ones(()))

    def forward(self, obs, act, detach=False, first=False):
        scale = self.scale.detach() if detach else self.scale
        return (-scale * torch.sum((act - obs[..., :2]) ** 2, dim=-1)).unsqueeze(-2)


# --- config ------------------------------------------------------------------------------------
def test_new_keys_default_off_in_both_presets_and_are_validated():
    for name in ("thesis", "fast", "td3"):
        c = load_preset(name)
        assert learner_class(c) is not DDPG                             # the plain learner: no extension
        assert (c.demo_fraction, c.pretrain_updates, c.bc_weight, c.bc_decay_updates, c.actor_delay_updates) == \
            (0.0, 0, 0.0, 0, 0)
    assert load_preset("thesis") == DDPGConfig()
    for key, bad in (("demo_fraction", 1.5), ("demo_fraction", -0.1), ("bc_weight", -1.0), ("pretrain_lr", 0.0),
                     ("pretrain_updates", -1), ("bc_decay_updates", -5), ("actor_delay_updates", -1)):
        with pytest.raises(ConfigError, match=f"agent.{key}"):
            load_preset("fast", {"agent": {key: bad}})
    with pytest.raises(ConfigError, match="agent.bc_q_filter: must be true or false"):
        load_preset("fast", {"agent": {"bc_q_filter": "yes"}})


# --- replay: the is_demo column ------------------------------------------------------------------
def test_is_demo_flag_and_demo_action_are_stored_overwritten_and_sampled():
    buf = ReplayBuffer(obs_dim=1, act_dim=1, capacity=6)
    for i in range(4):
        buf.add([i], [0.5], float(i), [i], False, demo=i % 2 == 1, demo_act=[-0.25] if i == 3 else None)
    assert buf.is_demo[:4].tolist() == [False, True, False, True]
    assert buf.demo_act[:4, 0].tolist() == [0.5, 0.5, 0.5, -0.25]      # default: the executed action
    assert buf.demo_rows.tolist() == [1, 3]
    for i in range(4, 8):                                              # the ring overwrites rows 0 and 1
        buf.add([i], [0.0], float(i), [i], False)
    assert buf.demo_rows.tolist() == [3]
    obs, act, rew, next_obs, done, discount, is_demo, demo_act, _ = buf.rows(buf.sample_indices(500, np.random.default_rng(0)))
    assert np.array_equal(is_demo, rew == 3.0) and is_demo.any()     # the flag travels with its row
    assert np.all(demo_act[is_demo] == -0.25)


def test_is_demo_round_trips_through_a_checkpoint(tmp_path):
    agent = DDPG(4, 2, SMALL, seed=0)
    rng = np.random.default_rng(1)
    add_rows(agent, 30, True, rng)
    add_rows(agent, 50, False, rng)
    agent.observe(np.zeros(4, np.float32), [0.9, 0.9], 0.0, np.zeros(4, np.float32), True, demo=True,
                  demo_action=[0.1, -0.2])
    agent.save(tmp_path / "a.pt", include_replay=True)
    clone, _ = from_checkpoint(tmp_path / "a.pt")
    assert clone.replay.demo_rows.tolist() == list(range(30)) + [80]
    np.testing.assert_array_equal(clone.replay.demo_act[:81], agent.replay.demo_act[:81])
    np.testing.assert_allclose(clone.replay.demo_act[80], [0.1, -0.2], rtol=1e-6)
    np.testing.assert_allclose(clone.replay.act[80], [0.9, 0.9], rtol=1e-6)      # the executed action, apart


def test_demo_fraction_is_respected_and_the_rest_is_uniform_over_the_other_rows():
    buf = ReplayBuffer(obs_dim=1, act_dim=1, capacity=2000)
    rng = np.random.default_rng(0)
    demo_pattern = rng.random(600) < 0.2                                 # demo rows scattered among the others
    for i, d in enumerate(demo_pattern):
        buf.add([i], [0.0], float(i), [i], False, demo=bool(d))
    n_demo = int(demo_pattern.sum())
    counts = np.zeros(600)
    for _ in range(400):
        idx = buf.sample_indices(256, rng, demo_fraction=0.25)
        assert idx.shape == (256,)
        assert demo_pattern[idx[:64]].all() and not demo_pattern[idx[64:]].any()   # exactly 64 = 0.25 * 256
        counts += np.bincount(idx, minlength=600)
    # every row of each kind is drawn, at its kind's uniform rate (400*64/n_demo, 400*192/n_other)
    for mask, per_batch in ((demo_pattern, 64), (~demo_pattern, 192)):
        expected = 400 * per_batch / mask.sum()
        assert counts[mask].min() > 0
        assert counts[mask].mean() == pytest.approx(expected)
        assert counts[mask].std() < 0.2 * expected                     # Poisson: sqrt(expected) ≈ 0.1-0.2 of it
    # No demo rows, or demo_fraction 0: uniform, the very draw the plain buffer made before demos existed.
    r1, r2 = np.random.default_rng(5), np.random.default_rng(5)
    np.testing.assert_array_equal(buf.sample_indices(64, r1), r2.integers(0, 600, size=64))
    # Only demo rows (right after seeding): the whole batch is demo.
    only = ReplayBuffer(1, 1, 10)
    for i in range(5):
        only.add([i], [0.0], 0.0, [i], False, demo=True)
    assert only.sample_indices(32, rng, 0.25).max() < 5
    assert n_demo > 50


# --- pretrain() ----------------------------------------------------------------------------------
def test_pretrain_clones_a_linear_controller_and_fits_the_critic():
    # Demonstrator: a = K s (|a| <= 0.6 on s in [-1, 1]^4); the executed action is offset by +0.5 (a
    # stand-in for exploration noise), so cloning the executed action instead would leave MSE 0.25.
    K = np.array([[0.3, -0.2, 0.1, 0.0], [0.0, 0.25, -0.3, 0.05]])
    cfg = dataclasses.replace(SMALL, pretrain_updates=1500, critic_lr=3e-3, gamma=0.0)
    agent = DDPG(4, 2, cfg, seed=0)
    rng = np.random.default_rng(0)
    reward = lambda s, a: -float(np.sum((a - K @ s) ** 2))               # one-step task: best action K s
    for demo, n in ((True, 1000), (False, 1000)):
        for _ in range(n):
            s = rng.uniform(-1, 1, 4).astype(np.float32)
            a = np.clip(K @ s + 0.5, -1, 1) if demo else rng.uniform(-1, 1, 2)
            agent.observe(s, a, reward(s, a), s, True, demo=demo, demo_action=K @ s if demo else None)
    with pytest.raises(ValueError, match="no demonstration rows"):
        DDPG(4, 2, cfg).pretrain(10)
    test_s = rng.uniform(-1, 1, (300, 4)).astype(np.float32)
    mse = lambda: float(np.mean((agent.actor(torch.from_numpy(test_s)).detach().numpy() - test_s @ K.T) ** 2))
    mse0 = mse()
    out = agent.pretrain()
    assert set(out) == {"bc_loss", "critic_loss"} and out["bc_loss"] < 1e-3
    assert mse0 > 0.02 and mse() < 1e-3
    # the critic ranks the demonstrator's action above one 0.5 away (true Q gap: 0.5 per row)
    s_t, best = torch.from_numpy(test_s), torch.from_numpy((test_s @ K.T).astype(np.float32))
    with torch.no_grad():
        gap = (agent.critic(s_t, best) - agent.critic(s_t, (best + 0.5).clamp(-1, 1))).mean().item()
    assert 0.25 < gap < 0.75
    # targets are hard copies; DDPG's own counters untouched, the BC phase recorded
    for net in ("actor", "critic"):
        for p, q in zip(getattr(agent, net).parameters(), getattr(agent, net + "_target").parameters()):
            assert torch.equal(p, q)
    assert (agent.updates, agent.pretrain_steps, agent.rl_start_update) == (0, 1500, 0)


# --- the Q-filtered BC term --------------------------------------------------------------------
def test_q_filter_clones_exactly_where_the_critic_prefers_the_demo_action():
    critic = HandCritic()
    obs = torch.tensor([[0.0, 0.0], [0.5, 0.5], [0.0, 0.0], [1.0, -1.0], [0.2, 0.2]])
    a_demo = torch.tensor([[0.1, 0.0], [0.9, 0.9], [0.0, 0.0], [1.0, -1.0], [0.2, 0.2]])
    a_pi = torch.tensor([[0.5, 0.5], [0.5, 0.6], [0.3, 0.0], [0.0, 0.0], [0.9, 0.9]], requires_grad=True)
    is_demo = torch.tensor([True, True, True, True, False])
    # Q(s, a) = −‖a − s‖²: demo better in rows 0, 2, 3; the policy in row 1; row 4 is no demo row.
    with torch.no_grad():
        q_demo, q_pi = critic(obs, a_demo)[0], critic(obs, a_pi)[0]
    bc, cloned = demo_bc_loss(a_pi, a_demo, is_demo, q_demo, q_pi)
    assert cloned.tolist() == [True, False, True, True, False]
    expected = (np.mean([0.4 ** 2, 0.5 ** 2]) + np.mean([0.3 ** 2, 0.0]) + np.mean([1.0, 1.0])) / 4   # / N_D
    assert bc.item() == pytest.approx(expected)
    bc.backward()
    assert a_pi.grad[[1, 4]].abs().sum() == 0 and a_pi.grad[[0, 2, 3]].abs().sum() > 0
    no_filter, all_demo = demo_bc_loss(a_pi, a_demo, is_demo)
    assert all_demo.tolist() == is_demo.tolist() and no_filter.item() > bc.item()


def test_update_applies_the_q_filter_of_its_own_critic_to_its_batch():
    cfg = dataclasses.replace(SMALL, bc_weight=1.0, demo_fraction=0.5, batch_size=128)
    agent = DDPG(4, 2, cfg, seed=0)
    add_rows(agent, 300, True, np.random.default_rng(0))
    add_rows(agent, 300, False, np.random.default_rng(1))
    agent.critic, agent.critic_target = HandCritic(), HandCritic().requires_grad_(False)
    agent.critic_opt = torch.optim.Adam(agent.critic.parameters(), lr=0.0)      # hold the hand critic fixed
    idx = agent.replay.sample_indices(128, copy.deepcopy(agent.rngs["replay"]), 0.5)   # the batch update() draws
    obs, _, _, _, _, _, is_demo, demo_act, _ = (torch.from_numpy(x) for x in agent.replay.rows(idx))
    with torch.no_grad():
        q_pi = agent.critic(obs, agent.actor(obs))
        prefer_demo = agent.critic(obs, demo_act) > q_pi
    expected = (prefer_demo & is_demo).sum().item() / is_demo.sum().item()
    logs = agent.update()
    assert is_demo.sum() == 64 and 0.2 < expected < 0.95                # a batch where the filter has work to do
    assert float(logs["bc_cloned"]) == pytest.approx(expected) and float(logs["bc_weight"]) == 1.0
    assert float(logs["actor_loss"]) == pytest.approx(-q_pi.mean().item(), rel=1e-5)      # still −mean Q(s, μ(s))


# --- schedule: actor delay, λ_BC decay -----------------------------------------------------------
def test_actor_delay_then_bc_weight_decays_linearly_to_zero_from_pretrain():
    cfg = dataclasses.replace(SMALL, bc_weight=2.0, bc_decay_updates=10, actor_delay_updates=3, demo_fraction=0.25,
                              batch_size=16)
    agent = DDPG(4, 2, cfg, seed=0)
    add_rows(agent, 100, True, np.random.default_rng(0))
    add_rows(agent, 100, False, np.random.default_rng(1))
    for _ in range(5):
        agent.update()                                   # updates before pretrain() do not count
    agent.pretrain(2)
    assert agent.rl_start_update == 5 and agent.current_bc_weight == 2.0
    weights = []
    for k in range(16):
        before = [p.clone() for p in agent.actor.parameters()]
        critic_before = agent.critic.hidden[0].weight.clone()
        logs = agent.update()
        moved = any(not torch.equal(p, q) for p, q in zip(before, agent.actor.parameters()))
        assert not torch.equal(critic_before, agent.critic.hidden[0].weight)    # the critic always learns
        assert moved == (k >= 3) and ("bc_weight" in logs) == (k >= 3)          # the actor waits 3 updates
        weights.append(float(logs["bc_weight"]) if "bc_weight" in logs else None)
    # actor update j (j = k − 3) uses λ = 2 (1 − j/10), 0 from j = 10 on
    assert weights[3:] == pytest.approx([2.0 * max(0.0, 1 - j / 10) for j in range(13)])
    assert agent.current_bc_weight == 0.0


def test_an_update_round_across_the_end_of_the_actor_delay_averages_what_each_update_logged():
    cfg = dataclasses.replace(SMALL, bc_weight=1.0, bc_decay_updates=4, actor_delay_updates=1, gradient_steps=2,
                              batch_size=16)
    agent = DDPG(4, 2, cfg, seed=0)
    add_rows(agent, 15, True, np.random.default_rng(0))
    assert agent.maybe_update() is None                  # 15 rows < batch_size
    add_rows(agent, 1, False, np.random.default_rng(1))   # its own row (demo rows make no update due)
    logs = agent.maybe_update()                          # update 0: critic only; update 1: actor with λ = 1
    assert agent.updates == 2 and logs["bc_weight"] == 1.0 and {"critic_loss", "bc_loss"} <= set(logs)


# --- checkpoints -------------------------------------------------------------------------------
def test_new_fields_round_trip_and_an_old_checkpoint_without_them_loads(tmp_path):
    cfg = dataclasses.replace(SMALL, bc_weight=0.5, demo_fraction=0.25, actor_delay_updates=2)
    agent = DDPG(4, 2, cfg, seed=3)
    add_rows(agent, 80, True, np.random.default_rng(0))
    agent.pretrain(3)
    for _ in range(4):
        agent.update()
    path = tmp_path / "new.pt"
    agent.save(path, include_replay=True)
    clone, _ = from_checkpoint(path)
    assert clone.cfg == cfg and (clone.pretrain_steps, clone.rl_start_update, clone.updates) == (3, 0, 4)
    assert agent.update() == clone.update()
    # A checkpoint written before demonstrations existed: no demo columns, counters or config keys.
    old = torch.load(path, weights_only=True)
    new_keys = {"demo_fraction", "pretrain_updates", "pretrain_lr", "bc_weight", "bc_decay_updates", "bc_q_filter",
                "bc_q_normalise", "actor_delay_updates"}
    assert new_keys <= set(old["config"])
    old["config"] = {k: v for k, v in old["config"].items() if k not in new_keys}
    for k in ("rl_start_update", "pretrain_steps"):
        del old[k]
    for k in ("is_demo", "demo_act"):
        del old["replay"][k]
    torch.save(old, tmp_path / "old.pt")
    restored, _ = from_checkpoint(tmp_path / "old.pt")
    assert restored.cfg == dataclasses.replace(SMALL)                    # the new keys at their (off) defaults
    assert (restored.pretrain_steps, restored.rl_start_update, len(restored.replay)) == (0, 0, 80)
    assert len(restored.replay.demo_rows) == 0
    np.testing.assert_array_equal(restored.replay.demo_act[:80], restored.replay.act[:80])
    assert set(restored.update()) == {"critic_loss", "actor_loss", "q_mean"}
