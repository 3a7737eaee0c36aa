"""Zenoh link between the tuner and a vehicle (docs/protocol.md): config, both ends, recording.

Public API:
- `LinkConfig`, `LinkConfigError`, `open_session`, `wait_connected`, `free_loopback_endpoint` (config)
- `TunerClient`, `PushResult`, `Unreachable`, `CommandRejected` (tuner)
- `TelemetryStream`, `StreamStats` (stream); the messages themselves are `eagle_tuner.protocol`'s
- `VehicleNode` (vehicle); `Airframe`, `AirframeSample`, `SimulatedAirframe`, `Unsupported`,
  `FlightControllerUnreachable` (airframe); `SerialAirframe` (a flight controller on a serial line);
  `HilVehicle` (hil: the C flight controller, a simulated airframe and the serial bridge)
- `Recorder` (recorder: MCAP)
Imports are lazy so that `import eagle_tuner.link` stays cheap (no zenoh/numba until used).
"""

from __future__ import annotations

import importlib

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
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module 'eagle_tuner.link' has no attribute {name!r}")
    return getattr(importlib.import_module(f".{mod}", __name__), name)
