"""`SitlEnv`: the thesis task (§3.1–3.3.4) as a gymnasium environment flying one `sitl-run` vehicle in lockstep.

    env = SitlEnv(link, task)                 # link: an agent.vehicles.link.Link (connected here)
    env = gymnasium.make("quadsitl/Goto-v0", udp=14550)     # the same, registered (agent/vehicles/envs.py)

One vehicle: one row of an :class:`agent.vehicles.stepping.Stepper`, where the decision (clipping, the
moment scale, ``action_repeat``), the terminal rules, the reward and the observation are computed
for every caller alike (that module says how). Many vehicles in one pilot are rows of one stepper
(agent/vehicles/fleet.py, agent/vehicles/vector_env.py); each row's ``SitlEnv`` is a view of it.

Two modes (DESIGN §5: training and evaluation are separate). ``training = False`` (evaluation,
the default): the thesis task — starts on the sphere, the task's terminal rules, time limit and
reward. ``training = True``: the task's ``train:`` part — its start distribution
(agent.mdp.task.sample_training_start: exploring starts, some in motion) and its own rules and
reward (``TaskConfig.training()``). The observation is the same in both.

reset: the vehicle is placed (MAV_CMD_USER_1) at rest, level, with yaw 0 as in the thesis (§3.2,
all state variables but the position are zero): in evaluation at a random point on the sphere of
radius r around the target (eq 3.1, or uniform on the sphere: ``task.start_sampling``);
``options={"start": (x, y, z)}`` (and optionally ``"yaw"``) places it at a given point instead
(evaluation on fixed starts), and ``"motion"`` (an agent.mdp.task.Motion) sets its velocity,
attitude and rates right after (MAV_CMD_USER_2, reset in motion). A training start in motion
goes the same way.

step: the action (a_T, a_My, a_Mx), each in [−1, 1], is one decision (agent/vehicles/stepping.py).

``info`` (every step): ``reason`` (None, "success", "timeout", "diverged" or "crash"),
``distance`` (m), ``t`` (s since the reset), ``success``, ``steps``; on the episode's last
step also ``T_min`` (s, the point-mass time-optimal bound of this episode to the nearest point of
the success sphere, agent/mdp/tmin.py, from the vehicle's own parameters read over the link) where it
is defined: ``compute_t_min`` on and a start at rest (no NaN in ``info``, so equal episodes give
equal infos, as gymnasium's environment checker asks). ``env.T_min`` is the same value (NaN where
undefined), computed when first asked for, so no reset waits for it. An evaluation over a fleet
(agent/vehicles/rollouts.py) turns the envs' own T_min off and solves its starts' side by side instead.

The link's own failures are not outcomes of the task: :class:`agent.vehicles.link.LinkLost` and
:class:`agent.vehicles.link.VehicleRestarted` propagate; :meth:`SitlEnv.recover` waits for the vehicle
and the caller discards the interrupted episode.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np

from agent.vehicles.link import Link, State, VehicleInfo
from agent.vehicles.links import Links
from agent.vehicles.stepping import GROUND_Z_M, Stepper, state_rows  # noqa: F401 (GROUND_Z_M: the env's API)
from agent.mdp.task import TaskConfig, approach_rows


class SitlEnv(gym.Env):
    """Fly the vehicle at ``link`` (an :class:`agent.vehicles.link.Link`, connected here) on ``task``; or,
    made by :meth:`view`, row ``row`` of a :class:`~agent.vehicles.stepping.Stepper` of many vehicles."""

    metadata = {"render_modes": []}

    def __init__(self, link: Link | None, task: TaskConfig | None = None, record_path: bool = False,
                 compute_t_min: bool = True, action_repeat: int | None = None, training: bool = False, *,
                 stepper: Stepper | None = None, row: int = 0):
        if stepper is None:
            if link.info is None:
                link.connect()
            stepper = Stepper(Links([link]), task, action_repeat=action_repeat, training=training,
                              compute_t_min=compute_t_min, record_path=record_path)
        self.stepper, self.row = stepper, row
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (stepper.obs_builder.obs_dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)

    @classmethod
    def view(cls, stepper: Stepper, row: int) -> "SitlEnv":
        """Row ``row`` of ``stepper`` as one vehicle's env (its settings are the stepper's row)."""
        return cls(None, stepper=stepper, row=row)

    # -- what the env is (the stepper's row) -------------------------------------------------------------
    @property
    def link(self) -> Link:
        return self.stepper.links[self.row]

    @property
    def task(self) -> TaskConfig:
        return self.stepper.task

    @property
    def info_vehicle(self) -> VehicleInfo:
        return self.stepper.infos[self.row]

    @property
    def obs_builder(self):
        return self.stepper.obs_builder

    @property
    def action_repeat(self) -> int:
        return self.stepper.action_repeat

    @property
    def moment_scale(self) -> float:
        return self.stepper.moment_scale

    @property
    def target(self) -> np.ndarray:
        return self.stepper.target

    def _row_flag(name: str, doc: str):          # noqa: N805 (a property factory of the class body)
        return property(lambda self: bool(getattr(self.stepper, name)[self.row]),
                        lambda self, v: getattr(self.stepper, name).__setitem__(self.row, bool(v)), doc=doc)

    training = _row_flag("training", "Training mode (its starts, rules and reward) or evaluation (module docstring).")
    compute_t_min = _row_flag("compute_t_min", "Whether the episode's T_min is solved for its info.")
    record_path = _row_flag("record_path", "Whether the positions of the episode are kept (``path``).")
    del _row_flag

    @property
    def rules(self) -> TaskConfig:
        """The terminal rules, time limit and reward in force: the task's, or training's own."""
        return self.stepper.rules(self.row)

    @property
    def v_max_mps(self) -> tuple[float, float, float]:
        return self.stepper.v_max_mps(self.row)

    @property
    def dt(self) -> float:
        """Control period, s (the vehicle's SIM_CTRL_MS)."""
        return float(self.stepper.dt[self.row])

    @property
    def state(self) -> State | None:
        return self.stepper.state(self.row)

    @property
    def start(self):
        return self.stepper.start[self.row]

    @property
    def motion(self):
        return self.stepper.motion[self.row]

    @property
    def path(self) -> list:
        return self.stepper.paths[self.row]

    @property
    def t(self) -> float:
        """Episode time, s (sim time since the reset)."""
        return self.stepper.t(self.row)

    @property
    def T_min(self) -> float:
        """This episode's T_min (s; module docstring), solved or fetched when first asked for."""
        return self.stepper.T_min(self.row)

    def t_min_job(self, start) -> tuple:
        """The arguments of agent.mdp.tmin.t_min for T_min from rest at ``start`` (:meth:`t_min_for`)."""
        return self.stepper.t_min_job(start, self.row)

    def t_min_for(self, start) -> float:
        """T_min (s) from rest at ``start`` to the nearest point of the success sphere (cached per start)."""
        return self.stepper.t_min_for(start, self.row)

    def closing_speed(self, s: State) -> float:
        """The speed of ``s`` toward the target, m/s (negative: moving away; 0 at the target)."""
        rows = state_rows([s])
        return float(approach_rows(rows[:, 1:4], rows[:, 4:7], self.target)[1][0])

    def info(self, reason: str | None) -> dict:
        """The ``info`` of the episode now, ended for ``reason`` (module docstring)."""
        return self.stepper.info(self.row, reason)

    # -- gymnasium ---------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        motion = options.get("motion")
        if options.get("start") is not None:
            start = np.asarray(options["start"], dtype=float)
        else:
            start, drawn = self.stepper.draw_start(self.np_random, self.row)
            motion = drawn if self.training else motion       # a training start brings its own motion
        self.stepper.reset(self.row, start, float(options.get("yaw", 0.0)), motion)
        return self.stepper.observe([self.row])[0], self.info(None)

    def step(self, action):
        out = self.stepper.step([self.row], np.asarray(action).reshape(1, 3))
        if out.failed:
            raise out.failed[self.row]
        return (out.obs[0], float(out.reward[0]), bool(out.terminated[0]), bool(out.truncated[0]),
                self.info(int(out.reason[0])))

    def recover(self, wait_s: float = 60.0) -> VehicleInfo:
        """After a link failure: wait for the vehicle (bounded), re-read its parameters."""
        self.link.reconnect(wait_s)
        return self.stepper.refresh(self.row)

    def close(self) -> None:
        self.link.close()
