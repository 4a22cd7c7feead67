"""Rollouts past one machine: Ray workers (`--ray ADDRESS --workers N`, the optional ``[ray]`` extra).

    rollouts = RayRollouts("local", 2, WorkerSpec.of(task, agent, ...), agent)   # or "auto", "HOST:PORT"
    episodes = rollouts.next_episodes()     # training: whole episodes from whichever worker is done
    results = rollouts.evaluate(items)      # evaluation: (index, start, motion) split over the workers

``local`` starts a local Ray runtime (:func:`connect`: one CPU a worker, no dashboard, a small
object store); ``auto`` or ``HOST:PORT`` joins a running cluster (``ray start --head`` on one
machine, ``ray start --address=HEAD:6379`` on the others, this package installed on each).

Each worker is a Ray actor (:class:`RolloutWorker`, one CPU, spread over the nodes) that starts
its own ``sitl-run --lockstep`` on its node (agent/vehicles/spawn.py, loopback only, not recorded) and flies
it with agent/vehicles/rollouts.py exactly as one local vehicle. Only the actor's weights (``ray.put``
every ``sync_every`` learner updates, a version number beside them) go out, and whole episodes of
transitions or evaluation results come back; the learner, its replay buffer and every update
stay in the driver (agent/training/trainer.py). Training on workers is asynchronous — each worker flies
with the newest weights it was sent while the learner learns from the others' episodes — so a
Ray training run is seeded (worker k's starts and noise come from the seed, k and its restart
count) but not step-for-step reproducible; an evaluation is (agent/vehicles/rollouts.py), and gives the
same per-episode results as a local run on the same seed.

Failures: a worker whose actor or vehicle dies is restarted (a new actor, a new vehicle), the
episode it was flying is dropped and training goes on; an evaluation chunk it held is flown
again. A vehicle that only stops answering is restarted by its worker first (agent/vehicles/fleet.py).
Every wait is bounded (``timeout_s``).

Ray is imported only here and only when asked for (:func:`import_ray`); without it, ``--ray``
fails with one line saying how to install it.
"""
from __future__ import annotations

import dataclasses
import os
import socket
import tempfile
import time
from dataclasses import dataclass

import numpy as np
import torch

from agent.vehicles.fleet import say
from agent.vehicles.link import LinkLost, VehicleInfo
from agent.mdp.observation import ObservationBuilder
from agent.mdp.task import TaskConfig
from sitl import config

INSTALL_HINT = ("--ray needs Ray 2.x, an optional extra: pip install 'quadsitl[ray]' "
                "(from a checkout: pip install -e '.[ray]')")
WORKER_STREAM = 0x2A7          # seeds worker k's starts and noise apart from the local vehicles'
LOCAL_OBJECT_STORE_BYTES = 128 * 2 ** 20     # a local runtime's object store: weights and batches are small


class RayUnavailable(RuntimeError):
    """--ray without Ray installed (the message says how to install it)."""


def import_ray():
    """The ``ray`` module, or RayUnavailable with the one-line install hint."""
    try:
        import ray
    except ImportError:
        raise RayUnavailable(INSTALL_HINT) from None
    return ray


def connect(address: str, workers: int, log=None):
    """Join Ray at ``address`` — ``local`` starts a local runtime with ``workers`` CPUs — unless this
    process already joined one (the tests' cluster); (ray, True if this call started it)."""
    ray = import_ray()
    log = log or say
    if ray.is_initialized():
        return ray, False
    t0 = time.monotonic()
    if address == "local":
        ray.init(num_cpus=workers, include_dashboard=False, object_store_memory=LOCAL_OBJECT_STORE_BYTES,
                 configure_logging=False)
    else:
        ray.init(address=address, configure_logging=False)
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    log(f"Ray {ray.__version__}: {'started a local runtime' if address == 'local' else 'joined ' + address} "
        f"in {time.monotonic() - t0:.1f} s ({len(nodes)} node{'s' if len(nodes) != 1 else ''}, "
        f"{ray.cluster_resources().get('CPU', 0):g} CPUs)")
    return ray, True


@dataclass
class WorkerSpec:
    """What a worker needs to fly as the driver's pilot would: plain data, sent once."""
    task: dict                     # config.to_dict(TaskConfig)
    action_repeat: int
    observation: dict | None       # ObservationBuilder.state_dict() (frozen statistics at evaluation)
    agent_config: dict | None      # DDPGConfig as a dict; None: the PD baseline flies
    obs_dim: int
    seed: int
    record_path: bool = False      # evaluation results carry their paths (agent-fly --plot)
    link_wait_s: float = 30.0      # how long a worker waits for its restarted vehicle
    batch_steps: int = 100         # a training batch: whole episodes until at least this many steps

    @classmethod
    def of(cls, task: TaskConfig, agent, seed: int, action_repeat: int, observation: dict | None = None,
           **kw) -> "WorkerSpec":
        obs_dim = ObservationBuilder(task).obs_dim
        cfg = None if agent is None else dataclasses.asdict(agent.cfg)
        return cls(config.to_dict(task), action_repeat, observation, cfg, obs_dim, seed, **kw)


def actor_weights(agent, actor=None) -> dict:
    """The parameters of ``actor`` (default: the agent's actor) as numpy arrays (what a broadcast carries)."""
    return {k: v.detach().cpu().numpy().copy() for k, v in (actor or agent.actor).state_dict().items()}


class RolloutWorker:
    """One Ray worker: its own vehicle on its own node, flown with the driver's latest weights.

    Plain Python (Ray wraps it in :class:`RayRollouts`); methods return plain data."""

    def __init__(self, spec: WorkerSpec, index: int, generation: int = 0):
        from agent.learner.config import DDPGConfig
        from agent.learner.ddpg import DDPG
        from agent.vehicles.fleet import Fleet
        from agent.vehicles.rollouts import TrainingRollouts, vehicle_seed
        from agent.vehicles.spawn import SpawnedVehicles
        self.spec, self.index = spec, index
        task = config.from_dict(TaskConfig, spec.task, "task")
        self.spawned = SpawnedVehicles(1, log_dir=tempfile.mkdtemp(prefix=f"quadsitl-worker{index}-"),
                                       record=False).start()
        log = lambda text: say(f"worker {index}: {text}")      # noqa: E731
        try:
            self.fleet = Fleet.connect(self.spawned.addresses, task, revive=self.spawned.restart,
                                       reconnect_s=spec.link_wait_s, log=log, action_repeat=spec.action_repeat,
                                       compute_t_min=False, training=True, record_path=spec.record_path)
        except BaseException:
            self.spawned.stop()
            raise
        env = self.fleet.envs[0]
        if spec.observation is not None:
            env.obs_builder.load_state_dict(spec.observation)
        seed = vehicle_seed(int(np.random.SeedSequence([spec.seed, WORKER_STREAM, index, generation])
                                .generate_state(1)[0]), 0)
        env.reset(seed=seed)
        self.agent = None
        if spec.agent_config is not None:
            cfg = config.from_dict(DDPGConfig, spec.agent_config, "agent")
            self.agent = DDPG(spec.obs_dim, 3, cfg, seed=seed)
            self.rollouts = TrainingRollouts(self.fleet, self.agent, seed,
                                             lambda i, e: log(f"{e}; episode discarded"))
        self.version = -1

    def where(self) -> dict:
        """Where this worker runs: its Ray node, host, pid, vehicle, and the vehicle's parameters."""
        import ray
        return {"node_id": ray.get_runtime_context().get_node_id(), "host": socket.gethostname(),
                "pid": os.getpid(), "vehicle": self.fleet.address(0),
                "vehicle_info": dataclasses.asdict(self.fleet.envs[0].info_vehicle)}

    def _load(self, version, weights: dict | None, env_steps: int) -> None:
        if self.agent is None:
            return
        if version != self.version and weights is not None:
            self.agent.actor.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in weights.items()})
            self.version = version
        self.agent.env_steps = env_steps       # warm-up and noise schedule follow the learner's count

    def collect(self, version: int, weights: dict | None, env_steps: int) -> dict:
        """Training: whole episodes until at least ``batch_steps`` steps, flown with these weights."""
        self._load(version, weights, env_steps)
        t0 = time.perf_counter()
        episodes, steps = [], 0
        while steps < self.spec.batch_steps:
            for ep in self.rollouts.next_episodes():
                ep.vehicle = self.index
                episodes.append(ep)
                steps += len(ep.rewards)
        return {"worker": self.index, "episodes": episodes, "steps": steps, "busy_s": time.perf_counter() - t0,
                "version": self.version}

    def evaluate(self, version, weights: dict | None, items: list) -> list:
        """Evaluation: the noise-free pilot on ``items`` (index, start, motion); [(index, result)]."""
        from agent.pilots.pd_pilot import env_policy
        from agent.vehicles.rollouts import actor_policy, batch_policy, evaluation_mode, fly_episodes
        self._load(version, weights, 0 if self.agent is None else self.agent.env_steps)
        if self.agent is not None:
            policy = actor_policy(self.agent.actor)
        else:
            policy = batch_policy(env_policy(self.fleet.envs[0].info_vehicle))
        with evaluation_mode(self.fleet.envs):
            results = fly_episodes(self.fleet, policy, items)
        return list(zip(sorted(item[0] for item in items), results))

    def close(self) -> None:
        self.fleet.close()
        self.spawned.stop()


class RayRollouts:
    """Training episodes and evaluations of ``agent`` (None: the PD baseline) on ``workers`` Ray
    workers (module docstring); the same interface as agent.vehicles.rollouts.TrainingRollouts."""

    def __init__(self, address: str, workers: int, spec: WorkerSpec, agent=None, sync_every: int = 50,
                 timeout_s: float = 300.0, log=None):
        self.spec, self.agent, self.sync_every, self.timeout_s = spec, agent, sync_every, timeout_s
        self._log = log or say
        self.ray, self._owns = connect(address, workers, self._log)
        from ray.exceptions import GetTimeoutError, RayError
        self._errors, self._timeout_error = (RayError,), GetTimeoutError
        self._remote = self.ray.remote(num_cpus=1, max_restarts=0)(RolloutWorker)
        self.generation = [0] * workers
        self.restarts = 0
        self.workers = [self._new(k) for k in range(workers)]
        self.places = self._get([w.where.remote() for w in self.workers], "the workers to start their vehicles")
        self.info_vehicle = VehicleInfo(**self.places[0]["vehicle_info"])
        self.obs_builder = ObservationBuilder(config.from_dict(TaskConfig, spec.task, "task"))
        if spec.observation is not None:
            self.obs_builder.load_state_dict(spec.observation)
        self.action_repeat = spec.action_repeat
        self._inflight: dict = {}            # ObjectRef of a collect -> worker
        self._ready: list = []               # episodes that came back while an evaluation waited
        self._version, self._weights_ref, self._synced_at = 0, None, None
        self._eval_version = 0               # evaluation broadcasts of the target actor, counted
        self.batches: list[dict] = []        # per batch: worker, steps, busy_s (worker), round_s (driver)
        self._sent_at: dict = {}

    def _new(self, k: int):
        return self._remote.options(scheduling_strategy="SPREAD").remote(self.spec, k, self.generation[k])

    def _get(self, refs, what: str):
        try:
            return self.ray.get(refs, timeout=self.timeout_s)
        except self._timeout_error:
            raise LinkLost(f"Ray: no answer from {what} within {self.timeout_s:g} s") from None

    def _weights(self, force: bool = False):
        """(version, ObjectRef) of the actor's weights, put anew every ``sync_every`` updates."""
        if self.agent is None:
            return 0, None
        updates = self.agent.updates
        if force or self._weights_ref is None or updates - self._synced_at >= self.sync_every:
            if self._synced_at != updates or self._weights_ref is None:
                self._weights_ref = self.ray.put(actor_weights(self.agent))
                self._version += 1
                self._synced_at = updates
        return self._version, self._weights_ref

    def _restart(self, k: int, error: Exception) -> None:
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        self._log(f"Ray worker {k} failed ({type(error).__name__}: {first[:200]}); restarting it, "
                  f"its partial episode dropped")
        try:
            self.ray.kill(self.workers[k])
        except Exception:                     # already gone
            pass
        self.generation[k] += 1
        self.restarts += 1
        self.workers[k] = self._new(k)

    # -- training ----------------------------------------------------------------------------------
    def _launch(self, k: int) -> None:
        version, ref = self._weights()
        handle = self.workers[k].collect.remote(version, ref, self.agent.env_steps)
        self._inflight[handle] = k
        self._sent_at[handle] = time.perf_counter()

    def _take(self, handle) -> list:
        """The episodes of a finished collect; [] if its worker failed (restarted then)."""
        k = self._inflight.pop(handle)
        sent = self._sent_at.pop(handle)
        try:
            batch = self.ray.get(handle, timeout=self.timeout_s)
        except self._errors as e:
            self._restart(k, e)
            return []
        except self._timeout_error:
            self._restart(k, TimeoutError(f"no batch within {self.timeout_s:g} s"))
            return []
        self.batches.append({"worker": k, "steps": batch["steps"], "busy_s": batch["busy_s"],
                             "round_s": time.perf_counter() - sent})
        return batch["episodes"]

    def next_episodes(self) -> list:
        """Whole training episodes from the first worker done; it is sent off again at once with
        the newest weights, and flies while the learner learns. [] after a worker failed (it was
        restarted and sent off again)."""
        if self._ready:
            out, self._ready = self._ready, []
            return out
        busy = set(self._inflight.values())
        for k in range(len(self.workers)):
            if k not in busy:
                self._launch(k)
        ready, _ = self.ray.wait(list(self._inflight), num_returns=1, timeout=self.timeout_s)
        if not ready:
            raise LinkLost(f"Ray: no worker returned a batch within {self.timeout_s:g} s")
        k = self._inflight[ready[0]]
        episodes = self._take(ready[0])
        self._launch(k)
        return episodes

    def cut(self) -> list:
        """Before an evaluation: wait for the batches in flight (their whole episodes are handed
        over after it); workers never hold a partial episode between calls, so nothing is cut."""
        for handle in list(self._inflight):
            self._ready += self._take(handle)
        return []

    # -- evaluation --------------------------------------------------------------------------------
    def evaluate(self, items) -> list:
        """Each item (index, start, motion) flown once, split over the workers; results in index order.
        A chunk whose worker failed is flown again on its restarted worker (at most 3 times)."""
        self.cut()
        if self.agent is not None and self.agent.cfg.fly_target_actor:
            # the target actor flies: its own broadcast, under a version no collection (nor a new
            # worker, version -1) has, so the next collect() loads the actor again
            self._eval_version += 1
            version = ("target actor", self._eval_version)
            ref = self.ray.put(actor_weights(self.agent, self.agent.flying_actor))
        else:
            version, ref = self._weights(force=True)
        items = sorted(items, key=lambda item: item[0])
        n = len(self.workers)
        chunks = {k: items[k::n] for k in range(n) if items[k::n]}
        tries = dict.fromkeys(chunks, 0)
        pending = {self.workers[k].evaluate.remote(version, ref, chunk): k for k, chunk in chunks.items()}
        results = {}
        while pending:
            ready, _ = self.ray.wait(list(pending), num_returns=1, timeout=self.timeout_s)
            if not ready:
                raise LinkLost(f"Ray: no evaluation came back within {self.timeout_s:g} s")
            k = pending.pop(ready[0])
            try:
                results.update(self.ray.get(ready[0], timeout=self.timeout_s))
            except self._errors as e:
                tries[k] += 1
                if tries[k] > 3:
                    raise LinkLost(f"Ray worker {k} failed its evaluation {tries[k]} times: {e}") from None
                self._restart(k, e)
                pending[self.workers[k].evaluate.remote(version, ref, chunks[k])] = k
        return [results[index] for index in sorted(results)]

    # -- checkpoints, end --------------------------------------------------------------------------
    def rng_state(self) -> dict:
        return {}                            # the workers' streams come from the seed and their restarts

    def load_rng_state(self, state: dict) -> None:
        pass

    def close(self) -> None:
        """Stop the workers (each stops its vehicle), then the local runtime if this started it."""
        try:
            self.ray.get([w.close.remote() for w in self.workers], timeout=30)
        except Exception:                     # a worker already gone: its vehicle went with its process
            pass
        for w in self.workers:
            try:
                self.ray.kill(w)
            except Exception:
                pass
        if self._owns:
            self.ray.shutdown()
