"""`VehicleVectorEnv`: N vehicles as one `gymnasium.vector.VectorEnv` (DESIGN §5 "Many vehicles, many machines").

    envs = gymnasium.make_vec("quadsitl/Goto-v0", num_envs=16, vectorization_mode="vector_entry_point",
                              udp=14550, training=True)         # sitl-run --lockstep --vehicles 16
    obs, info = envs.reset(seed=1)                                # (16, obs_dim) float32
    obs, reward, terminated, truncated, info = envs.step(actor(obs))   # one forward for all 16

The vehicles of a :class:`agent.vehicles.fleet.Fleet` (one port's N systems, or N processes at PORT + 10·i),
stepped by the one stepping path (agent/vehicles/stepping.py): a round's commands in one datagram per
port, observation, reward, termination and truncation computed as arrays. Vehicle i draws its
starts from its own generator, seeded by ``reset(seed=S)`` as training's vehicle i is
(agent.vehicles.rollouts.vehicle_seed(S, i)).

Autoreset: ``AutoresetMode.SAME_STEP`` (``metadata["autoreset_mode"]``). When vehicle i's episode
ends at a step (terminated or truncated), that step returns the *first observation of its next
episode* in ``obs[i]``; the last observation of the ended episode is ``info["final_obs"][i]`` and
its info ``info["final_info"]`` (gymnasium's layout: ``info["_final_obs"]`` marks the vehicles
that ended). So every step's transition goes to a replay buffer whole, with no step wasted on a
reset::

    next_obs = final_observations(obs, terminated, truncated, info)    # final_obs where one ended
    buffer.add(prev_obs, actions, reward, next_obs, terminated)       # bootstrap unless terminated
    prev_obs = obs

``terminated`` is a terminal state (success, crash, divergence, training's tilted/lost: no
bootstrap), ``truncated`` the time limit (bootstrap from ``final_obs``).

``info`` (each key an array over the vehicles, with gymnasium's ``_key`` mask): ``reason``,
``distance``, ``t``, ``success``, ``steps`` as agent/vehicles/env.py's, ``T_min`` where an ended episode
has one; ``passes`` after a step: its control periods that were passes that missed
(agent.mdp.rewards.passed_of; the learner's pass curriculum charges them). A vehicle whose link failed in a step (agent/vehicles/fleet.py recovers it: reconnect, or a
restart of a spawned one) comes back with ``truncated`` set, reward 0, ``final_obs`` its last
observation, ``info["interrupted"]`` the error (mask ``_interrupted``) and a new episode: that
row is not a transition of the task, and a learner skips it (:func:`final_observations` does
not; a learner reads the mask). A vehicle that cannot be recovered ends the run with
:class:`agent.vehicles.link.LinkLost`.
"""
from __future__ import annotations

import numpy as np
import gymnasium as gym
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from agent.vehicles.fleet import Fleet
from agent.vehicles.link import LinkError, LinkLost
from agent.mdp.task import REASON_NAMES


def final_observations(obs: np.ndarray, terminated, truncated, info: dict) -> np.ndarray:
    """The next observation of each vehicle's transition of the last step: ``obs``, with the
    final observation of the episode where one ended (SAME_STEP autoreset, module docstring)."""
    done = np.asarray(terminated) | np.asarray(truncated)
    if not done.any():
        return obs
    out = np.array(obs, copy=True)
    for i in np.flatnonzero(done):
        out[i] = info["final_obs"][i]
    return out


class VehicleVectorEnv(gym.vector.VectorEnv):
    """The vehicles of ``fleet`` as a gymnasium vector env (module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, fleet: Fleet):
        self.fleet, self.stepper = fleet, fleet.stepper
        self.num_envs = n = len(fleet)
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (self.stepper.obs_builder.obs_dim,), np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self.render_mode = None
        self._rngs = [np.random.default_rng() for _ in range(n)]
        self._obs = np.zeros((n, self.stepper.obs_builder.obs_dim), dtype=np.float32)
        self._started = False
        # meanwhile(period, periods): the caller's work while the vehicles fly a step (Stepper.step)
        self.meanwhile = None

    @property
    def envs(self):
        """Each vehicle's own view (agent.vehicles.env.SitlEnv: its state, start, T_min, ...)."""
        return self.fleet.envs

    # -- gymnasium ---------------------------------------------------------------------------------------
    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        """Start an episode on every vehicle, or those of ``options["reset_mask"]`` (bool, N).
        ``seed``: an int seeds vehicle i's starts with agent.vehicles.rollouts.vehicle_seed(seed, i), a list
        gives each its own. ``options["start"]`` (N × 3, NED m) and ``options["motion"]`` (N
        agent.mdp.task.Motion or None) place them instead of drawing."""
        from agent.vehicles.rollouts import vehicle_seed
        super().reset(seed=seed if isinstance(seed, int) else None)
        n = self.num_envs
        if seed is not None:
            seeds = [vehicle_seed(seed, i) for i in range(n)] if isinstance(seed, int) else list(seed)
            if len(seeds) != n:
                raise ValueError(f"reset: {len(seeds)} seeds for {n} vehicles")
            self._rngs = [np.random.default_rng(s) for s in seeds]
        options = dict(options or {})
        mask = np.asarray(options.get("reset_mask", np.ones(n, dtype=bool)), dtype=bool)
        if mask.shape != (n,):
            raise ValueError(f"reset: reset_mask must have shape ({n},), got {mask.shape}")
        starts, motions = options.get("start"), options.get("motion")
        rows = np.flatnonzero(mask)
        for i in rows:
            self._begin(i, None if starts is None else starts[i], None if motions is None else motions[i])
        self._obs[rows] = self.stepper.observe(rows)
        self._started = True
        return self._obs.copy(), self._infos(np.arange(n), np.zeros(n, dtype=np.int8))

    def step(self, actions):
        if not self._started:
            raise RuntimeError("step before reset: call reset() first")
        n = self.num_envs
        actions = np.asarray(actions, dtype=np.float64).reshape(n, 3)
        out = self.stepper.step(np.arange(n), actions, self.meanwhile)
        self.fleet.flew(out.rows)
        reward = np.zeros(n)
        terminated, truncated = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        reason = np.zeros(n, dtype=np.int8)
        rows = out.rows
        reward[rows], terminated[rows], truncated[rows], reason[rows] = out.reward, out.terminated, out.truncated, out.reason
        passes = np.zeros(n)
        passes[rows] = out.passes
        final_obs = self._obs.copy()                  # the interrupted keep their last observation
        final_obs[rows] = out.obs
        self._obs[rows] = out.obs
        failed = sorted(out.failed)
        truncated[failed] = True
        ended = np.flatnonzero(terminated | truncated)
        info = {}
        if len(ended):
            # the ended episodes' infos (before their vehicles are reset), gymnasium's SAME_STEP layout
            info["final_info"] = self._infos(ended, reason[ended], interrupted=out.failed)
            objs = np.full(n, None, dtype=object)
            for i in ended:
                objs[i] = final_obs[i]
            info["final_obs"], info["_final_obs"] = objs, terminated | truncated
            for i in failed:
                self._recover(i, out.failed[i])
            for i in ended:
                self._begin(i)
            self._obs[ended] = self.stepper.observe(ended)
        info.update(self._infos(np.arange(n), np.where(terminated | truncated, 0, reason).astype(np.int8)))
        info["passes"], info["_passes"] = passes, np.ones(n, dtype=bool)
        if failed:                                    # beside final_info's: the mask a learner skips rows by
            info["interrupted"], info["_interrupted"] = info["final_info"]["interrupted"], info["final_info"]["_interrupted"]
        return self._obs.copy(), reward, terminated, truncated, info

    def close_extras(self, **kwargs) -> None:
        self.fleet.close()

    # -- pieces --------------------------------------------------------------------------------------------
    def _begin(self, i: int, start=None, motion=None) -> None:
        """A new episode of vehicle ``i``: at ``start`` (in ``motion``), or drawn from its generator.
        A vehicle that fails to reset is recovered and tried again (bounded by the fleet's strikes)."""
        while True:
            if start is None:
                start_i, motion_i = self.stepper.draw_start(self._rngs[i], i)
            else:
                start_i, motion_i = start, motion
            try:
                self.stepper.reset(i, start_i, 0.0, motion_i)
                return
            except LinkError as e:
                self._recover(i, e)

    def _recover(self, i: int, error: LinkError) -> None:
        if not self.fleet.recover(i, error):
            raise LinkLost(f"vehicle {i} of the vector env is gone: {self.fleet.dropped[i]}")

    def _infos(self, rows: np.ndarray, reason: np.ndarray, interrupted: dict | None = None) -> dict:
        """The ``info`` of ``rows`` (ended for ``reason`` codes) as gymnasium's vector layout:
        arrays over all N with a ``_key`` mask each."""
        n, st = self.num_envs, self.stepper
        has = np.zeros(n, dtype=bool)
        has[rows] = True
        names = np.full(n, None, dtype=object)
        names[rows] = [REASON_NAMES[c] for c in reason]
        distance, t = np.zeros(n), np.zeros(n)
        distance[rows] = st.distance[rows]
        t[rows] = [st.t(i) for i in rows]
        steps = np.zeros(n, dtype=np.int64)
        steps[rows] = st.steps[rows]
        info = {"reason": names, "distance": distance, "t": t, "success": names == "success", "steps": steps}
        for key in list(info):
            info["_" + key] = has
        t_min = np.zeros(n)
        has_t_min = np.zeros(n, dtype=bool)
        for i, code in zip(rows, reason):
            if code and st.compute_t_min[i] and st.motion[i].at_rest and st.start[i] is not None:
                t_min[i], has_t_min[i] = st.T_min(i), True
        if has_t_min.any():
            info["T_min"], info["_T_min"] = t_min, has_t_min
        if interrupted:
            text = np.full(n, None, dtype=object)
            mask = np.zeros(n, dtype=bool)
            for i, e in interrupted.items():
                text[i], mask[i] = str(e), True
            info["interrupted"], info["_interrupted"] = text, mask
        return info
