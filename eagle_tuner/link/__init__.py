"""Zenoh link between the tuner and a vehicle (docs/protocol.md): config, both ends, recording.

Public API:
- `LinkConfig`, `LinkConfigError`, `open_session`, `wait_connected`, `free_loopback_endpoint` (config)
- `TunerClient`, `PushResult`, `Unreachable`, `CommandRejected` (tuner)
- `TelemetryStream`, `StreamStats` (stream); the messages themselves are `eagle_tuner.protocol`'s
- `VehicleNode` (vehicle); `Airframe`, `AirframeSample`, `SimulatedAirframe`, `Unsupported`,
  `FlightControllerUnreachable` (airframe); `SerialAirframe` (a flight controller on a serial line);
  `HilVehicle` (hil: the C flight controller, a simulated airframe and the serial bridge)
- `Recorder` (recorder: MCAP)
Imports are lazy so that `import eagle_tuner.link` stays cheap (no zenoh/numba until used): the CLI
loads this package for `link.registry`, and static exports made `eagle-tuner --help` take 0.8 s
instead of 0.33 s (median of 5, 2026-12-21). mypy reads the same names from the imports under
TYPE_CHECKING below, so `TunerClient` and the rest are typed where they are used.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .airframe import (
        Airframe,
        AirframeSample,
        FlightControllerUnreachable,
        SimulatedAirframe,
        Unsupported,
    )
    from .config import (
        DEFAULT_ENDPOINT,
        LinkConfig,
        LinkConfigError,
        free_loopback_endpoint,
        open_session,
        wait_connected,
    )
    from .hil import HilVehicle
    from .recorder import Recorder
    from .serial_airframe import SerialAirframe
    from .stream import StreamStats, TelemetryStream
    from .tuner import CommandRejected, PushResult, TunerClient, Unreachable
    from .vehicle import VehicleNode

_EXPORTS = {
    "LinkConfig": "config",
    "LinkConfigError": "config",
    "open_session": "config",
    "wait_connected": "config",
    "free_loopback_endpoint": "config",
    "DEFAULT_ENDPOINT": "config",
    "TunerClient": "tuner",
    "PushResult": "tuner",
    "Unreachable": "tuner",
    "CommandRejected": "tuner",
    "TelemetryStream": "stream",
    "StreamStats": "stream",
    "VehicleNode": "vehicle",
    "Airframe": "airframe",
    "AirframeSample": "airframe",
    "SimulatedAirframe": "airframe",
    "Unsupported": "airframe",
    "FlightControllerUnreachable": "airframe",
    "SerialAirframe": "serial_airframe",
    "HilVehicle": "hil",
    "Recorder": "recorder",
}
__all__ = [
    "Airframe",
    "AirframeSample",
    "CommandRejected",
    "DEFAULT_ENDPOINT",
    "FlightControllerUnreachable",
    "HilVehicle",
    "LinkConfig",
    "LinkConfigError",
    "PushResult",
    "Recorder",
    "SerialAirframe",
    "SimulatedAirframe",
    "StreamStats",
    "TelemetryStream",
    "TunerClient",
    "Unreachable",
    "Unsupported",
    "VehicleNode",
    "free_loopback_endpoint",
    "open_session",
    "wait_connected",
]


def __getattr__(name: str) -> object:
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module 'eagle_tuner.link' has no attribute {name!r}")
    return getattr(importlib.import_module(f".{mod}", __name__), name)
