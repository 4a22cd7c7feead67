"""DDPG pieces (agent/learner/) checked against their definitions (thesis §2.5, Lillicrap et al.)."""
import dataclasses
import math

import numpy as np
import pytest
import torch

from agent.learner.checkpoint import CheckpointError
from agent.learner.config import DDPGConfig, load_preset
from agent.learner.ddpg import DDPG
from agent.learner.make import from_checkpoint
from agent.learner.networks import Actor, Critics
from agent.learner.noise import GaussianNoise, OUNoise, PinkNoise
from agent.learner.replay import ReplayBuffer, n_step_rows
from agent.learner.targets import smoothed_target_action, soft_update, td_target, twin_min
from sitl.config import ConfigError

SMALL = dataclasses.replace(DDPGConfig(), actor_hidden=(32, 32), critic_hidden=(32, 32), replay_size=2000,
                            batch_size=16)


def fill(agent, n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        o = rng.standard_normal(agent.obs_dim).astype(np.float32)
        a = rng.uniform(-1, 1, agent.act_dim)
        agent.observe(o, a, float(rng.standard_normal()), rng.standard_normal(agent.obs_dim).astype(np.float32),
                      bool(rng.random() < 0.1))


# --- presets and config ------------------------------------------------------------------------
def test_thesis_preset_is_lillicrap_as_the_thesis_lists_it():
    c = load_preset("thesis")
    assert (c.actor_hidden, c.critic_hidden) == ((400, 300), (400, 300))
    assert (c.actor_lr, c.critic_lr, c.gamma, c.tau, c.batch_size, c.replay_size) == (1e-4, 1e-3, 0.99, 0.001, 64, 10 ** 6)
    assert (c.noise, c.ou_theta, c.noise_sigma, c.ou_mu, c.update_every, c.gradient_steps) == ("ou", 0.15, 0.2, 0.0, 1, 1)
    assert c == DDPGConfig()          # the dataclass defaults are the thesis preset


def test_presets_load_override_and_reject_bad_keys(tmp_path):
    assert load_preset("fast").batch_size == 256
    assert load_preset("fast", {"agent": {"batch_size": 128}}).batch_size == 128
    with pytest.raises(ConfigError, match="unknown"):
        load_preset("nope")
    with pytest.raises(ConfigError, match="agent.tau"):
        load_preset("thesis", {"agent": {"tau": 0.0}})
    with pytest.raises(ConfigError, match="agent.critic_hidden"):
        load_preset("thesis", {"agent": {"critic_hidden": [64]}})
    with pytest.raises(ConfigError, match="agent.learning_rate: unknown key"):
        load_preset("thesis", {"agent": {"learning_rate": 1e-3}})
    p = tmp_path / "mine.yaml"
    p.write_text("agent:\n  actor_hidden: [8, 8]\n  critic_hidden: [8, 8]\n")
    c = load_preset(p)
    assert c.actor_hidden == (8, 8) and c.gamma == 0.99


# --- networks ----------------------------------------------------------------------------------
def test_thesis_initialisation_ranges_and_action_at_second_layer():
    gen = torch.Generator().manual_seed(0)
    actor, critic = Actor(15, 3, (400, 300), [gen]), Critics(15, 3, (400, 300), [gen], per_seed=1)
    for net in (actor, critic):
        for layer in net.hidden:
            b = 1.0 / math.sqrt(layer.in_features)               # U(±1/√f), f = fan-in
            for p in (layer.weight, layer.bias):
                assert p.abs().max() <= b and p.abs().max() > 0.95 * b    # inside, and filling, the range
        for p in (net.out.weight, net.out.bias):                  # final layer U(±3e-3)
            assert p.abs().max() <= 3e-3
        assert net.out.weight.abs().max() > 0.95 * 3e-3
    # The critic sees the observation first; the action joins at the second hidden layer.
    assert critic.hidden[0].in_features == 15 and critic.hidden[0].out_features == 400
    assert critic.hidden[1].in_features == 400 + 3 and critic.hidden[1].out_features == 300
    assert actor.hidden[0].in_features == 15 and actor.out.out_features == 3
    obs, act = torch.zeros(7, 15), torch.zeros(7, 3)
    assert critic(obs, act).shape == (1, 7)                           # [critics, rows]
    a = actor(torch.randn(7, 15) * 100)
    assert a.shape == (7, 3) and a.abs().max() <= 1.0
    # Initial outputs near zero (why the final layers are tiny).
    assert critic(torch.randn(50, 15), torch.rand(50, 3) * 2 - 1).abs().max() < 0.1


# --- update formulas ---------------------------------------------------------------------------
def test_td_target_hand_computed_with_terminal_masking():
    r, done, q_next = np.array([1.0, 2.0, -1.0]), np.array([0.0, 1.0, 0.0]), np.array([10.0, 10.0, 4.0])
    # y = r + γ(1 − done)Q': 1 + 0.9*10 = 10; terminated: 2; truncated/ongoing: -1 + 0.9*4 = 2.6
    np.testing.assert_allclose(td_target(r, done, q_next, 0.9), [10.0, 2.0, 2.6])
    y = td_target(torch.tensor([1.0]), torch.tensor([0.0]), torch.tensor([3.0]), 0.5)
    assert y.item() == pytest.approx(2.5)


def test_soft_update_is_eq_2_34_exactly():
    src, tgt = torch.nn.Linear(2, 2), torch.nn.Linear(2, 2)
    with torch.no_grad():
        src.weight.fill_(1.0), src.bias.fill_(-2.0)
        tgt.weight.copy_(torch.tensor([[0.0, 4.0], [2.0, -4.0]])), tgt.bias.fill_(8.0)
    soft_update(tgt, src, 0.25)
    # θ' ← τθ + (1 − τ)θ' = 0.25 * 1 + 0.75 * [[0, 4], [2, -4]]
    torch.testing.assert_close(tgt.weight, torch.tensor([[0.25, 3.25], [1.75, -2.75]]))
    torch.testing.assert_close(tgt.bias, torch.tensor([-0.5 + 6.0, -0.5 + 6.0]))
    torch.testing.assert_close(src.weight, torch.ones(2, 2))      # the source is untouched


# --- replay ------------------------------------------------------------------------------------
def test_replay_ring_overwrites_oldest_and_samples_only_valid_rows():
    buf = ReplayBuffer(obs_dim=2, act_dim=1, capacity=5)
    for i in range(7):
        buf.add([i, i], [i], float(i), [i + 1, i + 1], i == 6)
    assert len(buf) == 5 and buf.ptr == 2
    assert buf.rew.tolist() == [5.0, 6.0, 2.0, 3.0, 4.0]          # rows 0, 1 overwritten by transitions 5, 6
    assert buf.done.tolist() == [0.0, 1.0, 0.0, 0.0, 0.0]
    assert buf.next_obs[1].tolist() == [7.0, 7.0]
    part = ReplayBuffer(obs_dim=2, act_dim=1, capacity=100)
    for i in range(3):
        part.add([i, i], [i], float(i), [i, i], False)
    obs, act, rew, next_obs, done, discount = part.sample(1000, np.random.default_rng(0))
    assert np.all(discount == part.gamma)                             # one-step rows: γ
    assert obs.shape == (1000, 2) and act.shape == (1000, 1) and rew.shape == (1000,)
    assert set(rew.tolist()) == {0.0, 1.0, 2.0}                  # never an unwritten (zero-padded) row beyond
    assert np.all(obs[:, 0] == rew)
    with pytest.raises(ValueError):
        ReplayBuffer(2, 1, 4).sample(1, np.random.default_rng(0))


# --- noise -------------------------------------------------------------------------------------
@pytest.mark.parametrize("dt", [1.0, 0.5])
def test_ou_noise_stationary_statistics_match_eq_2_37(dt):
    theta, sigma, mu = 0.15, 0.2, 0.0
    ou = OUNoise(4, np.random.default_rng(1), theta, sigma, mu, dt)
    xs = np.array([ou() for _ in range(60_000)])[2000:]            # drop the start-up transient
    a = 1.0 - theta * dt                                          # AR(1): x' = a x + σ√dt ε
    var = sigma ** 2 * dt / (1.0 - a ** 2)                        # = σ²/(2θ − θ²dt)
    assert var == pytest.approx(sigma ** 2 / (2 * theta - theta ** 2 * dt))
    if dt == 1.0:
        assert math.sqrt(var) == pytest.approx(0.380, abs=1e-3)  # notes §4: std 0.38 at dt = 1
    assert np.abs(xs.mean(axis=0)).max() < 0.05
    assert xs.var(axis=0) == pytest.approx([var] * 4, rel=0.08)
    lag1 = [np.corrcoef(xs[:-1, i], xs[1:, i])[0, 1] for i in range(4)]
    assert lag1 == pytest.approx([a] * 4, abs=0.01)
    ou.reset()
    assert np.all(ou.x == mu)


def test_pink_noise_has_a_1_over_f_spectrum_unit_variance_and_resumes():
    """PinkNoise: each episode's sequence has mean 0 and std σ per dimension; averaged over many
    sequences its periodogram falls as f^-1 (log-log slope -1; white noise: 0); a state_dict
    taken mid-episode continues the same sequence."""
    pn = PinkNoise(2, np.random.default_rng(3), sigma=0.1, horizon=256)
    power = np.zeros(128)
    for _ in range(300):
        pn.reset()
        xs = np.array([pn() for _ in range(256)])
        assert np.abs(xs.mean(axis=0)).max() < 1e-9 and xs.std(axis=0) == pytest.approx([0.1, 0.1], rel=1e-9)
        power += (np.abs(np.fft.rfft(xs[:, 0])) ** 2)[1:129]
    f = np.fft.rfftfreq(256)[1:129]
    slope = np.polyfit(np.log(f), np.log(power), 1)[0]
    assert slope == pytest.approx(-1.0, abs=0.1)
    assert np.corrcoef(xs[:-1, 0], xs[1:, 0])[0, 1] > 0.5                  # long memory: not white
    pn.reset()
    for _ in range(10):                                                     # mid-episode
        pn()
    saved = pn.state_dict()
    tail = [pn() for _ in range(5)]
    again = PinkNoise(2, np.random.default_rng(99), horizon=256)
    again.load_state_dict(saved)
    np.testing.assert_array_equal([again() for _ in range(5)], tail)
    with pytest.raises(ConfigError, match="pink_horizon"):
        dataclasses.replace(TD3_SMALL, noise="pink", pink_horizon=2).validate()
    agent = DDPG(4, 2, dataclasses.replace(TD3_SMALL, noise="pink", noise_sigma=0.2, noise_sigma_final=0.2), seed=0)
    assert isinstance(agent.noise, PinkNoise) and agent.noise.sigma == 0.2


def test_gaussian_noise_is_uncorrelated_with_sigma():
    gn = GaussianNoise(3, np.random.default_rng(2), sigma=0.3)
    xs = np.array([gn() for _ in range(40_000)])
    assert xs.std(axis=0) == pytest.approx([0.3] * 3, rel=0.03)
    assert abs(np.corrcoef(xs[:-1, 0], xs[1:, 0])[0, 1]) < 0.02


# --- agent: acting, schedule, exploration ------------------------------------------------------
def test_act_is_bounded_deterministic_without_noise_and_noisy_with_it():
    agent = DDPG(6, 3, SMALL, seed=0)
    obs = np.ones(6, dtype=np.float32)
    greedy = agent.act(obs, explore=False)
    assert greedy.shape == (3,) and np.all(np.abs(greedy) <= 1)
    np.testing.assert_array_equal(agent.act(obs, explore=False), greedy)
    noisy = agent.act(obs, explore=True)
    assert np.all(np.abs(noisy) <= 1) and not np.allclose(noisy, greedy)
    agent.set_exploration(False)
    np.testing.assert_array_equal(agent.act(obs, explore=True), greedy)


def test_schedule_warmup_update_every_gradient_steps_and_noise_off():
    cfg = dataclasses.replace(SMALL, warmup_steps=10, update_every=3, gradient_steps=2, noise_off_after_steps=40,
                              batch_size=4)
    agent = DDPG(4, 2, cfg, seed=0)
    obs = np.zeros(4, dtype=np.float32)
    warm = [agent.act(obs) for _ in range(5)]
    greedy = agent.act(obs, explore=False)
    assert all(not np.allclose(w, greedy) for w in warm) and np.ptp(np.array(warm)[:, 0]) > 0.2   # uniform random
    results = []
    for _ in range(30):
        agent.observe(obs, agent.act(obs), 0.0, obs, False)
        results.append(agent.maybe_update())
    # steps 1..10 warm-up: nothing; then every 3rd step (12, 15, ..., 30) does 2 updates
    ran = [i + 1 for i, r in enumerate(results) if r is not None]
    assert ran == [12, 15, 18, 21, 24, 27, 30] and agent.updates == 14
    assert set(results[11]) == {"critic_loss", "actor_loss", "q_mean"}
    fill(agent, 10)
    assert agent.env_steps == 40 and not agent.noise_active
    np.testing.assert_array_equal(agent.act(obs, explore=True), agent.act(obs, explore=False))


def test_noise_sigma_decays_linearly():
    cfg = dataclasses.replace(SMALL, noise="gaussian", noise_sigma=0.4, noise_sigma_final=0.1, noise_decay_steps=100)
    agent = DDPG(3, 1, cfg, seed=0)
    assert agent.current_sigma == pytest.approx(0.4)
    fill(agent, 50)
    assert agent.current_sigma == pytest.approx(0.25)
    fill(agent, 100)
    assert agent.current_sigma == pytest.approx(0.1)


def test_target_smoothing_decays_with_the_exploration_noise_when_asked():
    cfg = dataclasses.replace(TD3_SMALL, noise="gaussian", noise_sigma=0.4, noise_sigma_final=0.1,
                              noise_decay_steps=100, target_noise=0.2, target_noise_final=0.05)
    agent = DDPG(3, 1, cfg, seed=0)
    assert agent.current_target_noise == pytest.approx(0.2)
    fill(agent, 50)
    assert agent.current_target_noise == pytest.approx(0.125) and agent.current_sigma == pytest.approx(0.25)
    fill(agent, 100)
    assert agent.current_target_noise == pytest.approx(0.05)
    # the update uses it: with the smoothing decayed to 0, the target is the target actor's own action
    zero = DDPG(3, 1, dataclasses.replace(cfg, target_noise_final=0.0), seed=0)
    fill(zero, 100)
    s = torch.zeros(4, 3)
    a = zero.actor_target(s)
    expected = twin_min(*zero.critic_target(s, a), weight=zero.cfg.twin_min_weight)
    torch.testing.assert_close(zero.target_q(s[None])[0], expected)
    # unset, it stays target_noise; set without a decay, it is refused
    unset = DDPG(3, 1, dataclasses.replace(cfg, target_noise_final=None), seed=0)
    fill(unset, 100)
    assert unset.current_target_noise == 0.2
    with pytest.raises(ConfigError, match="target_noise_final"):
        dataclasses.replace(cfg, noise_decay_steps=0).validate("agent")


# --- learning ----------------------------------------------------------------------------------
def test_updates_reduce_critic_loss_and_improve_the_policy_on_a_synthetic_bandit():
    # One-step task: reward −‖a − a*(s)‖² with a*(s) = 0.5 tanh(s[:2]), every transition terminal,
    # so Q(s, a) must learn the reward itself and μ(s) must move to a*(s).
    cfg = dataclasses.replace(SMALL, actor_hidden=(64, 64), critic_hidden=(64, 64), batch_size=64,
                              actor_lr=1e-3, critic_lr=3e-3, tau=0.01)
    agent = DDPG(4, 2, cfg, seed=3)
    rng = np.random.default_rng(0)
    best = lambda s: 0.5 * np.tanh(s[..., :2])
    for _ in range(1000):
        s = rng.standard_normal(4).astype(np.float32)
        a = rng.uniform(-1, 1, 2)
        agent.observe(s, a, -float(np.sum((a - best(s)) ** 2)), s, True)
    test_s = rng.standard_normal((200, 4)).astype(np.float32)
    err = lambda: float(np.mean([np.sum((agent.act(s, explore=False) - best(s)) ** 2) for s in test_s]))
    err0 = err()
    losses = [float(agent.update()["critic_loss"]) for _ in range(400)]
    assert np.mean(losses[-40:]) < 0.2 * np.mean(losses[:10])
    assert err() < 0.5 * err0


def test_same_seed_same_agent_different_seed_different():
    def run(seed):
        agent = DDPG(5, 2, SMALL, seed=seed)
        fill(agent, 100)
        for _ in range(20):
            agent.update()
        obs = np.linspace(-1, 1, 5).astype(np.float32)
        return agent.act(obs, explore=True), agent.actor.out.weight.detach().clone()
    (a1, w1), (a2, w2), (a3, w3) = run(7), run(7), run(8)
    np.testing.assert_array_equal(a1, a2)
    assert torch.equal(w1, w2)
    assert not np.allclose(a1, a3) and not torch.equal(w1, w3)


# --- checkpoints -------------------------------------------------------------------------------
def test_checkpoint_round_trip_resumes_exactly(tmp_path):
    agent = DDPG(5, 2, SMALL, seed=1)
    fill(agent, 200)
    for _ in range(10):
        agent.update()
    obs = np.full(5, 0.3, dtype=np.float32)
    agent.act(obs)                                               # move the OU state away from μ
    path = tmp_path / "ck" / "agent.pt"
    agent.save(path, include_replay=True, extra={"note": "hello", "obs": {"obs_dim": 5}})
    assert path.exists() and list(path.parent.iterdir()) == [path]    # no temp file left behind
    clone = DDPG(5, 2, SMALL, seed=99)
    assert clone.load(path) == {"note": "hello", "obs": {"obs_dim": 5}}
    assert (clone.env_steps, clone.updates, len(clone.replay)) == (200, 10, 200)
    for name in ("actor", "critic", "actor_target", "critic_target"):
        for p, q in zip(getattr(agent, name).parameters(), getattr(clone, name).parameters()):
            assert torch.equal(p, q)
    # Same noise state and RNGs: the next noisy action and the next update agree exactly.
    np.testing.assert_array_equal(agent.act(obs), clone.act(obs))
    assert agent.update() == clone.update()
    built, extra = from_checkpoint(path)
    assert built.cfg == SMALL and extra["note"] == "hello"
    # Without the replay buffer: weights resume, the buffer starts empty.
    agent.save(path)
    light = DDPG(5, 2, SMALL, seed=0)
    light.load(path)
    assert len(light.replay) == 0 and light.updates == 11


def test_damaged_and_incompatible_checkpoints_raise_checkpoint_error_naming_the_file(damaged_checkpoints):
    good, bad_files, other = damaged_checkpoints
    for bad in bad_files:
        with pytest.raises(CheckpointError, match=bad.name):
            DDPG(5, 2, SMALL, seed=1).load(bad)
    with pytest.raises(CheckpointError, match="obs_dim 5 in the file, 6 expected"):
        DDPG(6, 2, SMALL).load(good)
    with pytest.raises(CheckpointError, match="act_dim"):
        DDPG(5, 3, SMALL).load(good)
    with pytest.raises(CheckpointError, match="actor_hidden"):
        DDPG(5, 2, dataclasses.replace(SMALL, actor_hidden=(16, 16))).load(good)
    with pytest.raises(CheckpointError, match="other.pt: not a DDPG checkpoint"):
        DDPG(5, 2, SMALL).load(other)


# --- TD3 pieces (Fujimoto et al. 2018) and n-step returns -----------------------------------------
TD3_SMALL = dataclasses.replace(SMALL, algorithm="td3", policy_delay=2, target_noise=0.2, target_noise_clip=0.5,
                                critic_action_layer="input")


def test_flying_actor_is_the_target_actor_when_asked():
    agent = DDPG(4, 2, TD3_SMALL, seed=0)
    assert agent.flying_actor is agent.actor
    agent = DDPG(4, 2, dataclasses.replace(TD3_SMALL, fly_target_actor=True), seed=0)
    assert agent.flying_actor is agent.actor_target and agent.actor_target is not agent.actor


def test_twin_min_weight_mixes_the_minimum_with_the_mean():
    """WD3's target: β·min + (1 − β)·mean, by hand; β = 1 is TD3's minimum, 0 the mean."""
    q1, q2 = torch.tensor([1.0, -2.0, 3.0]), torch.tensor([0.5, -1.0, 4.0])
    assert twin_min(q1, q2, weight=0.0).tolist() == [0.75, -1.5, 3.5]
    assert twin_min(q1, q2, weight=0.5).tolist() == [0.625, -1.75, 3.25]     # 0.5·0.5 + 0.5·0.75, ...
    agent = DDPG(4, 2, dataclasses.replace(TD3_SMALL, target_noise=0.0, twin_min_weight=0.25), seed=0)
    obs = torch.randn(64, 4)
    a = agent.actor_target(obs)
    q1, q2 = agent.critic_target(obs, a)
    torch.testing.assert_close(agent.target_q(obs[None])[0], 0.25 * torch.minimum(q1, q2) + 0.75 * (q1 + q2) / 2,
                               rtol=1e-6, atol=1e-7)      # the batched product against F.linear: last bits
    with pytest.raises(ConfigError, match="twin_min_weight"):
        dataclasses.replace(TD3_SMALL, twin_min_weight=1.5).validate()


def test_twin_min_is_the_rowwise_minimum_of_the_two_target_critics():
    q1, q2 = torch.tensor([1.0, -2.0, 3.0]), torch.tensor([0.5, -1.0, 4.0])
    assert twin_min(q1, q2).tolist() == [0.5, -2.0, 3.0]
    agent = DDPG(4, 2, dataclasses.replace(TD3_SMALL, target_noise=0.0), seed=0)
    assert agent.critic.members == agent.critic_target.members == 2
    obs = torch.randn(64, 4)
    a = agent.actor_target(obs)
    q1, q2 = agent.critic_target(obs, a)
    torch.testing.assert_close(agent.target_q(obs[None])[0], torch.minimum(q1, q2), rtol=1e-6, atol=1e-7)   # the smaller
    assert not torch.allclose(q1, q2)                                  # two distinct nets


def test_target_smoothing_noise_is_clipped_and_the_action_stays_in_range():
    gen = torch.Generator().manual_seed(0)
    a = torch.zeros(20000, 3)
    smoothed = smoothed_target_action(a, sigma=0.2, clip=0.5, z=torch.randn(a.shape, generator=gen))
    assert smoothed.abs().max() <= 0.5 + 1e-7 and smoothed.abs().max() > 0.49     # the clip bites at 2.5 σ
    assert smoothed.std().item() == pytest.approx(0.2, rel=0.05)                 # mostly inside the clip
    edge = smoothed_target_action(torch.full((1000, 3), 0.9), 0.2, 0.5, torch.randn(1000, 3, generator=gen))
    assert edge.max() <= 1.0 and edge.min() >= 0.4 - 1e-6 and (edge == 1.0).any()   # then clipped to [−1, 1]
    assert torch.equal(smoothed_target_action(a, 0.0, 0.5, None), a)              # σ = 0: DDPG's target action


def test_delayed_actor_steps_every_second_critic_update_and_the_targets_with_it():
    agent = DDPG(4, 2, TD3_SMALL, seed=1)
    fill(agent, 200)
    for k in range(6):
        actor0 = [p.clone() for p in agent.actor.parameters()]
        critic0 = [p.clone() for p in agent.critic.parameters()]
        target0 = [p.clone() for p in agent.critic_target.parameters()]
        logs = agent.update()
        actor_moved = any(not torch.equal(a, b) for a, b in zip(actor0, agent.actor.parameters()))
        target_moved = any(not torch.equal(a, b) for a, b in zip(target0, agent.critic_target.parameters()))
        assert any(not torch.equal(a, b) for a, b in zip(critic0, agent.critic.parameters()))   # critics: every update
        assert actor_moved == target_moved == (k % 2 == 1) == ("actor_loss" in logs)
    assert (agent.updates, agent.actor_updates) == (6, 3)


def test_n_step_rows_by_hand():
    g = 0.9
    rows = n_step_rows([1.0, 2.0, 3.0, 4.0], terminated=True, gamma=g, n=3)
    assert [j for _, j, _, _ in rows] == [2, 3, 3, 3]
    assert rows[0][0] == pytest.approx(1 + g * 2 + g * g * 3) and rows[0][2] == pytest.approx(g ** 3)
    assert rows[1][0] == pytest.approx(2 + g * 3 + g * g * 4) and rows[1][3]          # reaches the terminal step
    assert rows[2][0] == pytest.approx(3 + g * 4) and rows[2][2] == pytest.approx(g ** 2) and rows[2][3]
    assert rows[3][0] == pytest.approx(4.0) and rows[3][2] == pytest.approx(g) and rows[3][3]
    assert not rows[0][3]                                                              # bootstraps from s_3
    # truncated (time limit): no row is done, the last ones bootstrap with fewer steps
    trunc = n_step_rows([1.0, 2.0], terminated=False, gamma=g, n=3)
    assert trunc == [(pytest.approx(1 + g * 2), 1, pytest.approx(g ** 2), False), (2.0, 1, pytest.approx(g), False)]
    # n = 1: the one-step transitions of Algorithm 1
    assert n_step_rows([5.0, 6.0], True, g, 1) == [(5.0, 0, g, False), (6.0, 1, g, True)]


def test_observe_episode_stores_n_step_rows_and_the_target_uses_their_discount():
    cfg = dataclasses.replace(SMALL, n_step=3, gamma=0.5, warmup_steps=10 ** 6)   # no updates: just storage
    agent = DDPG(2, 1, cfg, seed=0)
    obs = [np.full(2, i, np.float32) for i in range(5)]
    nxt = [np.full(2, i + 1, np.float32) for i in range(5)]
    agent.observe_episode(obs, [np.zeros(1)] * 5, [1.0] * 5, nxt, terminated=True)
    r = agent.replay
    assert r.rew[:5].tolist() == pytest.approx([1.75, 1.75, 1.75, 1.5, 1.0])
    assert r.discount[:5].tolist() == pytest.approx([0.125, 0.125, 0.125, 0.25, 0.5])
    assert r.done[:5].tolist() == [0, 0, 1, 1, 1]
    assert r.next_obs[:5, 0].tolist() == [3, 4, 5, 5, 5]                  # s_{t+m}
    y = td_target(torch.tensor(r.rew[:5]), torch.tensor(r.done[:5]), torch.ones(5), torch.tensor(r.discount[:5]))
    assert y.tolist() == pytest.approx([1.875, 1.875, 1.75, 1.5, 1.0])


def test_policy_warmup_acts_with_the_initial_actor_plus_noise_not_uniform():
    cfg = dataclasses.replace(SMALL, warmup_steps=100, warmup="policy", noise="gaussian", noise_sigma=0.1,
                              noise_sigma_final=0.1)
    agent = DDPG(4, 3, cfg, seed=0)
    acts = np.array([agent.act(np.zeros(4, np.float32)) for _ in range(500)])
    assert np.abs(acts).max() < 0.6 and acts.std() == pytest.approx(0.1, rel=0.15)   # near hover, σ 0.1
    uniform = DDPG(4, 3, dataclasses.replace(cfg, warmup="uniform"), seed=0)
    u = np.array([uniform.act(np.zeros(4, np.float32)) for _ in range(500)])
    assert u.std() == pytest.approx(1 / math.sqrt(3), rel=0.1)                       # U(−1, 1)
    assert agent.maybe_update() is None                                             # no updates in warm-up


def test_td3_checkpoint_round_trips_both_critics(tmp_path):
    agent = DDPG(4, 2, TD3_SMALL, seed=2)
    fill(agent, 100)
    for _ in range(3):
        agent.update()
    agent.save(tmp_path / "td3.pt", include_replay=True)
    clone, _ = from_checkpoint(tmp_path / "td3.pt")
    assert clone.cfg.algorithm == "td3" and clone.critic.members == 2
    for a, b in zip(agent.critic.parameters(), clone.critic.parameters()):      # both critics, stacked
        assert torch.equal(a, b)
    assert agent.update() == clone.update()                  # same RNGs (replay, smoothing noise): same step
    ddpg = DDPG(4, 2, dataclasses.replace(TD3_SMALL, algorithm="ddpg"), seed=0)
    with pytest.raises(CheckpointError, match="algorithm"):
        ddpg.load(tmp_path / "td3.pt")


def test_a_checkpoint_of_the_ddpg_only_format_still_loads(tmp_path):
    """quadsitl-ddpg/1 files (before TD3 and n-step returns): no second critic, no discount column,
    no keys for the new settings; they come back as the one-critic, one-step learner that wrote them."""
    agent = DDPG(4, 2, SMALL, seed=4)
    fill(agent, 60)
    agent.update()
    agent.save(tmp_path / "new.pt", include_replay=True)
    old = torch.load(tmp_path / "new.pt", weights_only=True)
    old["format"] = "quadsitl-ddpg/1"
    for k in ("algorithm", "critic_action_layer", "n_step", "warmup", "policy_delay", "target_noise",
              "target_noise_clip"):
        del old["config"][k]
    for k in ("actor_updates", "torch_gen", "updates_owed"):
        del old[k]
    del old["replay"]["discount"]
    for opt in ("actor_opt", "critic_opt"):         # one Adam parameter per nn.Linear tensor, as /1 and /2 had
        for st in old[opt]["state"].values():
            st["exp_avg"], st["exp_avg_sq"] = st["exp_avg"][0], st["exp_avg_sq"][0]
    torch.save(old, tmp_path / "old.pt")
    restored, _ = from_checkpoint(tmp_path / "old.pt")
    assert restored.cfg == SMALL and restored.critic.members == 1 and restored.cfg.n_step == 1
    assert np.all(restored.replay.discount[:60] == np.float32(SMALL.gamma))       # one-step rows
    for a, b in zip(agent.actor.parameters(), restored.actor.parameters()):
        assert torch.equal(a, b)
    for mine, theirs in ((agent.critic_opt, restored.critic_opt), (agent.actor_opt, restored.actor_opt)):
        for p, q in zip(mine.param_groups[0]["params"], theirs.param_groups[0]["params"]):
            assert torch.equal(mine.state[p]["exp_avg_sq"], theirs.state[q]["exp_avg_sq"])   # the moments, restacked
    assert set(restored.update()) == {"critic_loss", "actor_loss", "q_mean"}


def test_a_sigterm_during_a_checkpoint_write_arrives_after_it(tmp_path):
    """agent-train turns SIGTERM into KeyboardInterrupt; inside torch.save it broke the writer, so
    the file written on the way out failed too. Held back by the write, it arrives after it."""
    import os
    import signal
    import time
    from agent.learner import checkpoint
    agent = DDPG(4, 2, SMALL, seed=0)
    path = tmp_path / "ck.pt"
    seen = []

    def handler(signum, frame):
        seen.append(path.exists())
        raise KeyboardInterrupt
    old = signal.signal(signal.SIGTERM, handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            with checkpoint.interrupts_deferred():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)                      # unmasked, the handler would run here
                checkpoint._write(agent.state_dict(), path)
        assert seen == [True]                         # delivered once, after the file was whole
        assert checkpoint.read(path)["obs_dim"] == 4
    finally:
        signal.signal(signal.SIGTERM, old)


def test_caps_terms_are_the_mean_action_distances_of_their_definition():
    cfg = dataclasses.replace(SMALL, caps_temporal=2.0, caps_spatial=0.5, caps_sigma=0.1)
    agent = DDPG(4, 2, cfg, seed=3)
    obs, next_obs = torch.randn(8, 4), torch.randn(8, 4)
    a_pi = agent.actor(obs)
    gen_state = agent.torch_gen.get_state()
    loss, logs = agent.caps_terms(obs[None], a_pi[None], next_obs[None])
    agent.torch_gen.set_state(gen_state)              # the same spatial noise, drawn by hand
    noisy = obs + 0.1 * torch.randn(obs.shape, generator=agent.torch_gen)
    d_t = torch.sqrt(((a_pi - agent.actor(next_obs)) ** 2).sum(1)).mean()
    d_s = torch.sqrt(((a_pi - agent.actor(noisy)) ** 2).sum(1)).mean()
    assert logs["caps_temporal"].item() == pytest.approx(d_t.item(), rel=1e-6)
    assert logs["caps_spatial"].item() == pytest.approx(d_s.item(), rel=1e-6)
    assert loss.item() == pytest.approx(2.0 * d_t.item() + 0.5 * d_s.item(), rel=1e-6)


def test_caps_smooths_a_policy_that_flips_its_action_between_successive_states():
    # Rows whose successor wants the opposite action: without CAPS the actor follows the critic
    # to +1/-1 per state; with a large temporal weight it keeps the two actions close.
    def train(caps):
        torch.manual_seed(0)
        rng = np.random.default_rng(0)           # the replay's actions: not the global RNG other tests leave behind
        cfg = dataclasses.replace(SMALL, caps_temporal=caps, batch_size=32, actor_lr=1e-2, critic_lr=1e-2)
        agent = DDPG(1, 1, cfg, seed=0)
        s_a, s_b = np.array([1.0], np.float32), np.array([-1.0], np.float32)
        for _ in range(200):
            for o, o2, sign in ((s_a, s_b, 1.0), (s_b, s_a, -1.0)):
                a = rng.uniform(-1, 1, 1)
                agent.observe(o, a, float(sign * a[0]), o2, True)   # reward +a in s_a, -a in s_b
        for _ in range(400):
            agent.update()
        with torch.no_grad():
            return abs(float(agent.actor(torch.tensor([[1.0]])) - agent.actor(torch.tensor([[-1.0]]))))
    assert train(0.0) > 1.0                   # it learned to flip
    assert train(20.0) < 0.5 * train(0.0)     # CAPS holds the flip down


def test_a_checkpoint_loads_and_acts_bit_for_bit_as_before_the_learner_was_split():
    """The policy shipped until issue 24 (tests/data/default-pt-76fecaf.pt, agent/policies/default.pt
    then) through the learner: its actions (one observation at a time and in rows), the flying
    (target) actor's and the critics' values on 40 fixed inputs are the bits agent/ddpg.py gave
    before it became agent/learner/ (commit 76fecaf; tests/data/default-pt-reference.npz was
    written then by DDPG.from_checkpoint on the same inputs)."""
    from pathlib import Path
    from agent.pilots import policy
    ref = np.load(Path(__file__).parent / "data" / "default-pt-reference.npz")
    shipped = Path(__file__).parent / "data" / "default-pt-76fecaf.pt"
    acting, _ = from_checkpoint(shipped, acting=True)
    full, _ = from_checkpoint(shipped)
    obs, acts = ref["obs"], ref["acts"]
    np.testing.assert_array_equal(np.stack([acting.act(o, explore=False) for o in obs]), ref["single"])
    np.testing.assert_array_equal(acting.act_rows(obs, explore=False), ref["rows"])
    with torch.no_grad():
        o, a = torch.from_numpy(obs), torch.from_numpy(acts)
        np.testing.assert_array_equal(acting.flying_actor(o).numpy(), ref["flying"])
        np.testing.assert_array_equal(full.critic(o, a).numpy(), ref["q"])
        np.testing.assert_array_equal(full.critic_target(o, a).numpy(), ref["q_target"])
    np.testing.assert_array_equal(policy.load(shipped).policy.act_rows(obs), ref["numpy_policy"])


# --- cheap updates: stacked critics, the update-to-data ratio, n-step rows of N vehicles -----------
def test_the_stacked_twin_critics_are_two_critics_in_values_and_gradients():
    """The twin critics as one network (weights [2, out, in], one batched product a layer) give what
    two separate critics give, row by row (F.linear each), and the same gradients of eq 2.30's loss."""
    for layer in ("input", "second"):
        gens = [torch.Generator().manual_seed(5)]
        twin = Critics(6, 2, (16, 16), gens, per_seed=2, action_layer=layer)
        obs, act, y = torch.randn(64, 6), torch.rand(64, 2) * 2 - 1, torch.randn(64)
        batched = twin(obs[None], act[None])[0]                          # [2, B] through baddbmm
        separate = twin(obs, act)                                         # [2, B]: each critic with F.linear
        torch.testing.assert_close(batched, separate, rtol=1e-6, atol=1e-6)
        assert not torch.allclose(batched[0], batched[1])                 # two critics, not one twice
        grads = []
        for q in (twin(obs[None], act[None])[0], twin(obs, act)):
            twin.zero_grad()
            ((q - y) ** 2).mean(dim=1).sum().backward()
            grads.append([p.grad.clone() for p in twin.parameters()])
        for a, b in zip(*grads):
            torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
        first = twin(obs[None], act[None], first=True)                  # critic 1 alone (the actor's loss)
        torch.testing.assert_close(first[0, 0], batched[0], rtol=1e-6, atol=1e-7)


def feed(agent, steps, chunk, obs_dim=4, act_dim=2):
    """``steps`` random one-step transitions, ``chunk`` rows a store (N vehicles at once), updates run after each store."""
    rng = np.random.default_rng(0)
    for _ in range(steps // chunk):
        o = rng.standard_normal((chunk, obs_dim)).astype(np.float32)
        rows = {"obs": o, "act": rng.uniform(-1, 1, (chunk, act_dim)), "rew": rng.standard_normal(chunk),
                "next_obs": o, "done": np.zeros(chunk), "discount": np.full(chunk, 0.99)}
        agent.observe_rows([rows])
        agent.maybe_update()


def test_the_update_to_data_ratio_is_counted_over_rows_stored_many_at_a_time():
    """L2F's ratio (one critic update every 10 env steps, one actor update every 20: update_every 10,
    policy_delay 2) holds whether the rows come one at a time or 16 vehicles at once, after the warm-up."""
    cfg = dataclasses.replace(TD3_SMALL, update_every=10, gradient_steps=1, policy_delay=2, warmup_steps=200,
                              batch_size=16)
    counts = []
    for chunk in (1, 16, 80):
        agent = DDPG(4, 2, cfg, seed=0)
        feed(agent, 2400, chunk)
        assert agent.env_steps == 2400 and agent.updates_owed == 0
        counts.append((agent.updates, agent.actor_updates))
    assert counts == [(220, 110)] * 3                # (2400 − 200) / 10 critic updates, half of them with the actor
    ratio = dataclasses.replace(cfg, update_every=1, gradient_steps=4, warmup_steps=0)    # 4 per step
    agent = DDPG(4, 2, ratio, seed=0)
    feed(agent, 64, 16)
    assert agent.updates == 4 * (64 - 15)           # from the step the replay holds a batch (16 rows) on


def test_n_step_rows_of_n_vehicles_are_each_episodes_n_step_rows():
    """NStepRows over 5 vehicles flying episodes of different lengths, ending terminated or
    truncated, one of them pausing (no step) now and then: every episode's rows are
    n_step_rows' rows of that episode (the same returns, bootstrap states, discounts, done)."""
    from agent.learner.replay import NStepRows
    n, gamma, N = 3, 0.9, 5
    rng = np.random.default_rng(4)
    acc = NStepRows(N, 2, 1, n, gamma)
    episodes = [[] for _ in range(N)]          # per vehicle: finished episodes as (obs, act, rew, next_obs, terminated)
    open_ = [([], [], [], [], []) for _ in range(N)]
    got = []
    t = 0
    while min(len(e) for e in episodes) < 4:
        obs = rng.standard_normal((N, 2)).astype(np.float32)
        act = rng.uniform(-1, 1, (N, 1)).astype(np.float32)
        rew, nxt = rng.standard_normal(N), rng.standard_normal((N, 2)).astype(np.float32)
        passes = (rng.random(N) < 0.3).astype(np.float64)
        valid = rng.random(N) > 0.1
        term = valid & (rng.random(N) < 0.08)
        trunc = valid & ~term & (rng.random(N) < 0.05)
        out = acc.push(obs, act, rew, nxt, term, trunc, valid, passes=passes)
        got += [np.r_[out["obs"][i], out["act"][i], out["rew"][i], out["next_obs"][i], out["done"][i],
                      out["discount"][i], out["passes"][i]].astype(np.float64) for i in range(len(out["rew"]))]
        for i in np.flatnonzero(valid):
            for seq, x in zip(open_[i], (obs[i], act[i], rew[i], nxt[i], passes[i])):
                seq.append(x)
            if term[i] or trunc[i]:
                episodes[i].append((*open_[i], bool(term[i])))
                open_[i] = ([], [], [], [], [])
        t += 1
    want = []
    for i in range(N):
        for o, a, r, nx, p, terminated in episodes[i]:
            P = n_step_rows(p, terminated, gamma, n)        # the passes are summed as the rewards are
            for k, (R, j, g, done) in enumerate(n_step_rows(r, terminated, gamma, n)):
                want.append(np.r_[o[k], a[k], R, nx[j], float(done), g, P[k][0]].astype(np.float64))
        for k in range(max(0, len(open_[i][2]) - n + 1)):            # open episodes: their full rows so far
            o, a, r, nx, p = open_[i]
            R = sum(gamma ** m * r[k + m] for m in range(n))
            P = sum(gamma ** m * p[k + m] for m in range(n))
            want.append(np.r_[o[k], a[k], R, nx[k + n - 1], 0.0, gamma ** n, P].astype(np.float64))
    order = lambda rows: np.array(rows)[np.lexsort(np.array(rows)[:, :3].T)]    # noqa: E731  (by the state)
    assert len(got) == len(want) > 100
    np.testing.assert_allclose(order(got), order(want), rtol=1e-6, atol=1e-6)
    assert np.count_nonzero(np.array(got)[:, -1]) > 30              # the passes column is not all zero


def test_the_pass_curriculum_weight_rises_from_zero_to_its_weight_between_its_steps():
    cfg = dataclasses.replace(SMALL, curriculum_pass_penalty=4.0, curriculum_steps=(100, 300))
    agent = DDPG(4, 2, cfg, seed=0)
    weights = []
    for steps in (0, 100, 150, 200, 300, 10_000):
        agent.env_steps = steps
        weights.append(agent.pass_weight)
    assert weights == [0.0, 0.0, 1.0, 2.0, 4.0, 4.0]
    assert DDPG(4, 2, dataclasses.replace(cfg, curriculum_pass_penalty=0.0), seed=0).pass_weight == 0.0
    with pytest.raises(ConfigError, match="curriculum_steps"):
        load_preset("td3", {"agent": {"curriculum_steps": [300, 100]}})


def test_the_pass_curriculum_charges_every_stored_row_at_update_time():
    """A learner with the curriculum at weight w, fed rows (R, P), makes exactly the updates of a
    learner without it fed (R − w·P, 0): the rows already stored are charged at the weight of the
    update, not at the weight of the moment they were stored (values exact in float32)."""
    rng = np.random.default_rng(3)
    obs, nxt = rng.standard_normal((64, 4)).astype(np.float32), rng.standard_normal((64, 4)).astype(np.float32)
    act = rng.uniform(-1, 1, (64, 2)).astype(np.float32)
    rew = rng.choice([-1.25, 0.5, 2.0], 64)
    passes = rng.choice([0.0, 0.5, 1.0], 64)
    done = (rng.random(64) < 0.2).astype(np.float64)
    w = 2.0
    cfg = dataclasses.replace(SMALL, algorithm="td3", policy_delay=2, warmup_steps=0, batch_size=16, curriculum_steps=(0, 0))
    charged = DDPG(4, 2, dataclasses.replace(cfg, curriculum_pass_penalty=w), seed=7)
    recomputed = DDPG(4, 2, cfg, seed=7)
    charged.replay.add_rows(obs, act, rew, nxt, done, passes=passes)
    recomputed.replay.add_rows(obs, act, rew - w * passes, nxt, done)
    for agent in (charged, recomputed):
        agent.env_steps = 64                                 # past the ramp: w in force
        for _ in range(5):
            agent.update()
    assert charged.pass_weight == w and recomputed.pass_weight == 0.0
    for a, b in zip(charged.critic.parameters(), recomputed.critic.parameters()):
        assert torch.equal(a, b)
    uncharged = DDPG(4, 2, dataclasses.replace(cfg, curriculum_pass_penalty=w, curriculum_steps=(1000, 2000)), seed=7)
    uncharged.replay.add_rows(obs, act, rew, nxt, done, passes=passes)
    uncharged.env_steps = 64                                 # before the ramp: no charge, a different update
    for _ in range(5):
        uncharged.update()
    assert not all(torch.equal(a, b) for a, b in zip(uncharged.critic.parameters(), recomputed.critic.parameters()))


def test_the_replay_keeps_its_passes_through_a_checkpoint_and_reads_older_files_as_passless():
    from agent.learner.replay import ReplayBuffer
    buf = ReplayBuffer(2, 1, 10)
    buf.add_rows(np.ones((3, 2), np.float32), np.zeros((3, 1), np.float32), [1.0, 2.0, 3.0],
                 np.ones((3, 2), np.float32), [0, 0, 1], passes=[0.0, 1.0, 0.9])
    state = buf.state_dict()
    back = ReplayBuffer(2, 1, 10)
    back.load_state_dict(state)
    np.testing.assert_array_equal(back.passes[:3], np.float32([0.0, 1.0, 0.9]))
    old = {k: v for k, v in state.items() if k != "passes"}
    back.passes[:] = 7.0
    back.load_state_dict(old)
    np.testing.assert_array_equal(back.passes[:3], 0.0)


def test_every_shipped_preset_names_every_learner_key_and_loads():
    from agent.learner.config import preset_names, read_preset
    keys = {f.name for f in dataclasses.fields(DDPGConfig)}
    for name in preset_names():
        assert set(read_preset(name)["agent"]) == keys, name
        load_preset(name)


def test_a_cut_between_steps_closes_each_step_once():
    """Episodes cut between pushes (before an evaluation) give each flown step exactly one row:
    the rows of a truncated episode of that length (a full window's oldest row went out already)."""
    from agent.learner.replay import NStepRows
    n, gamma, N = 3, 0.9, 2
    rng = np.random.default_rng(5)
    for T in (1, 2, 3, 4, 7):
        acc = NStepRows(N, 2, 1, n, gamma)
        rews, got = [], []
        for _ in range(T):
            r = rng.standard_normal(N)
            rews.append(r)
            out = acc.push(rng.standard_normal((N, 2)), rng.uniform(-1, 1, (N, 1)), r,
                           rng.standard_normal((N, 2)), np.zeros(N, bool), np.zeros(N, bool))
            got += list(zip(out["vehicle"], out["rew"]))
        out = acc.cut(rng.standard_normal((N, 2)))
        got += list(zip(out["vehicle"], out["rew"]))
        for i in range(N):
            mine = sorted(float(R) for v, R in got if v == i)
            want = sorted(R for R, _, _, _ in n_step_rows([r[i] for r in rews], False, gamma, n))
            assert mine == pytest.approx(want), (T, i)
