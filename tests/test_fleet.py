"""One pilot, N vehicles (agent/vehicles/fleet.py, agent/vehicles/rollouts.py) over real `sitl-run --lockstep` links.

The vehicles are real processes on free loopback ports; a vehicle "killed mid-run" is SIGKILLed
by the test (only processes the test started). Every wait is bounded by the links' retries and
the fleet's reconnect time.
"""
from __future__ import annotations

import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from agent.mdp import evaluate
from agent.cli import fly
from agent.learner.config import load_preset
from agent.learner.ddpg import DDPG
from agent.vehicles.fleet import Fleet, vehicle_addresses
from agent.vehicles.rollouts import TrainingRollouts, actor_policy, batch_policy, fly_episodes, vehicle_seed
from agent.vehicles.spawn import SpawnedVehicles, SpawnError
from agent.mdp.task import load_task_config
from sitl.launch import free_udp_port

EPISODES = 8


def udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_port_pair() -> int:
    """A free port P with P + 10 free too (--vehicles 2 flies PORT and PORT + 10)."""
    for _ in range(50):
        p = free_udp_port()
        if p + 10 < 65536 and udp_free(p + 10):
            return p
    raise AssertionError("no free port pair")


@pytest.fixture(scope="module")
def pair(sitl_module):
    """Two vehicles at P and P + 10, as `sitl-run --instance 0, 1` would place them."""
    base = free_port_pair()
    return [sitl_module("--lockstep", "--no-record", port=base), sitl_module("--lockstep", "--no-record",
                                                                              port=base + 10)]


@pytest.fixture(scope="module")
def shipped():
    """The shipped policy as agent-fly loads it: (task, its numpy pilot, extra)."""
    task, loaded, _, extra = fly.load_pilot(fly.build_parser().parse_args(["--udp", "1"]), None)
    return task, loaded.policy, extra


def fleet_of(addresses, task, extra=None, **kw) -> Fleet:
    fleet = Fleet.connect(addresses, task, **kw)
    if extra is not None:
        fleet.envs[0].obs_builder.load_state_dict(extra["observation"])
        fleet.envs[0].obs_builder.freeze()
    return fleet


def items_of(task, n=EPISODES, seed=3):
    starts = evaluate.heldout_starts(task, n, seed, stream=fly.FLY_STREAM)
    return [(k, s, None) for k, s in enumerate(starts)]


def as_rows(results):
    return [(r.start, r.final_distance_m, r.t_s, r.success, r.reason, r.T_min_s, r.ret, r.steps) for r in results]


# -- pure pieces -------------------------------------------------------------------------------------
def test_vehicle_addresses_follow_the_instance_ports():
    assert vehicle_addresses("14550", 3) == ["127.0.0.1:14550", "127.0.0.1:14560", "127.0.0.1:14570"]
    assert vehicle_addresses("10.0.0.2:15000", 2) == ["10.0.0.2:15000", "10.0.0.2:15010"]
    with pytest.raises(ValueError, match="65535"):
        vehicle_addresses(65530, 2)


def test_vehicle_seeds_keep_vehicle_zero_as_one_vehicle_had_it():
    assert vehicle_seed(7, 0) == int(np.random.SeedSequence([7, 1]).generate_state(1)[0])
    assert len({vehicle_seed(7, i) for i in range(8)}) == 8


# -- over real links ---------------------------------------------------------------------------------
def test_batched_stepping_keeps_each_vehicle_in_lockstep(pair):
    """Both commands go out before either reply is read; each vehicle steps exactly one control
    period per command, and the same commands from the same start give the same states."""
    task = load_task_config()
    fleet = fleet_of([f"127.0.0.1:{v.port}" for v in pair], task, action_repeat=1)
    try:
        start = (3.0, -4.0, -25.0)
        for env in fleet.envs:
            env.reset(options={"start": start})
        t0 = [env.state.t_ms for env in fleet.envs]
        dt_ms = round(fleet.envs[0].dt * 1000)
        same = np.array([0.3, 0.1, -0.2])
        for k in range(25):
            results, failed = fleet.step({0: same, 1: same})
            assert not failed and set(results) == {0, 1}
            assert [env.state.t_ms - t for env, t in zip(fleet.envs, t0)] == [dt_ms * (k + 1)] * 2
        assert fleet.envs[0].state == fleet.envs[1].state._replace(t_ms=fleet.envs[0].state.t_ms)
        results, _ = fleet.step({0: same, 1: -same})          # different commands, different flights
        assert not np.array_equal(results[0][0], results[1][0])
        results, _ = fleet.step({1: same})                   # a vehicle not asked does not step
        assert fleet.envs[0].state.t_ms - t0[0] == dt_ms * 26
        assert fleet.envs[1].state.t_ms - t0[1] == dt_ms * 27
    finally:
        fleet.close()


def test_a_decision_runs_each_vehicle_through_its_periods_and_stops_one_whose_episode_ends(pair):
    """action_repeat 3: each vehicle steps 3 control periods a decision, except one whose episode
    ends in between: it stops at that period (success), the other flies its 3."""
    task = dataclasses.replace(load_task_config(), radius_m=1.0, action_moment_scale=1.0)
    fleet = fleet_of([f"127.0.0.1:{v.port}" for v in pair], task, action_repeat=3, compute_t_min=False)
    try:
        target = np.array(task.target_ned)
        fleet.envs[0].reset(options={"start": target + (0.0, 0.0, -0.503)})    # 3 mm outside the sphere, above
        fleet.envs[1].reset(options={"start": target + (0.0, 0.9, 0.0)})
        t0 = [env.state.t_ms for env in fleet.envs]
        dt_ms = round(fleet.envs[0].dt * 1000)
        results, failed = fleet.step({0: np.array([-1.0, 0.0, 0.0]), 1: np.zeros(3)})
        assert not failed
        assert results[0][2] and results[0][4]["reason"] == "success" and results[0][4]["steps"] == 2
        assert results[1][4]["steps"] == 3 and not (results[1][2] or results[1][3])
        assert [env.state.t_ms - t for env, t in zip(fleet.envs, t0)] == [results[0][4]["steps"] * dt_ms, 3 * dt_ms]
    finally:
        fleet.close()


def test_a_step_cut_short_is_waited_out_and_the_vehicles_fly_on(pair):
    """A decision interrupted after its commands went out (Ctrl-C, SIGTERM) leaves steps in flight:
    a new command is refused until finish_steps has taken their replies; then each vehicle has
    stepped that one period and flies on (its next reset and step answer as usual)."""
    task = load_task_config()
    fleet = fleet_of([f"127.0.0.1:{v.port}" for v in pair], task, action_repeat=1)
    try:
        for env in fleet.envs:
            env.reset(options={"start": (3.0, -4.0, -25.0)})
        t0 = [env.state.t_ms for env in fleet.envs]
        links = fleet.stepper.links
        links.send_steps([0, 1], [(0.1, 0.0, 0.0)] * 2)        # the commands out, no reply read: cut short here
        with pytest.raises(RuntimeError, match="in flight"):
            links.send_steps([0], [(0.1, 0.0, 0.0)])
        fleet.finish_steps()
        dt_ms = round(fleet.envs[0].dt * 1000)
        assert [env.link.state.t_ms - t for env, t in zip(fleet.envs, t0)] == [dt_ms, dt_ms]
        fleet.finish_steps()                                   # nothing in flight: returns at once
        for env in fleet.envs:
            env.reset(options={"start": (3.0, -4.0, -25.0)})
        results, failed = fleet.step({0: np.zeros(3), 1: np.zeros(3)})
        assert not failed and set(results) == {0, 1}
    finally:
        fleet.close()


def test_an_evaluation_gives_the_same_episodes_on_one_or_two_vehicles(pair, shipped):
    task, pilot, extra = shipped
    addresses = [f"127.0.0.1:{v.port}" for v in pair]
    one = fleet_of(addresses[:1], task, extra)
    try:
        alone = fly_episodes(one, actor_policy(pilot), items_of(task))
    finally:
        one.close()
    two = fleet_of(addresses, task, extra)
    flown_by = {}
    try:
        both = fly_episodes(two, actor_policy(pilot), items_of(task),
                            on_result=lambda k, r: flown_by.setdefault(k, r))
    finally:
        two.close()
    assert as_rows(both) == as_rows(alone)
    assert evaluate.summarize(both, task) == evaluate.summarize(alone, task)
    assert sorted(flown_by) == list(range(EPISODES))


def test_the_pd_pilot_flies_a_fleet_too(pair):
    from agent.pilots.pd_pilot import env_policy
    task = load_task_config(None, {"action_moment_scale": 1.0, "action_repeat": 1})
    fleet = fleet_of([f"127.0.0.1:{v.port}" for v in pair], task)
    try:
        results = fly_episodes(fleet, batch_policy(env_policy(fleet.envs[0].info_vehicle)), items_of(task, 4))
    finally:
        fleet.close()
    assert [r.reason for r in results] == ["success"] * 4


def test_a_vehicle_killed_mid_evaluation_is_dropped_and_its_episode_flown_again(sitl, shipped):
    """Vehicle 1 dies while flying: the fleet says so and drops it, its episode is flown again on
    vehicle 0, and every per-episode result is the one vehicle 0 alone gives."""
    task, pilot, extra = shipped
    vehicles = [sitl("--lockstep", "--no-record"), sitl("--lockstep", "--no-record")]
    addresses = [f"127.0.0.1:{v.port}" for v in vehicles]
    messages = []
    fleet = fleet_of(addresses, task, extra, reconnect_s=1.0, log=messages.append)
    killed = []

    def kill_vehicle_1(index, result):
        if not killed:
            vehicles[1].proc.send_signal(signal.SIGKILL)
            killed.append(index)
    try:
        results = fly_episodes(fleet, actor_policy(pilot), items_of(task, 6), on_result=kill_vehicle_1)
        assert fleet.live() == [0] and 1 in fleet.dropped
    finally:
        fleet.close()
    assert any("vehicle 1" in m and "dropped" in m and "1 vehicle fly on" in m for m in messages), messages
    ref = fleet_of(addresses[:1], task, extra)
    try:
        alone = fly_episodes(ref, actor_policy(pilot), items_of(task, 6))
    finally:
        ref.close()
    assert as_rows(results) == as_rows(alone)


def tiny_learner(obs_dim: int, seed: int = 2) -> DDPG:
    cfg = load_preset("td3", {"agent": {"actor_hidden": [16, 16], "critic_hidden": [16, 16], "batch_size": 32,
                                        "warmup_steps": 100}})
    return DDPG(obs_dim, 3, cfg, seed=seed)


@pytest.mark.integration
def test_two_spawners_sharing_a_log_dir_each_report_their_own_recordings(tmp_path):
    """Each vehicle names its recording on stderr; a spawner reports those, not its neighbour's."""
    task = load_task_config()
    a = SpawnedVehicles(1, log_dir=tmp_path).start()
    b = SpawnedVehicles(1, log_dir=tmp_path).start()
    try:
        for spawned in (a, b):                            # both up (their files exist from the start)
            Fleet.connect(spawned.addresses, task, compute_t_min=False, log=lambda text: None).close()
    finally:
        a.stop()
        b.stop()
    mine, theirs = a.recordings(), b.recordings()
    assert len(mine) == len(theirs) == 1 and mine != theirs
    assert sorted(mine + theirs) == sorted(tmp_path.glob("sitl-*.mcap"))
    assert str(mine[0]) in a.report() and str(theirs[0]) not in a.report()


@pytest.mark.integration
def test_a_spawned_vehicle_whose_free_port_is_taken_before_it_binds_gets_another(tmp_path):
    """The race a free port has (chosen, released, taken by someone's socket before sitl-run binds
    it): that vehicle ends with "cannot bind"; the spawner starts it again on another free port."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as squatter:
        squatter.bind(("127.0.0.1", 0))
        busy = squatter.getsockname()[1]

        class Unlucky(SpawnedVehicles):
            handed = [busy]

            def _free_ports(self, n, taken=()):     # the kernel's first pick: a port someone takes meanwhile
                return [self.handed.pop()] if self.handed else super()._free_ports(n, taken)

        with Unlucky(1, log_dir=tmp_path, record=False) as spawned:
            assert spawned.ports[0] != busy
            Fleet.connect(spawned.addresses, load_task_config(), compute_t_min=False, log=lambda text: None).close()
        assert "cannot bind" in (tmp_path / f"sitl-spawned-i0-p{busy}.log").read_text()

        with pytest.raises(SpawnError, match=rf"port {busy}\) ended: .*cannot bind"):
            SpawnedVehicles(1, log_dir=tmp_path, record=False, ports=[busy]).start()   # asked for: no other


def _ppid(pid: int) -> int:
    with open(f"/proc/{pid}/stat") as f:
        return int(f.read().rsplit(")", 1)[1].split()[1])


def _running(pid: int) -> bool:
    """The process exists and has not exited (a zombie has)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.integration
@pytest.mark.skipif(sys.platform != "linux", reason="the fork server is Linux's")
def test_two_spawned_vehicles_are_forks_of_one_server_each_with_its_own_port_log_and_recording(tmp_path):
    """--spawn N > 1: one `python -m sitl.forks` imports the vehicle, each vehicle is a fork of it;
    they fly, are killed and restarted, and stop (status 0, their recordings finished) one by one."""
    task = load_task_config()
    spawned = SpawnedVehicles(2, log_dir=tmp_path, per_process=True).start()
    try:
        server = spawned._forks.proc.pid
        pids = [p.pid for p in spawned.procs]
        assert [_ppid(pid) for pid in pids] == [server, server] and len(set(spawned.ports)) == 2
        fleet = Fleet.connect(spawned.addresses, task, compute_t_min=False, log=lambda text: None)
        fleet.close()
        os.kill(pids[1], signal.SIGKILL)
        assert spawned.procs[1].wait(10) == -signal.SIGKILL           # the status, as the server reaped it
        assert spawned.restart(1) and spawned.procs[1].pid != pids[1]
        Fleet.connect(spawned.addresses, task, compute_t_min=False, log=lambda text: None).close()
        assert _ppid(spawned.procs[1].pid) == server
    finally:
        spawned.stop()
    assert [p.returncode for p in spawned.procs] == [0, 0] and spawned._forks.proc.returncode == 0
    for i in range(2):
        log = spawned.stderr_path(i).read_text()
        assert f"sysid {i + 1} lockstep" in log and "stopped: ran" in log, log
    recs = spawned.recordings()            # vehicle 0's, vehicle 1's killed one (left .part) and its restart's
    assert len(recs) == 2 and all(r.stat().st_size > 0 for r in recs), recs
    assert len(list(tmp_path.glob("sitl-*.mcap.part"))) == 1


@pytest.mark.integration
@pytest.mark.skipif(sys.platform != "linux", reason="PR_SET_PDEATHSIG and the fork server are Linux's")
@pytest.mark.parametrize("per_process", [False, True])
def test_a_pilot_killed_outright_takes_its_vehicles_down_with_their_recordings_finished(tmp_path, per_process):
    """One sitl-run --vehicles 2, or two forked ones: all end with the pilot, recordings finished."""
    script = ("import os, signal, sys\n"
              "from agent.vehicles.spawn import SpawnedVehicles\n"
              f"s = SpawnedVehicles(2, log_dir={str(tmp_path)!r}, per_process={per_process}).start()\n"
              "print(*([s._forks.proc.pid] if s._forks else []), *[p.pid for p in s.procs], flush=True)\n"
              "os.kill(os.getpid(), signal.SIGKILL)\n")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert r.returncode == -signal.SIGKILL, r.stderr
    pids = [int(x) for x in r.stdout.split()]
    assert len(pids) == (3 if per_process else 1)
    deadline = time.monotonic() + 15
    while any(map(_running, pids)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(map(_running, pids))
    recs = sorted(tmp_path.glob("sitl-*.mcap"))
    assert len(recs) == 2 and not list(tmp_path.glob("*.part")), list(tmp_path.iterdir())


@pytest.mark.integration
def test_training_rollouts_go_on_when_the_vehicles_process_dies(tmp_path):
    """Training on one spawned sitl-run --vehicles 2: its process is killed; both open episodes are
    discarded (never handed over), the spawner restarts the process, and episodes keep coming from both."""
    task = load_task_config()
    with SpawnedVehicles(2, log_dir=tmp_path, record=False) as spawned:
        fleet = Fleet.connect(spawned.addresses, task, n=spawned.n, revive=spawned.restart, reconnect_s=20.0,
                              compute_t_min=False, training=True, log=lambda text: None)
        try:
            for i, env in enumerate(fleet.envs):
                env.reset(seed=vehicle_seed(5, i))
            agent = tiny_learner(fleet.envs[0].observation_space.shape[0])
            interrupted = []
            rollouts = TrainingRollouts(fleet, agent, 5, lambda i, e: interrupted.append((i, str(e))))
            got = []
            while len(got) < 4:
                got += rollouts.next_episodes()
            old_pid = spawned.procs[0].pid
            os.kill(old_pid, signal.SIGKILL)
            after = []
            while len({ep.vehicle for ep in after}) < 2:
                after += rollouts.next_episodes()
                assert len(after) < 200
        finally:
            fleet.close()
        assert spawned.procs[0].pid != old_pid and fleet.live() == [0, 1]
    assert sorted(i for i, _ in interrupted) == [0, 1]     # each open episode (or its reset) lost once
    for ep in got + after:                       # every episode handed over is whole: it ended by a rule
        assert ep.info["reason"] in ("success", "timeout", "crash", "tilted", "lost")
        assert len(ep.obs) == len(ep.rewards) == len(ep.next_obs) == ep.info["steps"] // 2 + ep.info["steps"] % 2


@pytest.mark.integration
def test_training_with_two_vehicles_is_reproducible(tmp_path):
    """A fixed N and seed: the same episodes, returns and learner, run after run."""
    task = load_task_config()

    def run():
        with SpawnedVehicles(2, log_dir=tmp_path, record=False) as spawned:
            fleet = Fleet.connect(spawned.addresses, task, n=spawned.n, compute_t_min=False, training=True)
            try:
                for i, env in enumerate(fleet.envs):
                    env.reset(seed=vehicle_seed(9, i))
                agent = tiny_learner(fleet.envs[0].observation_space.shape[0], seed=9)
                rollouts = TrainingRollouts(fleet, agent, 9)
                eps = []
                while agent.env_steps < 400:
                    for ep in rollouts.next_episodes():
                        agent.observe_episode(ep.obs, ep.actions, ep.rewards, ep.next_obs, ep.terminated)
                        eps.append((ep.vehicle, len(ep.rewards), round(ep.ret, 9), ep.info["reason"]))
                return eps, agent.updates, [p.detach().clone() for p in agent.actor.parameters()]
            finally:
                fleet.close()
    a, b = run(), run()
    assert a[0] == b[0] and a[1] == b[1] > 0
    assert {v for v, *_ in a[0]} == {0, 1}
    assert all(np.array_equal(x.numpy(), y.numpy()) for x, y in zip(a[2], b[2]))


# -- the command line --------------------------------------------------------------------------------
def test_agent_fly_prints_the_same_summary_on_one_two_or_spawned_vehicles(pair, tmp_path, run_fly, processes):
    base = pair[0].port
    js = {name: tmp_path / f"{name}.json" for name in ("one", "two", "spawn")}
    r1 = run_fly("--udp", base, "--episodes", 6, "--seed", 4, "--json", js["one"])
    # a ground tool watches vehicle 1 while the pilot flies both: it is heard, the pilot is undisturbed
    watch = processes.start(sys.executable, "-m", "gcs_tools.watch", "--udp", base + 10, "--once", "--duration", 4,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    r2 = run_fly("--udp", base, "--vehicles", 2, "--episodes", 6, "--seed", 4, "--json", js["two"])
    watched, _ = watch.communicate(timeout=60)
    assert watch.returncode == 0 and watched.strip()
    r3 = run_fly("--spawn", 2, "--spawn-log-dir", tmp_path / "logs", "--episodes", 6, "--seed", 4,
                 "--json", js["spawn"])
    for r in (r1, r2, r3):
        assert r.returncode == 0, r.stderr
    assert r1.stdout == r2.stdout == r3.stdout
    assert json.loads(js["one"].read_text()) == json.loads(js["two"].read_text()) == json.loads(js["spawn"].read_text())
    assert "stopped 2 spawned vehicles; recordings:" in r3.stderr and "-s002.mcap" in r3.stderr
    assert len(list((tmp_path / "logs").glob("sitl-*.mcap"))) == 2     # each finished its recording


@pytest.fixture(scope="module")
def three(sitl_module):
    """One sitl-run with three vehicles on one port (sysids 1..3)."""
    return sitl_module("--lockstep", "--no-record", "--vehicles", "3")


def test_agent_fly_on_the_vehicles_of_one_port_or_one_process_each_writes_the_json_of_one(pair, three, tmp_path,
                                                                                            run_fly):
    """--udp P --vehicles 3 flies the three systems of one sitl-run; --spawn 2 --spawn-processes
    two sitl-run of one vehicle each: the same per-episode results as one vehicle."""
    js = {name: tmp_path / f"{name}.json" for name in ("one", "three", "processes")}
    r1 = run_fly("--udp", pair[0].port, "--episodes", 6, "--seed", 4, "--json", js["one"])
    r3 = run_fly("--udp", three.port, "--vehicles", 3, "--episodes", 6, "--seed", 4, "--json", js["three"])
    rp = run_fly("--spawn", 2, "--spawn-processes", "--spawn-log-dir", tmp_path / "logs", "--episodes", 6,
                 "--seed", 4, "--json", js["processes"])
    for r in (r1, r3, rp):
        assert r.returncode == 0, r.stderr
    assert r1.stdout == r3.stdout == rp.stdout
    assert json.loads(js["one"].read_text()) == json.loads(js["three"].read_text()) == \
        json.loads(js["processes"].read_text())
    assert "spawned 2 sitl-run --lockstep at" in rp.stderr and "-i1.mcap" in rp.stderr


def test_agent_fly_writes_the_same_json_on_eight_spawned_vehicles_as_on_one(pair, tmp_path, run_fly):
    """Eight vehicles decide up to eight rows a round: every row must be its own one-row product
    (agent/pilots/policy.py; rows 6-10 of a batched block got other last bits on one CPU)."""
    one, eight = tmp_path / "one.json", tmp_path / "eight.json"
    r1 = run_fly("--udp", pair[0].port, "--episodes", 16, "--seed", 4, "--json", one)
    r8 = run_fly("--spawn", 8, "--spawn-log-dir", tmp_path / "logs", "--episodes", 16, "--seed", 4, "--json", eight)
    for r in (r1, r8):
        assert r.returncode == 0, r.stderr
    assert r1.stdout == r8.stdout
    assert json.loads(one.read_text()) == json.loads(eight.read_text())
    assert len(list((tmp_path / "logs").glob("sitl-*.mcap"))) == 8


def test_vehicle_options_are_checked(tmp_path, run_fly):
    r = run_fly("--episodes", 1)
    assert r.returncode == 2 and "--udp PORT, --spawn N or --ray ADDRESS" in r.stderr
    r = run_fly("--spawn", 2, "--vehicles", 2)
    assert r.returncode == 2 and "--vehicles goes with --udp" in r.stderr
    r = run_fly("--udp", 1, "--spawn", 1)
    assert r.returncode == 2 and "do not go together" in r.stderr
    r = run_fly("--udp", 1, "--spawn-config", tmp_path / "sim.yaml")
    assert r.returncode == 2 and "--spawn-config goes with --spawn" in r.stderr
    r = run_fly("--spawn", 1, "--spawn-config", tmp_path / "missing.yaml")
    assert r.returncode == 2 and "--spawn-config: no such file" in r.stderr


def test_spawned_vehicles_take_a_sim_config_and_a_bad_one_is_their_last_words(tmp_path, mav_client):
    """--spawn-config: each spawned sitl-run gets --config FILE (here the 2 x 10 ms physics the
    shipped policy was trained on, read back as the SIM_SUBSTEPS parameter); a file sitl-run
    refuses ends the start with sitl-run's own one-line reason."""
    from sitl import wire
    good = tmp_path / "two.yaml"
    good.write_text("sim:\n  physics:\n    physics_substeps: 2\n")
    with SpawnedVehicles(1, log_dir=tmp_path, record=False, config=good) as spawned:
        client = mav_client(spawned.ports[0])
        client.send(wire.encode_param_read(client.mav, "SIM_SUBSTEPS"))
        assert client.wait("PARAM_VALUE", 5.0).param_value == 2.0
    bad = tmp_path / "bad.yaml"
    bad.write_text("sim:\n  physics:\n    physics_substeps: 3\n")     # 20 ms / 3 is not whole µs
    with pytest.raises(SpawnError, match="physics_substeps"):
        SpawnedVehicles(1, log_dir=tmp_path, record=False, config=bad).start()


def test_agent_fly_says_in_one_line_when_the_spawn_log_dir_cannot_be_made(tmp_path, capsys):
    """--spawn-log-dir naming a file: a one-line error and exit 1, no vehicle started, no traceback."""
    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("")
    assert fly.main(["--spawn", "1", "--spawn-log-dir", str(not_a_dir), "--episodes", "1"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("agent-fly: cannot keep the spawned vehicles' logs in") and "\n" not in err
