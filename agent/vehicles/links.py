"""N vehicles stepped together (:class:`Links`) and found by their HEARTBEATs (:meth:`Links.discover`).

The vehicles are :class:`agent.vehicles.link.Link` s, on one port (the N systems of one ``sitl-run
--vehicles N``, DESIGN §3 "Many vehicles in one process") or many (``sitl-run --instance i`` at
PORT + 10·i): the commands of a round go out as one datagram per port, the replies are taken as
they come and handed to each vehicle by its sysid, each vehicle keeping its own lockstep
(agent/vehicles/link.py says how and why it is safe). This is the training hot path: a round is one
datagram out per port and the datagrams of the replies in, nothing else.
"""
from __future__ import annotations

import math
import select
import time

from agent.vehicles.errors import LinkError, LinkLost, VehicleDisarmed
from agent.vehicles.link import COMMAND_DATAGRAM_BYTES, INSTANCE_PORT_STEP, Link, State, UdpPort, _PendingStep
from sitl import wire
from sitl.launch import parse_address


class Links:
    """N vehicles (:class:`Link`, connected) stepped together, row i = ``links[i]`` (module docstring).

    :meth:`send_steps` sends a command to each row named, all those on one port in one datagram;
    :meth:`wait_steps` returns the rows whose replies are complete, a port's at once (its
    vehicles were stepped together, and their next commands go out together), the ports as they
    come (at least one), sending a command again, with the same stamp, once its
    ``reply_timeout_s`` has passed.
    """

    def __init__(self, links: list[Link]):
        self.links = list(links)
        self._row = {id(link): i for i, link in enumerate(self.links)}
        self._waiting: set[int] = set()           # rows with a step in flight
        self._on_port: dict[int, set] = {}        # id(port) -> its rows with a step in flight
        self._udp: dict[int, UdpPort] = {}        # id(port) -> port
        self._due = math.inf                      # the earliest deadline of a step in flight (or earlier)

    def __len__(self) -> int:
        return len(self.links)

    def __getitem__(self, i: int) -> Link:
        return self.links[i]

    def __iter__(self):
        return iter(self.links)

    @property
    def ports(self) -> list[UdpPort]:
        return list({id(link.udp): link.udp for link in self.links}.values())

    def close(self) -> None:
        for link in self.links:
            link.close()

    # -- finding the vehicles -------------------------------------------------------------------------
    @classmethod
    def discover(cls, udp: str | int, n: int, ports: list | None = None, connect_timeout_s: float = 10.0,
                 settle_s: float = 0.5, log=None, **link_kw) -> "Links":
        """The first ``n`` vehicles found by their HEARTBEATs (bounded by ``connect_timeout_s``),
        connected: those of the port ``udp`` in sysid order (one ``sitl-run --vehicles N``), then,
        if it has fewer, those at PORT + 10, PORT + 20, ... (``sitl-run --instance i``). ``ports``:
        the addresses to look at instead (in order). A port's vehicles count once none new has
        been heard there for ``settle_s`` (a port with all ``n`` at once counts at once).
        LinkLost names what was found where if fewer than ``n`` answer."""
        if n < 1:
            raise ValueError(f"vehicles: must be >= 1, got {n}")
        if ports is None:
            host, port = parse_address(udp)
            if port + INSTANCE_PORT_STEP * (n - 1) > 65535:
                raise ValueError(f"{n} vehicles from port {port} run past port 65535")
            ports = [f"{host}:{port + INSTANCE_PORT_STEP * i}" for i in range(n)]
        found = _find(ports, n, connect_timeout_s, settle_s)
        links = []
        try:
            for udp_port, sysid in found:
                link = Link(udp=udp_port, connect_timeout_s=connect_timeout_s, log=log, **link_kw)
                link.attach(sysid)
                links.append(link)
        except BaseException:
            for link in links:
                link.close()
            for udp_port, _ in found:
                udp_port.close()
            raise
        return cls(links)

    # -- stepping -------------------------------------------------------------------------------------
    def send_steps(self, rows, coefficients) -> None:
        """Command each row of ``rows`` with its (c_T, c_My, c_Mx) of ``coefficients`` (each in
        [-1, 1]) stamped with its own sim time: one datagram per port. None of them may have a step
        in flight."""
        now = time.monotonic()
        frames: dict[int, list] = {}
        ports: dict[int, UdpPort] = {}
        links, waiting = self.links, self._waiting
        for r, (c_T, c_My, c_Mx) in zip(rows, coefficients):
            link = links[r]
            if link._pending is not None:
                raise RuntimeError(f"vehicle {r} at {link.name} has a step in flight already")
            udp = link.udp
            stamp = link.state.t_ms
            data = wire.encode_coefficients(udp.mav, stamp, c_T, c_My, c_Mx, link.target)
            link._pending, link._error = _PendingStep(stamp, data, now + link.reply_timeout_s, link.period_ms), None
            self._due = min(self._due, now + link.reply_timeout_s)
            frames.setdefault(id(udp), []).append(data)
            ports[id(udp)] = udp
            waiting.add(r)
            self._on_port.setdefault(id(udp), set()).add(r)
        self._udp.update(ports)
        for key, udp in ports.items():
            for datagram in wire.batch(frames[key], COMMAND_DATAGRAM_BYTES):
                udp.send(datagram)

    def wait_steps(self) -> tuple[dict[int, State], dict[int, LinkError]]:
        """The rows whose step ended: (row -> new state, row -> the LinkError that ended it:
        LinkLost after the retries, VehicleDisarmed, VehicleRestarted). At least one, unless no
        row has a step in flight."""
        done: dict[int, State] = {}
        failed: dict[int, LinkError] = {}
        waiting = self._waiting
        while waiting:
            self._collect(done, failed)
            if done or failed:
                break
            if time.monotonic() >= self._due:
                self._resend_due(failed)
                if failed:
                    break
            socks = [self._udp[key] for key in self._on_port]
            ready = select.select(socks, [], [], max(0.0, self._due - time.monotonic()))[0]
            for udp in ready:
                udp.pump(0.0)
        return done, failed

    def _resend_due(self, failed: dict) -> None:
        """Send the commands whose reply is overdue again (same stamp: never a double step), or
        fail their rows once the retries are used (VehicleDisarmed if the vehicle said it
        disarmed); ``_due`` becomes the next deadline."""
        links, now = self.links, time.monotonic()
        again: dict[int, list] = {}
        next_due = math.inf
        for r in self._waiting:
            link = links[r]
            p = link._pending
            if p is None:                     # its reply is in; its port's others are not yet
                continue
            if now >= p.deadline:
                if link.armed is False and link.flight_end is not None:
                    # disarmed (crash or disarm): the vehicle answers with the unchanged state; say so
                    failed[r] = VehicleDisarmed(f"vehicle at {link.name} is disarmed "
                                                f"({link.flight_end.reason}); reset it first")
                    continue
                if p.attempts >= link.retries:
                    failed[r] = LinkLost(f"vehicle at {link.name} stopped answering lockstep commands "
                                         f"({link.retries + 1} tries, {link.reply_timeout_s:g} s each)")
                    continue
                p.attempts += 1
                link.retried += 1
                p.deadline = now + link.reply_timeout_s
                again.setdefault(id(link.udp), []).append(p.data)
            next_due = min(next_due, p.deadline)
        for key, frames in again.items():
            for datagram in wire.batch(frames, COMMAND_DATAGRAM_BYTES):
                self._udp[key].send(datagram)
        for r in failed:
            links[r]._pending = None
            self._settle(r)
        self._due = next_due

    def _settle(self, r: int) -> None:
        """Row ``r``'s step is over: no longer waited for."""
        self._waiting.discard(r)
        key = id(self.links[r].udp)
        rows = self._on_port.get(key)
        if rows is not None:
            rows.discard(r)
            if not rows:
                del self._on_port[key]

    def _collect(self, done: dict, failed: dict) -> None:
        """Take the rows of each port whose steps all ended (the port's ``completed``)."""
        row_of = self._row
        for key, rows in list(self._on_port.items()):
            udp = self._udp[key]
            if len(udp.completed) < len(rows):
                continue
            mine = [link for link in udp.completed if row_of.get(id(link)) in rows]
            if len(mine) < len(rows):
                continue                          # the rest of this port's round is still coming
            udp.completed = [link for link in udp.completed if row_of.get(id(link)) not in rows]
            for link in mine:
                r = row_of[id(link)]
                self._settle(r)
                if link._error is not None:
                    failed[r], link._error = link._error, None
                else:
                    done[r] = link.state

    def step(self, rows, coefficients) -> tuple[dict[int, State], dict[int, LinkError]]:
        """:meth:`send_steps` then :meth:`finish_steps`."""
        self.send_steps(rows, coefficients)
        return self.finish_steps()

    def finish_steps(self) -> tuple[dict[int, State], dict[int, LinkError]]:
        """:meth:`wait_steps` until no row has a step in flight (bounded by the links' retries):
        each vehicle is then free for its next command. Also what waits out a decision cut short
        by Ctrl-C or SIGTERM (Fleet.finish_steps), its ends discarded."""
        done: dict[int, State] = {}
        failed: dict[int, LinkError] = {}
        while self._waiting:
            d, f = self.wait_steps()
            done.update(d)
            failed.update(f)
        return done, failed


def _find(ports: list, n: int, timeout_s: float, settle_s: float) -> list[tuple[UdpPort, int]]:
    """(port, sysid) of the first ``n`` vehicles heard on ``ports`` (Links.discover), bounded."""
    udps = [UdpPort(address) for address in ports]
    for udp in udps:
        udp.open()
    t0 = time.monotonic()
    deadline, last_new, beat = t0 + timeout_s, t0, 0.0
    known = 0

    def chosen():
        out = []
        for udp in udps:
            out += [(udp, s) for s in sorted(udp.heard)]
        return out[:n]
    try:
        while True:
            now = time.monotonic()
            heard = sum(len(udp.heard) for udp in udps)
            if heard != known:
                known, last_new = heard, now
            if len(udps[0].heard) >= n or (heard >= n and now - last_new >= settle_s):
                break
            if now >= deadline:
                said = "; ".join(f"sysid {', '.join(map(str, sorted(u.heard)))} at {u.address}" for u in udps if u.heard)
                silent = [u.address for u in udps if not u.heard]
                raise LinkLost(f"found {heard} of {n} vehicle{'s' if n != 1 else ''} within {timeout_s:g} s"
                               + (f": {said}" if said else "") + (f"; nothing at {', '.join(silent)}" if silent else "")
                               + f" (start `sitl-run --lockstep --vehicles {n} --port {udps[0].port}`, or "
                               f"`sitl-run --lockstep --instance i` for each vehicle i)")
            if now >= beat:
                for udp in udps:
                    udp.send_heartbeat()
                beat = now + 0.5
            wait = min(beat, deadline, last_new + settle_s if heard >= n else deadline) - time.monotonic()
            ready = select.select([u for u in udps if u.sock is not None], [], [], max(0.0, wait))[0]
            for udp in ready:
                udp.pump(0.0)
    except BaseException:
        for udp in udps:
            udp.close()
        raise
    found = chosen()
    used = {id(udp) for udp, _ in found}
    for udp in udps:
        if id(udp) not in used:
            udp.close()
    return found
