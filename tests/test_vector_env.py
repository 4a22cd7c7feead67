"""The registered environments (agent/vehicles/envs.py) over real `sitl-run --lockstep` processes: the single
env and the vector env as gymnasium makes them, their checkers, and the vector env's autoreset (the
last transition of every episode reaches a replay buffer whole, as one vehicle alone gives it)."""
from __future__ import annotations

import dataclasses
import json
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env, data_equivalence
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import agent.vehicles.envs  # noqa: F401  (registers quadsitl/Goto-v0)
from agent.vehicles.env import SitlEnv
from agent.vehicles.link import Link
from agent.mdp.task import load_task_config
from agent.vehicles.vector_env import VehicleVectorEnv, final_observations

N = 3


@pytest.fixture(scope="module")
def three(sitl_module):
    """One sitl-run with three vehicles on one port (sysids 1..3)."""
    return sitl_module("--lockstep", "--no-record", "--vehicles", str(N))


@pytest.fixture(scope="module")
def alone(sitl_module):
    """A one-vehicle sitl-run: the reference every vehicle of the three must fly like."""
    return sitl_module("--lockstep", "--no-record")


def make_vec(port, **kw):
    return gym.make_vec("quadsitl/Goto-v0", num_envs=N, vectorization_mode="vector_entry_point", udp=port, **kw)


@pytest.mark.parametrize("training, t_min", [(False, True), (False, False), (True, False)])
def test_the_single_env_as_made_passes_gymnasium_and_sb3_checkers(three, training, t_min):
    env = gym.make("quadsitl/Goto-v0", udp=three.port, sysid=2, training=training, compute_t_min=t_min)
    try:
        assert isinstance(env.unwrapped, SitlEnv) and env.unwrapped.link.target == (2, 1)
        check_env(env)
        sb3_check_env(env)
    finally:
        env.close()


def test_an_episode_end_without_t_min_has_an_info_equal_to_itself(three):
    """No NaN in info (what broke gymnasium's determinism checks with T_min off): two equal
    episodes end with equal infos, plain JSON values."""
    task = dataclasses.replace(load_task_config(), time_limit_s=0.1)
    env = gym.make("quadsitl/Goto-v0", udp=three.port, task=task, compute_t_min=False)
    try:
        ends = []
        for _ in range(2):
            env.reset(options={"start": (0.0, 5.0, -30.0)})
            truncated = False
            while not truncated:
                _, _, terminated, truncated, info = env.step(np.zeros(3, dtype=np.float32))
                assert not terminated
            ends.append(info)
        assert ends[0]["reason"] == "timeout" and "T_min" not in ends[0]
        assert data_equivalence(ends[0], ends[1]) and json.loads(json.dumps(ends[0])) == ends[0]
    finally:
        env.close()


def test_make_vec_gives_a_vector_env_with_the_spaces_seeding_and_info_layout_gymnasium_expects(three):
    with warnings.catch_warnings():
        warnings.simplefilter("error")                   # make_vec warns about missing autoreset metadata
        envs = make_vec(three.port, training=True)
    try:
        assert isinstance(envs, VehicleVectorEnv) and envs.num_envs == N
        assert envs.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
        assert envs.observation_space == batch_space(envs.single_observation_space, N)
        assert envs.action_space == batch_space(envs.single_action_space, N)
        assert sorted(env.link.target[0] for env in envs.envs) == [1, 2, 3]
        obs, info = envs.reset(seed=4)
        again, info2 = envs.reset(seed=4)
        other, _ = envs.reset(seed=5)
        assert obs.dtype == np.float32 and obs.shape == (N, envs.single_observation_space.shape[0])
        assert envs.observation_space.contains(obs)
        assert data_equivalence(obs, again) and data_equivalence(info, info2) and not np.array_equal(obs, other)
        assert len({tuple(o[:3]) for o in obs}) == N                  # each vehicle its own start
        actions = envs.action_space.sample()
        obs, reward, terminated, truncated, info = envs.step(actions)
        assert envs.observation_space.contains(obs)
        assert reward.shape == terminated.shape == truncated.shape == (N,)
        assert reward.dtype == np.float64 and terminated.dtype == truncated.dtype == np.bool_
        for key in ("reason", "distance", "t", "success", "steps"):
            assert info[key].shape == (N,) and info["_" + key].all()
        assert (info["steps"] == envs.envs[0].action_repeat).all()
    finally:
        envs.close()


def test_meanwhile_runs_once_a_control_period_while_its_commands_are_in_flight(three):
    """The caller's work (the trainer's updates) runs after each period's commands went out and
    before their replies are taken: every vehicle has a step in flight then, and the results are
    those of a step without it."""
    calls, outs = [], []
    for hooked in (False, True):
        envs = make_vec(three.port, training=True)
        try:
            if hooked:
                envs.meanwhile = lambda period, periods: calls.append(
                    (period, periods, [env.link._pending is not None for env in envs.envs]))
            K = envs.envs[0].action_repeat
            envs.reset(seed=7)
            outs.append([envs.step(np.full((N, 3), 0.1)) for _ in range(3)])
        finally:
            envs.close()
    assert K == 2 and calls == [(p, K, [True] * N) for _ in range(3) for p in range(K)]
    for a, b in zip(*outs):
        assert all(np.array_equal(x, y) for x, y in zip(a[:4], b[:4]))


def transitions(obs0, actions, step):
    """(obs, action, reward, next obs, terminated, truncated) of one env's episode."""
    out, obs = [], obs0
    for a in actions:
        nxt, r, terminated, truncated, _ = step(a)
        out.append((obs, a, r, nxt, terminated, truncated))
        obs = nxt
        if terminated or truncated:
            break
    return out


def test_autoreset_stores_each_episodes_last_transition_as_one_vehicle_alone_flies_it(three, alone):
    """Three vehicles, three episodes that end differently (success, time limit, a longer one going
    on): a replay buffer fed with final_observations gets, row by row, exactly the transitions a
    one-vehicle SitlEnv gives for the same start and actions, terminated vs truncated included;
    the step an episode ends already carries the next episode's first observation."""
    task = dataclasses.replace(load_task_config(), time_limit_s=0.3, action_repeat=2)
    target = np.array(task.target_ned)
    starts = np.array([target + (0.0, 0.0, -0.56), target + (0.0, 4.0, 0.0), target + (3.0, 0.0, 1.0)])
    plan = [np.array([-1.0, 0.0, 0.0]), np.zeros(3), np.array([0.3, 0.2, -0.1])]   # descend onto it, hover, drift
    envs = make_vec(three.port, task=task, compute_t_min=False)
    stored = {i: [] for i in range(N)}          # the replay buffer: one vehicle's rows in order
    try:
        obs, _ = envs.reset(seed=1, options={"start": starts})
        first_ended = {}
        for k in range(12):
            actions = np.stack(plan)
            nxt, reward, terminated, truncated, info = envs.step(actions)
            next_obs = final_observations(nxt, terminated, truncated, info)
            for i in range(N):
                if i not in first_ended:
                    stored[i].append((obs[i], actions[i], reward[i], next_obs[i], terminated[i], truncated[i]))
                if (terminated[i] or truncated[i]) and i not in first_ended:
                    first_ended[i] = k
                    assert info["_final_obs"][i] and not np.array_equal(info["final_obs"][i], nxt[i])
                    assert info["final_info"]["reason"][i] == ("success" if terminated[i] else "timeout")
                    # the observation returned is the next episode's first: its vehicle just reset there
                    env = envs.envs[i]
                    assert env.stepper.steps[i] == 0 and info["steps"][i] == 0 and info["reason"][i] is None
                    np.testing.assert_allclose(nxt[i][:3] * task.obs_pos_bound_m, env.start - target, atol=1e-5)
            obs = nxt
        assert first_ended[0] < first_ended[1] and stored[0][-1][4] and stored[1][-1][5] and not stored[1][-1][4]
    finally:
        envs.close()
    link = Link(alone.port, reply_timeout_s=0.2)
    link.connect()
    try:
        ref = SitlEnv(link, task, compute_t_min=False)
        for i in range(N):
            o0, _ = ref.reset(options={"start": starts[i]})
            want = transitions(o0, [plan[i]] * 12, ref.step)
            got = stored[i][:len(want)]
            assert len(got) == len(want) and all(np.array_equal(x, y) for g, w in zip(got, want) for x, y in zip(g, w)), i
            assert i == 2 or len(stored[i]) == len(want)            # the ended ones stored exactly their episode
    finally:
        link.close()


def test_a_vehicle_of_many_flies_bit_for_bit_as_one_alone(three, alone):
    """The same reset and commands over the link: each of the three vehicles of one process gives
    the states a one-vehicle sitl-run gives, stepped together in one datagram a round."""
    from agent.vehicles.links import Links
    rng = np.random.default_rng(8)
    commands = rng.uniform(-0.5, 0.5, size=(60, N, 3))
    starts = [(1.0, 2.0, -20.0), (-3.0, 0.5, -12.0), (0.0, -4.0, -25.0)]
    links = Links.discover(three.port, N)
    try:
        for link, start in zip(links, starts):
            link.reset(start, 0.2)
            link.reset_motion((1.0, -0.5, 0.2), 0.1, -0.1, 0.3, 0.0)
        together = [[] for _ in range(N)]
        for c in commands:
            done, failed = links.step(list(range(N)), c.tolist())
            assert not failed
            for i in range(N):
                together[i].append(done[i])
    finally:
        links.close()
    link = Link(alone.port)
    link.connect()
    try:
        for i, start in enumerate(starts):
            link.reset(start, 0.2)
            link.reset_motion((1.0, -0.5, 0.2), 0.1, -0.1, 0.3, 0.0)
            own = [link.step(*c) for c in commands[:, i].tolist()]
            assert [s[1:] for s in own] == [s[1:] for s in together[i]]
    finally:
        link.close()


@pytest.mark.integration
def test_a_killed_vehicle_process_comes_back_as_interrupted_episodes_and_the_env_goes_on(tmp_path):
    """One spawned sitl-run --vehicles 2, killed mid-episode: that step returns both rows truncated
    with info["interrupted"] (reward 0, final_obs their last observation), the spawner restarted
    the process, and the next episodes run on it."""
    import os
    import signal

    from agent.vehicles.fleet import Fleet
    from agent.vehicles.spawn import SpawnedVehicles
    with SpawnedVehicles(2, log_dir=tmp_path, record=False) as spawned:
        fleet = Fleet.connect(spawned.addresses, load_task_config(), n=2, revive=spawned.restart, reconnect_s=20.0,
                              reply_timeout_s=0.1, training=True, compute_t_min=False, log=lambda text: None)
        envs = VehicleVectorEnv(fleet)
        try:
            obs, _ = envs.reset(seed=3)
            for _ in range(3):
                obs, *_ = envs.step(np.zeros((2, 3)))
            old = spawned.procs[0].pid
            os.kill(old, signal.SIGKILL)
            nxt, reward, terminated, truncated, info = envs.step(np.zeros((2, 3)))
            assert truncated.all() and not terminated.any() and (reward == 0).all()
            assert info["_interrupted"].all() and all("stopped answering" in text for text in info["final_info"]["interrupted"])
            assert all(np.array_equal(info["final_obs"][i], obs[i]) for i in range(2))
            assert spawned.procs[0].pid != old and (info["steps"] == 0).all()       # a new episode each, restarted
            nxt, reward, terminated, truncated, info = envs.step(np.zeros((2, 3)))
            assert "interrupted" not in info and (info["steps"] == envs.envs[0].action_repeat).all()
        finally:
            envs.close()


def test_a_pass_that_misses_is_counted_once_where_closing_turns_to_opening(three):
    """Three vehicles coast north at 3 m/s past the target (hover command) at 1 m, 0.1 m and 4 m
    to its side: the 1 m pass counts once, at the step its closing speed turns to opening; the
    0.1 m one is a success (training's 0.35 m sphere), no pass; the 4 m one is outside the pass
    radius (3 m). What the learner's pass curriculum charges (agent.mdp.rewards.passed_of)."""
    from agent.mdp.task import Motion
    envs = make_vec(three.port, training=True)
    try:
        starts = [(-2.0, side, -30.0) for side in (1.0, 0.1, 4.0)]
        envs.reset(seed=0, options={"start": starts, "motion": [Motion(vel_ned=(3.0, 0.0, 0.0))] * N})
        passes, first_end, at = np.zeros(N), [None] * N, [None] * N
        for step in range(40):                                # 1.6 s: every closest approach is behind
            _, _, terminated, truncated, info = envs.step(np.zeros((N, 3)))
            assert info["_passes"].all()
            for i in range(N):
                if first_end[i] is None:
                    passes[i] += info["passes"][i]
                    if info["passes"][i]:
                        at[i] = step
                    if terminated[i] or truncated[i]:
                        first_end[i] = info["final_info"]["reason"][i]
        assert passes.tolist() == [1.0, 0.0, 0.0]
        assert first_end == [None, "success", None]
        assert 15 <= at[0] <= 18                              # the closest approach: 2 m at 3 m/s, 0.67 s, 16.7 decisions
    finally:
        envs.close()
