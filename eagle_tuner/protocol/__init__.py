"""The tuner-vehicle protocol's message types (docs/protocol.md), in one zenoh-free module.

Layer: above core (of which it uses only the error base, core.errors), beside sim and firmware
(neither imports the other), below the link, the fit and the review (core < protocol, sim, firmware
< link, fit, autotune, review < app < cli); imports neither viser nor zenoh
(tests/test_architecture.py), so the fit and the flight review read recordings with the same rules
the link's both ends use on the wire.

- `messages`: `Telemetry`, `VehicleInfo`, `Ack`, `Reject`, `Command`, their builders and parsers,
  `MessageError`, `Keys`; ``eagle.telemetry/1``'s one table of fields (`Telemetry`'s fields, as
  `TELEMETRY_FIELDS`) and what is derived from it (`TelemetryCodec`): the one encoder
  (`telemetry_message`) and decoders (`parse_telemetry` for one payload, `telemetry_fields` for
  readers of recordings).
- `schemas`: the JSON Schemas an MCAP recording carries for its channels (Foxglove, PlotJuggler).
- `recording`: ``eagle.telemetry/1`` read back from an MCAP file (`read_telemetry`, under bounds:
  the one reader of the fit and the review). Imported by its users, not here: it loads the
  ``mcap`` reader, which the link's vehicles and tuners never need.
"""

from .messages import *  # noqa: F403 - the package is its modules' union
from .messages import __all__ as _messages_all
from .schemas import GAINS_SCHEMA, TELEMETRY_SCHEMA

__all__ = [*_messages_all, "TELEMETRY_SCHEMA", "GAINS_SCHEMA"]
