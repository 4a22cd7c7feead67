"""One pilot, N vehicles at once: N links, their commands sent before any reply is read (DESIGN §5).

    fleet = Fleet.connect(vehicle_addresses("14550", 2), task)      # sitl-run --lockstep --instance 0, 1
    results, failed = fleet.step({0: a0, 1: a1})                     # one agent decision of each vehicle
    # results[i] = (obs, reward, terminated, truncated, info), as SitlEnv.step; failed[i] = the LinkError

Each vehicle keeps its own lockstep (agent/link.py: the command stamped with its own sim time,
retried with the same stamp, never double-stepped); the fleet only overlaps the waits: every
vehicle's command goes out first, then the replies are read as they arrive from N non-blocking
sockets (``select``), and a vehicle whose decision has control periods left (``action_repeat``)
gets its next command as soon as its reply is in. :meth:`Fleet.step` is one decision of each
vehicle; :meth:`Fleet.send` and :meth:`Fleet.wait` are its halves, for a driver that decides
for each vehicle as its result comes (agent/rollouts.py's evaluation) rather than in rounds.

A vehicle that fails in a step is reported in ``failed`` (its episode is the caller's to discard)
and the others' results stand. :meth:`Fleet.recover` then decides: a vehicle that still answers
(it restarted, or disarmed) is simply reset again; one that stopped answering is waited for
briefly (``reconnect_s``; a vehicle this pilot started is restarted first, agent/spawn.py) and
otherwise dropped with a message saying so; the others fly on. Losing the last one is a
:class:`~agent.link.LinkLost`.

The episode drivers over a fleet (evaluation on indexed starts, training rollouts) are in
agent/rollouts.py.
"""
from __future__ import annotations

import select
import sys
import time

import numpy as np

from agent.link import Link, LinkError, LinkLost
from sitl.launch import parse_address

INSTANCE_PORT_STEP = 10       # sitl-run --instance i binds PORT + 10·i (sitl/cli.py)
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
    """N :class:`SitlEnv`, one per vehicle, stepped together (module docstring).

    ``revive(i)``: called for a vehicle that stopped answering before it is waited for (a
    spawned fleet restarts its process there); ``log``: one-line messages for the user.
    """

    def __init__(self, envs: list, reconnect_s: float = 5.0, revive=None, log=None):
        if not envs:
            raise ValueError("a fleet needs at least one vehicle")
        self.envs = list(envs)
        self.alive = [True] * len(envs)
        self.reconnect_s = reconnect_s
        self.revive = revive
        self._log = log or say
        self.dropped: dict[int, str] = {}       # vehicle -> why it was dropped
        self._strikes = [0] * len(envs)           # failures since the vehicle last flew a step
        self._deciding: dict[int, list] = {}      # vehicle -> [action, reward so far, periods left] (send/wait)

    @classmethod
    def connect(cls, addresses: list[str], task, connect_timeout_s: float = 30.0, reconnect_s: float = 5.0,
                revive=None, log=None, **env_kwargs) -> "Fleet":
        """Connect to each vehicle (bounded) and build its env with ``env_kwargs``; observation
        statistics are shared (one builder, as one vehicle would have)."""
        from agent.env import SitlEnv          # here: agent-fly parses its options and spawns first
        envs = []
        try:
            for address in addresses:
                link = Link(address, connect_timeout_s=connect_timeout_s, log=log)
                link.connect()
                envs.append(SitlEnv(link, task, **env_kwargs))
        except BaseException:
            for env in envs:
                env.close()
            raise
        for env in envs[1:]:
            env.obs_builder = envs[0].obs_builder
        return cls(envs, reconnect_s=reconnect_s, revive=revive, log=log)

    def __len__(self) -> int:
        return len(self.envs)

    def live(self) -> list[int]:
        """The vehicles still flying, in order."""
        return [i for i, ok in enumerate(self.alive) if ok]

    def address(self, i: int) -> str:
        return self.envs[i].link.address

    # -- stepping ----------------------------------------------------------------------------------
    def step(self, actions: dict[int, np.ndarray]) -> tuple[dict[int, tuple], dict[int, LinkError]]:
        """One agent decision of each vehicle in ``actions`` (vehicle -> action): its
        ``action_repeat`` control periods (fewer if its episode ends). Returns (results, failed):
        ``results[i]`` as :meth:`SitlEnv.step`, ``failed[i]`` the LinkError that interrupted
        vehicle i (its episode is lost). :meth:`send` then :meth:`wait` until all are in (so
        any decision still under way from an earlier :meth:`send` is collected too: a driver
        uses either step or send/wait)."""
        self.send(actions)
        results: dict[int, tuple] = {}
        failed: dict[int, LinkError] = {}
        while self._deciding:
            done, lost = self.wait()
            results.update(done)
            failed.update(lost)
        return results, failed

    def send(self, actions: dict[int, np.ndarray]) -> None:
        """Start one decision of each vehicle in ``actions`` (none may have one under way): the
        command of its first control period goes out now; :meth:`wait` collects the results."""
        for i, a in actions.items():
            env = self.envs[i]
            a = env.clip_action(a)
            self._deciding[i] = [a, 0.0, env.action_repeat]      # action, reward so far, periods left
            env.link.send_step(*env.coefficients(a))

    def deciding(self, i: int) -> bool:
        """Whether vehicle ``i`` has a decision under way (sent, its result not yet collected)."""
        return i in self._deciding

    def wait(self) -> tuple[dict[int, tuple], dict[int, LinkError]]:
        """The decisions that ended, as (results, failed) like :meth:`step`: at least one, unless
        none is under way. Each reply is taken as it arrives and a vehicle with control periods
        left gets its next command at once, so no vehicle waits for the others' replies (nor for
        the pilot's work on them) between the periods of one decision."""
        deciding, envs = self._deciding, self.envs
        results: dict[int, tuple] = {}
        failed: dict[int, LinkError] = {}
        while deciding:
            for i in list(deciding):
                env = envs[i]
                try:
                    state = env.link.poll_step(0.0)
                except LinkError as e:
                    failed[i] = e
                    del deciding[i]
                    continue
                if state is None:
                    continue
                d = deciding[i]
                r, terminated, truncated, reason = env.after_control(state, d[0])
                d[1] += r
                d[2] -= 1
                if terminated or truncated or not d[2]:
                    results[i] = env.finish_step(d[1], terminated, truncated, reason)
                    self._strikes[i] = 0
                    del deciding[i]
                else:
                    env.link.send_step(*env.coefficients(d[0]))
            if results or failed or not deciding:
                break
            links = [envs[i].link for i in deciding]
            timeout = min(link.step_deadline for link in links) - time.monotonic()
            select.select(links, [], [], max(0.0, timeout))
        return results, failed

    # -- failures ----------------------------------------------------------------------------------
    def recover(self, i: int, error: Exception) -> bool:
        """After vehicle ``i`` failed with ``error`` (its episode already discarded by the caller):
        True if it flies on, False if it was dropped. LinkLost when no vehicle is left."""
        env = self.envs[i]
        self._strikes[i] += 1
        if self._strikes[i] > STRIKES:
            why = f"{STRIKES} failures in a row, the last: {error}"
        elif not isinstance(error, LinkLost):        # restarted or disarmed: it answers; the next reset serves
            env.state = None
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
        env.close()
        left = len(self.live())
        self._log(f"vehicle {i} at {env.link.address} dropped ({why}); its episode is discarded, "
                  f"{left} vehicle{'s' if left != 1 else ''} fly on")
        if not left:
            raise LinkLost(f"every vehicle of the fleet stopped answering (last: {why})")
        return False

    def close(self) -> None:
        for env in self.envs:
            env.close()


def open_fleet(args, task, log=None, spawned=None, **env_kwargs):
    """The fleet of --udp/--vehicles or --spawn: (fleet, spawned vehicles or None). LinkError if
    a vehicle does not answer (bounded); spawned ones are stopped again then. ``spawned``: the
    --spawn vehicles if already launched (agent-fly launches them before loading its pilot)."""
    if args.spawn is None:
        return Fleet.connect(vehicle_addresses(args.udp, args.vehicles), task, log=log, **env_kwargs), None
    if spawned is None:
        from agent.spawn import SpawnedVehicles
        spawned = SpawnedVehicles(args.spawn, log_dir=args.spawn_log_dir, config=args.spawn_config).launch()
    spawned.wait_ready()                  # SpawnError (a LinkError) if one cannot start
    (log or say)(f"spawned {spawned.n} sitl-run --lockstep at {', '.join(spawned.addresses)} "
                     f"(watch one: gcs-watch --udp {spawned.ports[0]})")
    try:
        fleet = Fleet.connect(spawned.addresses, task, revive=spawned.restart, log=log, **env_kwargs)
    except LinkError as e:
        tails = "; ".join(f"vehicle {i}: {t}" for i in range(spawned.n) if (t := spawned.stderr_tail(i)))
        spawned.stop()
        raise LinkError(f"{e}" + (f" [{tails}]" if tails else "")) from None
    return fleet, spawned
