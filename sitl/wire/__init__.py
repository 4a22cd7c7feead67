"""The MAVLink 2 wire format: the only package that knows MAVLink field names and units.

One module per role; every name is also importable from ``sitl.wire`` itself
(``from sitl import wire; wire.encode_reset(...)``):

* :mod:`~sitl.wire.protocol` — identity and command ids, pymavlink's enums (:class:`Result`,
  :class:`Severity`, :class:`SystemStatus`), message ids, the lockstep stamp :func:`time_boot_ms`,
  framing (CRC, :func:`batch`); sets ``MAVLINK20=1`` before pymavlink is imported;
* :mod:`~sitl.wire.signing` — MAVLink 2 message signing (:class:`Signing`, :func:`load_signing_key`);
* :mod:`~sitl.wire.encoder` — the vehicle's outbound frames (:class:`Encoder`, :class:`Framer`,
  :func:`strip_signatures` for recordings);
* :mod:`~sitl.wire.receiver` — the vehicle's inbound side (:class:`Receiver` -> SI requests);
* :mod:`~sitl.wire.navigation` — the autopilot face's inbound requests (modes, navigation
  commands, missions, standard setpoints), decoded by a ``Receiver(autopilot=True)``;
* :mod:`~sitl.wire.flight_events` — the STATUSTEXT grammar of flight boundaries;
* :mod:`~sitl.wire.client` — the pilot's and the tools' commands and decoders.

Units inside the project are SI (m, m/s, rad, rad/s, s); MAVLink units (ms, µs, cm, mm, 1e-7 deg,
cdeg) appear only here. Frames: NED inertial, FRD body (DESIGN §2). Geodesy (NED -> WGS-84) is
with the frames (:func:`sitl.frames.ned_to_geodetic`).
"""
from sitl.wire.protocol import *  # noqa: F401,F403
from sitl.wire.signing import *  # noqa: F401,F403
from sitl.wire.encoder import *  # noqa: F401,F403
from sitl.wire.receiver import *  # noqa: F401,F403
from sitl.wire.navigation import *  # noqa: F401,F403
from sitl.wire.flight_events import *  # noqa: F401,F403
from sitl.wire.client import *  # noqa: F401,F403

