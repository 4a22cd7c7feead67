"""The trainer's pieces driven in-process over a real `sitl-run --lockstep` (agent/training/trainer.py; conftest's `link`)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from agent.mdp import evaluate
from agent.learner import checkpoint
from agent.learner.config import load_preset
from agent.learner.ddpg import DDPG
from agent.vehicles.env import SitlEnv
from agent.mdp.task import load_task_config
from agent.training.trainer import RunSettings, Trainer
from conftest import td_error

SEED = 3


def tiny_agent(obs_dim: int) -> DDPG:
    cfg = load_preset("td3", {"agent": {"actor_hidden": [32, 32], "critic_hidden": [32, 32], "batch_size": 64,
                                        "warmup_steps": 200, "update_every": 1}})     # enough updates in 1,500 steps
    return DDPG(obs_dim, 3, cfg, seed=SEED)


@pytest.fixture(scope="module")
def run(link, tmp_path_factory):
    """1,500 env steps of the default task and the td3 preset (tiny nets), one evaluation."""
    task = load_task_config()
    env = SitlEnv(link, task, compute_t_min=False, training=True)
    env.reset(seed=SEED)
    agent = tiny_agent(env.observation_space.shape[0])
    initial = tiny_agent(env.observation_space.shape[0])           # the agent as it starts, kept untrained
    for name, state in agent.networks().items():           # the same seed: the very same initial weights
        assert all(torch.equal(state[key], initial.networks()[name][key]) for key in state), name
    out = tmp_path_factory.mktemp("trainer")
    trainer = Trainer(env, agent, task, out, RunSettings(steps=1500, eval_every=1000, eval_episodes=3),
                      {"seed": SEED, "preset": "td3", "udp": link.address, "init": None})
    trainer.run()
    return trainer, initial


def test_training_episodes_follow_the_train_part(run):
    trainer, _ = run
    task = trainer.task
    assert trainer.state["episodes"] > 5 and trainer.agent.env_steps >= 1500
    # the replay holds 3-step rows: interior rows bootstrap with γ³, rows at an episode's end with fewer
    gamma = trainer.agent.cfg.gamma
    d = trainer.agent.replay.discount[:trainer.agent.env_steps].astype(np.float64)
    allowed = np.array([gamma, gamma ** 2, gamma ** 3])
    assert np.abs(d[:, None] - allowed[None, :]).min(axis=1).max() < 1e-6
    assert np.mean(np.isclose(d, gamma ** 3)) > 0.8
    # training's own rules: an 8 s truncation, no divergence (no training episode ends "diverged")
    rows = trainer.curves.episodes_path.read_text().splitlines()[1:]
    reasons = {r.split(",")[5] for r in rows}
    assert "diverged" not in reasons and reasons <= {"success", "timeout", "crash", "tilted", "lost"}
    assert max(float(r.split(",")[4]) for r in rows) <= task.train.rules["time_limit_s"] + 1e-6


def test_the_learning_signal(run):
    """On the same fixed rows of the collected data, the TD error of the critic against its own target
    networks (the loss it descends) fell: the untrained agent's against its own targets before, the
    trained agent's against its own after. And the actor moved toward what its critic values: the
    trained critic rates the trained actor's actions above the initial actor's on the visited states."""
    trainer, initial = run
    agent = trainer.agent
    batch = agent.replay.sample(1000, np.random.default_rng(0))
    before, after = td_error(initial, batch), td_error(agent, batch)
    assert after < 0.2 * before, (before, after)
    obs = torch.from_numpy(batch[0])
    with torch.no_grad():
        q_trained = float(agent.critic(obs, agent.actor(obs))[0].mean())
        q_initial = float(agent.critic(obs, initial.actor(obs))[0].mean())
    assert q_trained > q_initial, (q_trained, q_initial)


def test_every_update_the_schedule_owes_runs(run):
    """One update per env step past the 200-step warm-up (update_every 1), run while the vehicle
    flies the next decision (Trainer.vector_step), the last ones at the end: none left owed."""
    agent = run[0].agent
    assert agent.env_steps == 1500 and agent.updates_owed == 0 and agent.updates == 1500 - 200


def test_evaluation_flies_the_held_out_starts_under_the_thesis_rules(run):
    trainer, _ = run
    summary = trainer.evaluate()
    task = trainer.task
    assert summary["episodes"] == 3 and summary["scenario"]["time_limit_s"] == 30.0
    starts = evaluate.heldout_starts(task, 3, SEED)
    assert trainer.eval_starts == starts
    for s in starts:
        assert math.dist(s, task.target_ned) == pytest.approx(task.radius_m)
    # the evaluation leaves the env in training mode, with its running episode counters untouched
    assert trainer.env.training and not trainer.env.compute_t_min
    assert trainer.state["evals"] == 1 and (trainer.out / "best.pt").exists()


def test_policy_facts_say_what_flew(run):
    trainer, _ = run
    facts = trainer.policy_facts()
    assert facts["algorithm"] == "td3" and facts["preset"] == "td3" and facts["demonstrations"] == 0
    assert facts["env_steps"] == trainer.agent.env_steps
    assert facts["observation"]["attitude"] == "rotation" and facts["observation"]["dim"] == 24
    saved = checkpoint.read(trainer.out / "last.pt")["extra"]["policy"]
    assert saved == facts


def test_the_thesis_preset_trains_on_thesis_episodes(link):
    """--preset thesis: every training episode is a thesis episode (sphere, at rest, the §3.1 rules)."""
    from agent.learner.config import read_preset
    task = load_task_config(preset=read_preset("thesis"))
    assert task.training() == task and task.obs_attitude == "euler" and task.action_moment_scale == 1.0
    env = SitlEnv(link, task, compute_t_min=False, training=True)
    env.reset(seed=1)
    for _ in range(5):
        env.reset()
        assert math.dist(env.start, env.target) == pytest.approx(10.0) and env.motion.at_rest
    assert env.rules.divergence and env.rules.reward_model == "model1" and env.rules.time_limit_s == 30.0
    assert dataclasses.asdict(load_preset("thesis"))["algorithm"] == "ddpg"


def test_init_copies_the_networks_of_a_checkpoint_and_refuses_other_ones(tmp_path):
    """agent-train --init: the same networks are copied; DDPG's one critic cannot take TD3's two."""
    from agent.learner.checkpoint import CheckpointError
    from agent.cli.train import init_weights
    source = tiny_agent(24)
    source.save(tmp_path / "src.pt")
    fresh = DDPG(24, 3, source.cfg, seed=SEED + 1)
    init_weights(fresh, str(tmp_path / "src.pt"))
    for name, net in source.networks().items():
        for key, value in net.items():
            assert torch.equal(value, fresh.networks()[name][key]), (name, key)
    assert fresh.env_steps == 0 and fresh.updates == 0          # counters start fresh
    ddpg = DDPG(24, 3, dataclasses.replace(source.cfg, algorithm="ddpg"), seed=0)
    with pytest.raises(CheckpointError, match="networks do not fit"):
        init_weights(ddpg, str(tmp_path / "src.pt"))

