"""The flight recorder (DESIGN §4), one module per role.

* :mod:`sitl.schemas` (shared, outside this package) — jsonschemas of our topics and the Foxglove types, the JSON encoder;
* :mod:`sitl.recorder.recorder` — :class:`Recorder`: what is recorded when (state, flight events, log, MAVLink), failures;
* :mod:`sitl.recorder.channels` — the channels of a file or live sink: one per topic, one per MAVLink peer;
* :mod:`sitl.recorder.display` — the Foxglove display topics: pose, trail, GPS fix, scene, their rates;
* :mod:`sitl.recorder.parts` — the run's files: names, NAME.mcap.part → NAME.mcap, rotation, metadata;
* :mod:`sitl.recorder.mcap_writer` — the lean MCAP writer of the hot path (and the ``mcap`` fallback);
* :mod:`sitl.recorder.reader` — reading recordings back (finished or truncated, a rotated run's parts), ``recover``.
"""
from sitl.recorder.recorder import Recorder, RecorderError, make_run_name
from sitl.schemas import FLIGHT_SCHEMA, FOXGLOVE_SCHEMAS, STATE_FIELDS, STATE_FLAGS, STATE_SCHEMA

__all__ = ["Recorder", "RecorderError", "make_run_name", "FLIGHT_SCHEMA", "FOXGLOVE_SCHEMAS", "STATE_FIELDS",
           "STATE_FLAGS", "STATE_SCHEMA"]
