"""One pilot, N vehicles at once (DESIGN §5 "Many vehicles, many machines").

    fleet = Fleet.open(14550, 16, task)             # sitl-run --lockstep --vehicles 16 (or --instance i, PORT + 10 i)
    results, failed = fleet.step({0: a0, 1: a1})     # one agent decision of each vehicle named
    # results[i] = (obs, reward, terminated, truncated, info), as SitlEnv.step; failed[i] = the LinkError

The vehicles are the rows of one :class:`agent.vehicles.stepping.Stepper` (the one stepping path: the
commands of a round in one datagram per port, observation, reward and termination as arrays),
each with its :class:`~agent.vehicles.env.SitlEnv` view in ``fleet.envs`` (its own start RNG, mode and
episode). Each vehicle keeps its own lockstep (agent/vehicles/link.py: the command stamped with its own
sim time, retried with the same stamp, never double-stepped).

A vehicle that fails in a step is reported in ``failed`` (its episode is the caller's to discard)
and the others' results stand. :meth:`Fleet.recover` then decides: a vehicle that still answers
(it restarted, or disarmed) is simply reset again; one that stopped answering is waited for
briefly (``reconnect_s``; a vehicle this pilot started is restarted first, agent/vehicles/spawn.py: the
whole process, with all its vehicles) and otherwise dropped with a message saying so; the others
fly on. Losing the last one is a :class:`~agent.vehicles.link.LinkLost`.

The episode drivers over a fleet (evaluation on indexed starts, training rollouts) are in
agent/vehicles/rollouts.py; the gymnasium vector env over one is agent/vehicles/vector_env.py.
"""
from __future__ import annotations

import sys

import numpy as np

from agent.vehicles.link import INSTANCE_PORT_STEP, LinkError, LinkLost
from agent.vehicles.links import Links
from agent.vehicles.stepping import Stepper
from sitl.launch import parse_address

STRIKES = 3                   # failures in a row (no step flown between them) after which a vehicle is dropped


def vehicle_addresses(udp: str | int, n: int) -> list[str]:
    """The addresses of ``n`` vehicles from the first one's: PORT + 10·i on the same host, as
    ``sitl-run --instance i`` places them."""
    host, port = parse_address(udp)
    if port + INSTANCE_PORT_STEP * (n - 1) > 65535:
        raise ValueError(f"{n} vehicles from port {port} run past port 65535")
    return [f"{host}:{port + INSTANCE_PORT_STEP * i}" for i in range(n)]


def say(text: str) -> None:
    """One line for the user on stderr, as the link says its own ('agent: ...')."""
    print(f"agent: {text}", file=sys.stderr, flush=True)


class Fleet:
    """The vehicles of ``stepper`` (or of the ``SitlEnv`` views given: one stepper's rows, or a
    vehicle of its own each, then put on one new stepper), stepped together (module docstring).

    ``revive(i)``: called for a vehicle that stopped answering before it is waited for (a
    spawned fleet restarts its process there); ``log``: one-line messages for the user.
    """

    def __init__(self, vehicles, reconnect_s: float = 5.0, revive=None, log=None):
        if isinstance(vehicles, Stepper):
            self.stepper = vehicles
        else:
            envs = list(vehicles)
            if not envs:
                raise ValueError("a fleet needs at least one vehicle")
            first = envs[0].stepper
            if all(e.stepper is first for e in envs) and [e.row for e in envs] == list(range(first.n)):
                self.stepper = first
            else:                        # separate envs: their vehicles as the rows of one stepper
                e0 = envs[0]
                self.stepper = Stepper(Links([e.link for e in envs]), e0.task, e0.action_repeat, e0.training,
                                       e0.compute_t_min, e0.record_path)
                self.stepper.obs_builder = e0.obs_builder
        from agent.vehicles.env import SitlEnv  # here: agent-fly parses its options and spawns first
        self.envs = [SitlEnv.view(self.stepper, i) for i in range(self.stepper.n)]
        self.alive = [True] * len(self.envs)
        self.reconnect_s = reconnect_s
        self.revive = revive
        self._log = log or say
        self.dropped: dict[int, str] = {}       # vehicle -> why it was dropped
        self._strikes = [0] * len(self.envs)      # failures since the vehicle last flew a step

    @classmethod
    def open(cls, udp: str | int, n: int, task, ports: list | None = None, settle_s: float = 0.5,
             connect_timeout_s: float = 30.0,
             reconnect_s: float = 5.0, revive=None, log=None, reply_timeout_s: float = 0.25, action_repeat=None,
             training: bool = False, compute_t_min: bool = True, record_path: bool = False) -> "Fleet":
        """The first ``n`` vehicles found at ``udp`` (agent.vehicles.links.Links.discover: those of that port,
        then PORT + 10·i; or on ``ports``), connected (bounded), on ``task``."""
        links = Links.discover(udp, n, ports=ports, settle_s=settle_s, connect_timeout_s=connect_timeout_s, log=log,
                               reply_timeout_s=reply_timeout_s)
        try:
            stepper = Stepper(links, task, action_repeat=action_repeat, training=training,
                              compute_t_min=compute_t_min, record_path=record_path)
        except BaseException:
            links.close()
            raise
        return cls(stepper, reconnect_s=reconnect_s, revive=revive, log=log)

    @classmethod
    def connect(cls, addresses: list[str], task, n: int | None = None, **kw) -> "Fleet":
        """:meth:`open` on the ports ``addresses`` whose vehicles are known (``n`` of them, default
        one each): no waiting for more than that."""
        return cls.open(addresses[0], len(addresses) if n is None else n, task, ports=list(addresses), settle_s=0.0,
                        **kw)

    def __len__(self) -> int:
        return len(self.envs)

    def live(self) -> list[int]:
        """The vehicles still flying, in order."""
        return [i for i, ok in enumerate(self.alive) if ok]

    def address(self, i: int) -> str:
        return self.envs[i].link.name

    # -- stepping ----------------------------------------------------------------------------------
    def step(self, actions: dict[int, np.ndarray]) -> tuple[dict[int, tuple], dict]:
        """One agent decision of each vehicle in ``actions`` (vehicle -> action): its
        ``action_repeat`` control periods (fewer if its episode ends). Returns (results, failed):
        ``results[i]`` as :meth:`SitlEnv.step`, ``failed[i]`` the LinkError that interrupted
        vehicle i (its episode is lost)."""
        rows = sorted(actions)
        out = self.stepper.step(rows, np.stack([np.asarray(actions[i], dtype=np.float64).reshape(3) for i in rows]))
        info = self.stepper.info
        results = {int(i): (out.obs[j], float(out.reward[j]), bool(out.terminated[j]), bool(out.truncated[j]),
                            info(int(i), int(out.reason[j]))) for j, i in enumerate(out.rows)}
        self.flew(results)
        return results, out.failed

    def flew(self, rows) -> None:
        """Vehicles ``rows`` flew a step: their failures are no longer "in a row" (:meth:`recover`)."""
        for i in rows:
            self._strikes[int(i)] = 0

    # -- failures ----------------------------------------------------------------------------------
    def recover(self, i: int, error: Exception) -> bool:
        """After vehicle ``i`` failed with ``error`` (its episode already discarded by the caller):
        True if it flies on, False if it was dropped. LinkLost when no vehicle is left."""
        env = self.envs[i]
        self._strikes[i] += 1
        if self._strikes[i] > STRIKES:
            why = f"{STRIKES} failures in a row, the last: {error}"
        elif not isinstance(error, LinkLost):        # restarted or disarmed: it answers; the next reset serves,
            env.link.state = None                    # compared with nothing of the vehicle before it
            return True
        else:
            if self.revive is not None:
                self.revive(i)
            try:
                env.recover(self.reconnect_s)
                return True
            except LinkError as e:
                why = str(e)
        self.alive[i] = False
        self.dropped[i] = why
        name = env.link.name
        env.close()
        left = len(self.live())
        self._log(f"vehicle {i} at {name} dropped ({why}); its episode is discarded, "
                  f"{left} vehicle{'s' if left != 1 else ''} fly on")
        if not left:
            raise LinkLost(f"every vehicle of the fleet stopped answering (last: {why})")
        return False

    def finish_steps(self) -> None:
        """Wait out the steps in flight of a decision cut short (Ctrl-C, SIGTERM) before the
        vehicles fly again (:meth:`Links.finish_steps`)."""
        self.stepper.links.finish_steps()

    def close(self) -> None:
        self.stepper.links.close()


def open_fleet(args, task, log=None, spawned=None, **env_kwargs):
    """The fleet of --udp/--vehicles or --spawn: (fleet, spawned vehicles or None). LinkError if
    a vehicle does not answer (bounded); spawned ones are stopped again then. ``spawned``: the
    --spawn vehicles if already launched (agent-fly launches them before loading its pilot)."""
    if args.spawn is None:
        return Fleet.open(args.udp, args.vehicles, task, log=log, **env_kwargs), None
    if spawned is None:
        from agent.vehicles.spawn import SpawnedVehicles
        spawned = SpawnedVehicles(args.spawn, log_dir=args.spawn_log_dir, config=args.spawn_config,
                                  per_process=args.spawn_processes).launch()
    spawned.wait_ready()                  # SpawnError (a LinkError) if one cannot start
    (log or say)(f"spawned {spawned.describe()} (watch one: gcs-watch --udp {spawned.ports[0]})")
    try:
        fleet = Fleet.connect(spawned.addresses, task, n=spawned.n, revive=spawned.restart, log=log, **env_kwargs)
    except LinkError as e:
        tails = spawned.stderr_tails()
        spawned.stop()
        raise LinkError(f"{e}" + (f" [{tails}]" if tails else "")) from None
    return fleet, spawned
