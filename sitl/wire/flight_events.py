"""Flight announcements: the STATUSTEXT (severity INFO) grammar of flight boundaries, built and
parsed only here (``FLT 3 START``, ``FLT 3 END crash d=4.21 min=0.37 ok=1``)."""
from __future__ import annotations

import math
import re
from typing import NamedTuple

__all__ = ["FlightEvent", "format_flight_event", "parse_flight_event"]


class FlightEvent(NamedTuple):
    """A flight boundary: kind 'start' or 'end'; the end carries the outcome."""
    kind: str
    flight: int
    reason: str = ""                    # end: 'reset', 'crash', 'disarm', 'shutdown'
    final_distance_m: float = math.nan  # end: distance to the target when the flight ended
    min_distance_m: float = math.nan    # end: closest approach to the target
    reached: bool = False               # end: min distance <= sim target radius


_EVENT_RE = re.compile(r"FLT (\d+) (START|END)(?: (\w+) d=([\d.]+) min=([\d.]+) ok=([01]))?$")


def format_flight_event(ev: FlightEvent) -> str:
    """STATUSTEXT text (<= 50 characters), e.g. 'FLT 3 END crash d=4.21 min=0.37 ok=1'."""
    if ev.kind == "start":
        return f"FLT {ev.flight} START"
    d = min(ev.final_distance_m, 9999.99)
    dmin = min(ev.min_distance_m, 9999.99)
    return f"FLT {ev.flight} END {ev.reason} d={d:.2f} min={dmin:.2f} ok={int(ev.reached)}"


def parse_flight_event(text: str) -> FlightEvent | None:
    """The FlightEvent announced by a STATUSTEXT text, or None if the text is something else."""
    mt = _EVENT_RE.match(text.rstrip("\0"))
    if mt is None:
        return None
    if mt.group(2) == "START":
        return FlightEvent("start", int(mt.group(1)))
    if mt.group(3) is None:
        return None
    return FlightEvent("end", int(mt.group(1)), mt.group(3), float(mt.group(4)), float(mt.group(5)),
                       mt.group(6) == "1")
