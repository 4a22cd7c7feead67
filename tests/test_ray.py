"""Ray workers (agent/vehicles/ray_workers.py) on a real two-node Ray cluster on this machine.

``ray.cluster_utils.Cluster`` starts a head node and a second node, one CPU each; two workers
must then land one on each node (SPREAD), each starting its own `sitl-run --lockstep` there.
Results must equal a local run's, a killed worker must be replaced, and without Ray installed
``--ray`` must say in one line how to install it. Ray is shut down at teardown.
"""
from __future__ import annotations

import sys
import time

import numpy as np
import pytest

from agent.mdp import evaluate
from agent.cli import fly
from agent.vehicles.fleet import Fleet
from agent.vehicles.rollouts import actor_policy, fly_episodes
from conftest import integration_fixture

# the CLI in a Python where ``import ray`` fails, as without the extra
WITHOUT_RAY = "import sys; sys.modules['ray'] = None; from agent.cli.{m} import main; sys.exit(main({argv!r}))"


@pytest.mark.parametrize("module,argv", [
    ("fly", ["--ray", "local", "--workers", "2", "--episodes", "2"]),
    ("train", ["--ray", "local", "--workers", "2", "--steps", "10"]),
])
def test_ray_without_the_extra_is_one_clear_line(module, argv, tmp_path, processes):
    argv = argv + (["--out", str(tmp_path)] if module == "train" else [])
    r = processes.run(sys.executable, "-c", WITHOUT_RAY.format(m=module, argv=argv), timeout=120)
    assert r.returncode == 1, r.stderr
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "pip install" in lines[0] and "[ray]" in lines[0], r.stderr
    assert "Traceback" not in r.stderr


@integration_fixture(scope="module")
def cluster():
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False,
                                                      "object_store_memory": 80 * 2 ** 20})
    c.add_node(num_cpus=1, object_store_memory=80 * 2 ** 20)
    c.wait_for_nodes(timeout=120)
    ray.init(address=c.address, configure_logging=False)
    try:
        yield ray, c
    finally:
        ray.shutdown()
        c.shutdown()


@pytest.fixture(scope="module")
def shipped():
    """The shipped policy: its task and extra as agent-fly reads them, the learner the workers rebuild."""
    from agent.learner.make import from_checkpoint
    task, _, _, extra = fly.load_pilot(fly.build_parser().parse_args(["--udp", "1"]), None)
    agent, _ = from_checkpoint(fly.default_policy_path(), acting=True)
    return task, agent, extra


def test_workers_land_on_both_nodes_and_evaluate_as_a_local_run(cluster, shipped, sitl):
    from agent.vehicles import ray_workers
    ray, c = cluster
    task, agent, extra = shipped
    items = [(k, s, None) for k, s in enumerate(evaluate.heldout_starts(task, 6, 8, stream=fly.FLY_STREAM))]

    vehicle = sitl("--lockstep", "--no-record")
    fleet = Fleet.connect([f"127.0.0.1:{vehicle.port}"], task)
    fleet.envs[0].obs_builder.load_state_dict(extra["observation"])
    fleet.envs[0].obs_builder.freeze()
    try:
        local = fly_episodes(fleet, actor_policy(agent.flying_actor), items)   # the target actor: fly_target_actor
    finally:
        fleet.close()

    spec = ray_workers.WorkerSpec.of(task, agent, 8, task.action_repeat, extra["observation"])
    rollouts = ray_workers.RayRollouts("auto", 2, spec, agent, timeout_s=240)
    try:
        nodes = {p["node_id"] for p in rollouts.places}
        assert len(nodes) == 2 == len({n["NodeID"] for n in ray.nodes() if n["Alive"]})
        assert all(p["vehicle"].startswith("127.0.0.1:") for p in rollouts.places)    # loopback only
        remote = rollouts.evaluate(items)
    finally:
        rollouts.close()
    assert [(r.start, r.final_distance_m, r.t_s, r.reason, r.ret, r.steps) for r in remote] == \
           [(r.start, r.final_distance_m, r.t_s, r.reason, r.ret, r.steps) for r in local]
    assert evaluate.summarize(remote, task) == evaluate.summarize(local, task)


def test_training_batches_come_from_both_workers_and_a_killed_worker_is_replaced(cluster):
    from agent.vehicles import ray_workers
    from agent.learner.config import load_preset
    from agent.learner.ddpg import DDPG
    from agent.mdp.observation import ObservationBuilder
    from agent.mdp.task import load_task_config
    ray, _ = cluster
    task = load_task_config()
    cfg = load_preset("td3", {"agent": {"actor_hidden": [16, 16], "critic_hidden": [16, 16], "batch_size": 32,
                                        "warmup_steps": 50}})
    agent = DDPG(ObservationBuilder(task).obs_dim, 3, cfg, seed=1)
    spec = ray_workers.WorkerSpec.of(task, agent, 1, task.action_repeat, batch_steps=40)
    messages = []
    rollouts = ray_workers.RayRollouts("auto", 2, spec, agent, sync_every=10, timeout_s=240, log=messages.append)
    try:
        seen = set()
        for _ in range(30):
            for ep in rollouts.next_episodes():
                agent.observe_episode(ep.obs, ep.actions, ep.rewards, ep.next_obs, ep.terminated)
                seen.add(ep.vehicle)
            if seen == {0, 1} and rollouts._version > 1:
                break
        assert seen == {0, 1} and agent.updates > 0
        assert rollouts._version > 1                 # weights went out again as the learner updated
        ray.kill(rollouts.workers[0])                # the actor dies (its vehicle with it)
        steps_before, after = agent.env_steps, set()
        deadline = time.monotonic() + 180.0              # a new worker starts its vehicle and torch: slow under load
        while time.monotonic() < deadline:
            for ep in rollouts.next_episodes():
                agent.observe_episode(ep.obs, ep.actions, ep.rewards, ep.next_obs, ep.terminated)
                after.add(ep.vehicle)
            if rollouts.restarts and after == {0, 1}:
                break
        assert rollouts.restarts == 1 and after == {0, 1} and agent.env_steps > steps_before
        assert any("Ray worker 0 failed" in m and "restarting it" in m for m in messages), messages
        assert all(b["round_s"] >= b["busy_s"] > 0 for b in rollouts.batches)
        assert np.isfinite([b["round_s"] - b["busy_s"] for b in rollouts.batches]).all()
    finally:
        rollouts.close()
