"""Flight bookkeeping: boundaries, target, closest approach and outcome (DESIGN §3 reset, §4).

A flight begins when the vehicle is armed (by a reset or COMPONENT_ARM_DISARM) and ends on the
next reset, crash, disarm or shutdown. Its outcome: the final distance to the target, the
minimum distance over the flight (sampled every control period) and ``reached`` = minimum
distance <= the sim's target radius.
"""
from __future__ import annotations

import math

from sitl.wire import FlightEvent


def _distance(sqrt, x, y, z, tx, ty, tz):
    """|(x, y, z) − (tx, ty, tz)| in m: of floats (math.sqrt) or of arrays (numpy's), the same bits."""
    dx, dy, dz = x - tx, y - ty, z - tz
    return sqrt(dx * dx + dy * dy + dz * dz)


def sample_many(flights: list["Flights"], x, y, z) -> None:
    """:meth:`Flights.sample` of many vehicles' flights at once: their positions ``x``, ``y``, ``z``
    as arrays (m, NED), the distances on arrays (the same bits as one by one)."""
    import numpy as np
    target = flights[0].target_ned
    if all(f.target_ned is target for f in flights):      # the usual case: the sim's target, shared
        tx, ty, tz = target
    else:
        tx, ty, tz = np.array([f.target_ned for f in flights]).T
    for f, d in zip(flights, _distance(np.sqrt, x, y, z, tx, ty, tz).tolist()):
        if f.active:
            f.last_distance_m = d
            if d < f.min_distance_m:
                f.min_distance_m = d


class Flights:
    """Current flight state; ``start``/``end`` return the FlightEvent to announce and record."""

    def __init__(self, target_ned: tuple[float, float, float]):
        self.target_ned = tuple(target_ned)
        self.number = 0              # flights started so far; the current one if active
        self.active = False
        self.min_distance_m = math.inf
        self.last_distance_m = math.inf

    def distance(self, x: float, y: float, z: float) -> float:
        return _distance(math.sqrt, x, y, z, *self.target_ned)

    def start(self, x: float, y: float, z: float) -> FlightEvent:
        self.number += 1
        self.active = True
        self.last_distance_m = self.min_distance_m = self.distance(x, y, z)
        return FlightEvent("start", self.number)

    def sample(self, x: float, y: float, z: float) -> None:
        """Track the distance to the target (call once per control period while active)."""
        d = self.distance(x, y, z)
        self.last_distance_m = d
        if d < self.min_distance_m:
            self.min_distance_m = d

    def end(self, reason: str, x: float, y: float, z: float, radius_m: float) -> FlightEvent:
        self.sample(x, y, z)
        self.active = False
        return FlightEvent("end", self.number, reason, self.last_distance_m, self.min_distance_m,
                           self.min_distance_m <= radius_m)
