"""The gymnasium environments of this package (DESIGN §5), registered when this module is imported.

    import gymnasium as gym
    import agent.vehicles.envs  # noqa: F401 -- registers quadsitl/Goto-v0

    env = gym.make("quadsitl/Goto-v0", udp=14550)                        # one vehicle: agent.vehicles.env.SitlEnv
    envs = gym.make_vec("quadsitl/Goto-v0", num_envs=16, vectorization_mode="vector_entry_point",
                        udp=14550)                                          # 16: agent.vehicles.vector_env.VehicleVectorEnv

(``gym.make("agent.vehicles.envs:quadsitl/Goto-v0", ...)`` imports it for you.) Both fly ``sitl-run
--lockstep`` vehicles: ``udp`` is PORT or HOST:PORT; ``make_vec`` flies the ``num_envs`` first
vehicles found there (the N systems of one ``sitl-run --vehicles N``, or ``sitl-run --instance i``
at PORT + 10·i; agent.vehicles.links.Links.discover), ``make`` the one of system ``sysid`` (default: the
first heard). Keywords of both:

* ``training`` (default False): the task's ``train:`` part (exploring starts, some in motion, its
  own rules and reward), or the thesis evaluation;
* ``config``: a YAML file with a ``task:`` section (as ``agent-fly --config``), or ``task``: an
  agent.mdp.task.TaskConfig; default the shipped task;
* ``action_repeat``: control periods per decision (default the task's);
* ``compute_t_min`` (default: not ``training``): the episode's T_min in the last step's info;
* ``connect_timeout_s`` (default 10 s), ``reply_timeout_s`` (default 0.25 s).

Neither wraps a time limit: the task's own limit ends an episode as truncated.
"""
from __future__ import annotations

import gymnasium as gym

ENV_ID = "quadsitl/Goto-v0"


def _task(task=None, config: str | None = None, action_repeat: int | None = None):
    from agent.mdp.task import load_task_config
    from sitl import config as sitl_config
    if task is not None and config is not None:
        raise ValueError("give task or config, not both")
    if task is None:
        user = None
        if config is not None:
            user = sitl_config.read_yaml(config)
            sitl_config.check_sections(user, ("task",), config)
        task = load_task_config(user)
    return task, task.action_repeat if action_repeat is None else action_repeat


def make_env(udp, sysid: int | None = None, training: bool = False, config: str | None = None, task=None,
             action_repeat: int | None = None, compute_t_min: bool | None = None, connect_timeout_s: float = 10.0,
             reply_timeout_s: float = 0.25):
    """One vehicle at ``udp`` (module docstring): an agent.vehicles.env.SitlEnv."""
    from agent.vehicles.env import SitlEnv
    from agent.vehicles.link import Link
    task, repeat = _task(task, config, action_repeat)
    link = Link(udp, sysid=sysid, connect_timeout_s=connect_timeout_s, reply_timeout_s=reply_timeout_s)
    link.connect()
    try:
        return SitlEnv(link, task, action_repeat=repeat, training=training,
                       compute_t_min=not training if compute_t_min is None else compute_t_min)
    except BaseException:
        link.close()
        raise


def make_vector_env(num_envs: int, udp, training: bool = False, config: str | None = None, task=None,
                    action_repeat: int | None = None, compute_t_min: bool | None = None,
                    connect_timeout_s: float = 10.0, reply_timeout_s: float = 0.25):
    """``num_envs`` vehicles found at ``udp`` (module docstring): an agent.vehicles.vector_env.VehicleVectorEnv."""
    from agent.vehicles.fleet import Fleet
    from agent.vehicles.vector_env import VehicleVectorEnv
    task, repeat = _task(task, config, action_repeat)
    fleet = Fleet.open(udp, num_envs, task, connect_timeout_s=connect_timeout_s, reply_timeout_s=reply_timeout_s,
                       action_repeat=repeat, training=training,
                       compute_t_min=not training if compute_t_min is None else compute_t_min)
    return VehicleVectorEnv(fleet)


if ENV_ID not in gym.registry:
    gym.register(ENV_ID, entry_point="agent.vehicles.envs:make_env", vector_entry_point="agent.vehicles.envs:make_vector_env")
