"""Episodes over a fleet (agent/vehicles/fleet.py): evaluation on indexed starts, and training rollouts.

Evaluation (:func:`fly_episodes`): each episode is drawn from the seed by its *index* before any
flies (agent/mdp/evaluate.py), handed to whichever vehicle is free, and its result filed under that
index; round by round, one batched inference for every vehicle flying and one fleet step (the
one stepping path, agent/vehicles/stepping.py). The pilot is deterministic at evaluation (no noise,
:meth:`agent.pilots.policy.MLPPolicy.act_rows` gives each row the same bits in any batch, as the task's
arrays do), and a lockstep vehicle is deterministic given its start and its commands, in one
process or among many (DESIGN §3), so the per-episode results, and the summary, are the same with
1, 2 or N vehicles, on one port or many (or Ray workers, agent/vehicles/ray_workers.py). An episode whose vehicle failed is flown again from the
start on another (or the same, recovered) vehicle: the same start gives the same flight.

Training (:class:`TrainingRollouts`): round by round, one batched actor inference for every
vehicle with an open episode (each vehicle its own exploration noise process), then one fleet
step; an episode is handed over when it ends, vehicles in order, and the caller stores it and
runs the updates its steps owe (agent/training/trainer.py: the updates-per-step ratio of one vehicle).
Vehicle i draws its training starts from its own env RNG and its noise from its own stream
(:func:`vehicle_seed`, :data:`NOISE_STREAM`), so a run with a fixed N and seed is reproducible.
An episode interrupted by its vehicle is discarded (nothing of it is stored); the others go on.
"""
from __future__ import annotations

import collections
import contextlib
import dataclasses
from dataclasses import dataclass, field

import numpy as np

from agent.mdp.evaluate import EpisodeResult, episode_result
from agent.vehicles.fleet import Fleet
from agent.vehicles.link import LinkError
from agent.pilots.policy import MLPPolicy
from agent.mdp.task import AT_REST, Motion
from agent.mdp.tmin import Ahead, t_min_many

NOISE_STREAM = 0x0415E        # seeds the exploration noise of vehicles 1..N-1 (vehicle 0: the learner's own)


@dataclass
class Episode:
    """One flown episode: per decision the observation, action, reward, next observation."""
    obs: list
    actions: list
    rewards: list
    next_obs: list
    terminated: bool
    info: dict
    demo_actions: list | None = None
    vehicle: int = 0
    path: list = field(default_factory=list)

    @property
    def ret(self) -> float:
        return float(sum(self.rewards))


def vehicle_seed(seed: int, i: int) -> int:
    """The seed of vehicle ``i``'s env RNG (training starts) in a run seeded ``seed``; vehicle 0's
    is the one a single-vehicle run always used."""
    key = [seed, 1] if i == 0 else [seed, 1, i]
    return int(np.random.SeedSequence(key).generate_state(1)[0])


def batch_policy(policy):
    """A per-vehicle ``policy(obs, env) -> action`` (the PD baseline) as ``policy(obs_rows, envs)``."""
    return lambda obs, envs: np.stack([policy(o, e) for o, e in zip(obs, envs)])


def actor_policy(actor):
    """The noise-free actor as ``policy(obs_rows, envs)``: a numpy snapshot of its weights now
    (agent/pilots/policy.py: the same flights wherever a policy is evaluated), one batched,
    batch-invariant forward a round."""
    policy = MLPPolicy.of(actor)
    return lambda obs, envs: policy.act_rows(obs)


@contextlib.contextmanager
def evaluation_mode(envs):
    """The envs under the thesis rules with T_min on and observation statistics frozen (DESIGN §5:
    training and evaluation are separate); their own modes back afterwards."""
    saved = [(e.training, e.compute_t_min, e.obs_builder.update_stats) for e in envs]
    for e in envs:
        e.training, e.compute_t_min, e.obs_builder.update_stats = False, True, False
    try:
        yield
    finally:
        for e, (training, t_min, stats) in zip(envs, saved):
            e.training, e.compute_t_min, e.obs_builder.update_stats = training, t_min, stats


def fly_episodes(fleet: Fleet, policy, items, on_result=None, t_min_ahead: bool = False) -> list[EpisodeResult]:
    """Fly each of ``items`` — (index, start, motion) — once, on whichever vehicle is free, with
    ``policy(obs_rows, envs) -> action_rows``; the results in index order. ``on_result(index,
    result)`` is called as each result is complete (progress lines). The T_min of the starts at
    rest are solved side by side (agent.mdp.tmin.t_min_many: the same values as one by one, a
    fraction of the CPU): before flying, or with ``t_min_ahead`` in a helper process while the
    vehicles fly (agent.mdp.tmin.Ahead). An episode's result waits for its T_min; its vehicle does not."""
    queue = collections.deque(sorted(items, key=lambda item: item[0]))
    env = fleet.envs[0]
    jobs = {index: env.t_min_job(start) for index, start, motion in queue
            if env.compute_t_min and Motion(*(motion or AT_REST)).at_rest}
    with _t_min_source(list(jobs.values()), t_min_ahead) as t_min, _t_min_by_the_driver(fleet.envs):
        return _fly_episodes(fleet, policy, queue, on_result, jobs, t_min)


@contextlib.contextmanager
def _t_min_source(jobs, ahead: bool):
    """``t_min(job, wait) -> value or None`` for ``jobs``: solved here at once, or by an
    agent.mdp.tmin.Ahead helper (``wait=False``: None while it is still solving that one)."""
    if not ahead or len(jobs) < 2:
        known = dict(zip(jobs, t_min_many(jobs)))
        yield lambda job, wait=True: known[job]
        return
    helper = Ahead(jobs)
    try:
        yield lambda job, wait=True: _from_helper(helper, job, wait)
    finally:
        helper.close()


def _from_helper(helper: Ahead, job, wait: bool):
    value = helper.get(job, wait)
    return t_min_many([job])[0] if value is None and wait else value    # the helper gone: solve it here


@contextlib.contextmanager
def _t_min_by_the_driver(envs):
    """The envs with their own T_min off: the evaluation attaches each episode's T_min itself."""
    saved = [e.compute_t_min for e in envs]
    for e in envs:
        e.compute_t_min = False
    try:
        yield
    finally:
        for e, on in zip(envs, saved):
            e.compute_t_min = on


def _fly_episodes(fleet: Fleet, policy, queue, on_result, jobs: dict, t_min) -> list[EpisodeResult]:
    """Round by round: every free vehicle takes the next episode of the queue, then one batched
    inference for all the vehicles flying and one fleet step. The same results on any fleet: each
    flight depends only on its start and the policy's rows (batch-invariant), not on which
    vehicle flies it or beside which others."""
    flying: dict[int, list] = {}         # vehicle -> [item, obs, return so far]
    unsolved: dict[int, EpisodeResult] = {}      # ended, its T_min not solved yet
    done: dict[int, EpisodeResult] = {}
    envs = fleet.envs

    def lost(i, item, error):
        queue.appendleft(item)           # flown again from its start: the same flight
        flying.pop(i, None)
        fleet.recover(i, error)

    def complete(index, result, value):
        done[index] = result if value is None else dataclasses.replace(result, T_min_s=float(value))
        if on_result is not None:
            on_result(index, done[index])

    while queue or flying:
        for i in fleet.live():
            if i in flying or not queue:
                continue
            item = queue.popleft()
            index, start, motion = item
            try:
                obs, _ = envs[i].reset(options={"start": start, "motion": motion})
            except LinkError as e:
                lost(i, item, e)
                continue
            flying[i] = [item, obs, 0.0]
        rows = sorted(flying)
        if not rows:
            continue
        actions = policy(np.stack([flying[i][1] for i in rows]), [envs[i] for i in rows])
        results, failed = fleet.step(dict(zip(rows, actions)))
        for i, error in failed.items():
            lost(i, flying[i][0], error)
        for i, (obs, r, terminated, truncated, info) in results.items():
            entry = flying[i]
            entry[1], entry[2] = obs, entry[2] + r
            if terminated or truncated:
                index = entry[0][0]
                result = episode_result(envs[i], info, entry[2])
                del flying[i]
                if index in jobs:
                    unsolved[index] = result
                else:
                    complete(index, result, None)
        for index in list(unsolved):
            if (value := t_min(jobs[index], wait=False)) is not None:
                complete(index, unsolved.pop(index), value)
    for index in sorted(unsolved):
        complete(index, unsolved[index], t_min(jobs[index]))
    return [done[k] for k in sorted(done)]


class TrainingRollouts:
    """Training episodes of ``agent`` flown on ``fleet`` (module docstring). ``on_interrupt(i,
    error)`` hears of each discarded episode."""

    def __init__(self, fleet: Fleet, agent, seed: int, on_interrupt=None):
        self.fleet, self.agent = fleet, agent
        self.noises = [agent.noise] + [agent.make_noise(np.random.default_rng(np.random.SeedSequence(
            [seed, NOISE_STREAM, i]))) for i in range(1, len(fleet))]
        self.on_interrupt = on_interrupt or (lambda i, e: None)
        self.open: list[Episode | None] = [None] * len(fleet)
        self._obs: list = [None] * len(fleet)

    @property
    def envs(self):
        return self.fleet.envs

    # what a checkpoint says of the vehicles flown (all alike: one task, one observation builder)
    @property
    def obs_builder(self):
        return self.fleet.envs[0].obs_builder

    @property
    def action_repeat(self) -> int:
        return self.fleet.envs[0].action_repeat

    @property
    def info_vehicle(self):
        return self.fleet.envs[0].info_vehicle

    def next_episodes(self) -> list[Episode]:
        """Fly rounds until at least one training episode ends; those that ended (vehicle order)."""
        fleet, envs = self.fleet, self.fleet.envs
        while True:
            for i in fleet.live():
                if self.open[i] is None:
                    self._start(i)
            rows = [i for i in fleet.live() if self.open[i] is not None]
            if not rows:
                continue
            actions = self.agent.act_rows(np.stack([self._obs[i] for i in rows]), explore=True,
                                          noises=[self.noises[i] for i in rows])
            results, failed = fleet.step(dict(zip(rows, actions)))
            for i, error in failed.items():
                self._discard(i, error)
            ended = []
            for k, i in enumerate(rows):
                if i not in results:
                    continue
                next_obs, r, terminated, truncated, info = results[i]
                ep = self.open[i]
                ep.obs.append(self._obs[i])
                ep.actions.append(actions[k])
                ep.rewards.append(r)
                ep.next_obs.append(next_obs)
                ep.demo_actions.append(actions[k])
                self._obs[i] = next_obs
                if terminated or truncated:
                    ep.terminated, ep.info = bool(terminated), info
                    ep.path = list(envs[i].path) if envs[i].record_path else []
                    ended.append(ep)
                    self.open[i] = None
            if ended:
                return ended

    def _start(self, i: int) -> None:
        env = self.fleet.envs[i]
        env.training = True
        try:
            obs, info = env.reset()
        except LinkError as e:
            self._discard(i, e)
            return
        self.noises[i].reset()
        self._obs[i] = obs
        self.open[i] = Episode([], [], [], [], False, info, [], vehicle=i)

    def _discard(self, i: int, error: Exception) -> None:
        self.open[i] = None
        self.on_interrupt(i, error)
        self.fleet.recover(i, error)

    def cut(self) -> list[Episode]:
        """The open episodes ended here as truncated (before an evaluation takes the vehicles):
        their transitions are as valid as at a time limit (they bootstrap from the last state)."""
        out = []
        for i, ep in enumerate(self.open):
            if ep is not None and ep.rewards:
                ep.terminated = False
                ep.info = self.fleet.envs[i].info("cut")
                out.append(ep)
            self.open[i] = None
        return out

    def evaluate(self, items) -> list[EpisodeResult]:
        """The noise-free actor on ``items`` (:func:`fly_episodes`) in evaluation mode; the caller
        cuts any open training episode first (:meth:`cut`)."""
        with evaluation_mode(self.fleet.envs):
            return fly_episodes(self.fleet, actor_policy(self.agent.flying_actor), items)

    # -- checkpoints -------------------------------------------------------------------------------
    def rng_state(self) -> dict:
        """Every vehicle's start RNG and noise RNG (vehicle 0's noise is the learner's, saved with it)."""
        return {"envs": [e.np_random.bit_generator.state for e in self.fleet.envs],
                "noises": [n.rng.bit_generator.state for n in self.noises[1:]]}

    def load_rng_state(self, state: dict) -> None:
        for env, s in zip(self.fleet.envs, state.get("envs", [])):
            env.np_random.bit_generator.state = s
        for noise, s in zip(self.noises[1:], state.get("noises", [])):
            noise.rng.bit_generator.state = s
