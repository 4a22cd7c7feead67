"""The torch-free flying path (agent/pilots/policy.py, agent/learner/checkpoint.py read_arrays) against torch itself."""
import dataclasses
import pickle
import subprocess
import zipfile

import numpy as np
import pytest
import torch

from agent.cli import fly
from agent.pilots import policy
from agent.learner import checkpoint
from agent.learner.checkpoint import CheckpointError
from agent.learner.config import DDPGConfig
from agent.learner.ddpg import DDPG
from agent.pilots.policy import MLPPolicy

SMALL = dataclasses.replace(DDPGConfig(), actor_hidden=(32, 32), critic_hidden=(32, 32), replay_size=500,
                            batch_size=16)


def same(ours, theirs, where="state"):
    """``ours`` (read_arrays) is ``theirs`` (torch.load) with every tensor an equal numpy array."""
    if isinstance(theirs, torch.Tensor):
        assert isinstance(ours, np.ndarray), where
        assert ours.dtype == theirs.numpy().dtype and ours.shape == tuple(theirs.shape), where
        assert np.array_equal(ours, theirs.numpy()), where
    elif isinstance(theirs, dict):
        assert ours.keys() == theirs.keys(), where
        for k in theirs:
            same(ours[k], theirs[k], f"{where}/{k}")
    elif isinstance(theirs, (list, tuple)):
        assert type(ours) is type(theirs) and len(ours) == len(theirs), where
        for i, (a, b) in enumerate(zip(ours, theirs)):
            same(a, b, f"{where}[{i}]")
    else:
        assert ours == theirs and type(ours) is type(theirs), where


def test_read_arrays_reads_what_torch_load_reads(tmp_path):
    """Every tensor kind a checkpoint holds (float weights, optimizer steps, a uint8 generator
    state, bool and float replay columns, a non-contiguous view) comes back with its dtype and values."""
    agent = DDPG(5, 2, dataclasses.replace(SMALL, algorithm="td3", twin_min_weight=0.5), seed=3)
    rng = np.random.default_rng(0)
    for _ in range(40):
        agent.observe(rng.normal(size=5).astype(np.float32), rng.uniform(-1, 1, 2), float(rng.normal()),
                      rng.normal(size=5).astype(np.float32), bool(rng.random() < 0.2))
    agent.update()                                        # optimizer states exist
    path = tmp_path / "full.pt"
    agent.save(path, include_replay=True, extra={"view": torch.arange(12.0).reshape(3, 4).t(), "n": [1, 2.5, "x"]})
    same(checkpoint.read_arrays(path), torch.load(path, weights_only=True))
    shipped = fly.default_policy_path()
    same(checkpoint.read_arrays(shipped), torch.load(shipped, weights_only=True))


def test_read_arrays_rejects_damaged_files_and_foreign_code(damaged_checkpoints, tmp_path):
    good, bad_files, other = damaged_checkpoints
    assert checkpoint.read_arrays(good)["obs_dim"] == 5
    for bad in bad_files:
        with pytest.raises(CheckpointError, match=bad.name):
            checkpoint.read_arrays(bad)
    with pytest.raises(CheckpointError, match="other.pt: not a DDPG checkpoint"):
        checkpoint.read_arrays(other)
    # a pickle that would call a function on load: refused, not run
    evil = tmp_path / "evil.pt"
    with zipfile.ZipFile(evil, "w") as z:
        # (subprocess.call, not print: once Ray is imported, builtins.print is Ray's own safe_print)
        z.writestr("archive/data.pkl", pickle.dumps({"format": checkpoint.CHECKPOINT_FORMAT, "x": subprocess.call}))
    with pytest.raises(CheckpointError, match="subprocess.call is not allowed"):
        checkpoint.read_arrays(evil)


@pytest.mark.parametrize("hidden", [(64, 64), (400, 300), (8,)])
def test_mlp_policy_is_the_torch_actor_in_float32(hidden):
    agent = DDPG(24, 3, dataclasses.replace(DDPGConfig(), actor_hidden=hidden), seed=2)
    with torch.no_grad():                                 # weights away from the tiny initial output layer
        for p in agent.actor.parameters():
            p.add_(0.2 * torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())))
    obs = np.random.default_rng(1).normal(size=(37, 24)).astype(np.float32)
    ours = MLPPolicy.of(agent.actor).act_rows(obs)
    with torch.no_grad():
        theirs = agent.actor(torch.from_numpy(obs)).numpy()
    assert ours.shape == (37, 3) and ours.dtype == np.float64
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=2e-5)   # float32 sums in another order
    assert np.abs(ours).max() > 0.1                       # not a comparison of near-zero outputs


def test_mlp_policy_rows_are_the_same_bits_in_any_batch_at_any_place():
    """What makes 1 and N vehicles (or workers) fly the same evaluation: a row's action does not
    depend on the other rows nor on its place among them (rows of 15 floats: rows at every
    alignment)."""
    for obs_dim, hidden in ((24, (64, 64)), (24, (400, 300)), (15, (50, 30))):
        agent = DDPG(obs_dim, 3, dataclasses.replace(DDPGConfig(), actor_hidden=hidden), seed=1)
        pilot = MLPPolicy.of(agent.actor)
        rng = np.random.default_rng(0)
        obs = rng.normal(size=(37, obs_dim)).astype(np.float32)
        alone = np.concatenate([pilot.act_rows(obs[i:i + 1]) for i in range(len(obs))])
        assert np.array_equal(pilot.act_rows(obs), alone)
        for _ in range(30):
            pick = rng.permutation(len(obs))[:int(rng.integers(1, len(obs) + 1))]
            assert np.array_equal(pilot.act_rows(obs[pick]), alone[pick])
        assert np.array_equal(pilot.act(obs[3]), alone[3])


def test_load_flies_the_actor_or_the_target_actor_the_config_names(tmp_path):
    for flag in (False, True):
        agent = DDPG(6, 3, dataclasses.replace(SMALL, fly_target_actor=flag), seed=4)
        with torch.no_grad():
            for p in agent.actor.parameters():
                p.add_(0.5)                               # μ differs from μ'
        agent.env_steps = 1234
        agent.save(tmp_path / "p.pt", extra={"kind": policy.POLICY_KIND})
        loaded = policy.load(tmp_path / "p.pt")
        obs = np.random.default_rng(0).normal(size=(4, 6)).astype(np.float32)
        flies = agent.actor_target if flag else agent.actor
        assert np.array_equal(loaded.policy.act_rows(obs), MLPPolicy.of(flies).act_rows(obs))
        assert (loaded.algorithm, loaded.env_steps, loaded.fly_target_actor, loaded.obs_dim) == ("ddpg", 1234, flag, 6)
        assert loaded.extra == {"kind": policy.POLICY_KIND}


def test_mlp_policy_refuses_layers_that_do_not_chain():
    with pytest.raises(ValueError, match="do not chain"):
        MLPPolicy([(np.zeros((8, 4)), np.zeros(8)), (np.zeros((3, 7)), np.zeros(3))])
    with pytest.raises(ValueError, match="actor's parameters"):
        MLPPolicy.from_state_dict({"hidden.0.weight": np.zeros((8, 4))})
