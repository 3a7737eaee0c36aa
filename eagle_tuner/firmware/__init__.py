"""The EAGLE flight-controller core in C99 and what the companion computer needs to talk to it.

- ``c/``: the C sources (the core: control step, staging and checks, serial link, main loop;
  the host board; a microcontroller skeleton), shipped with the package.
- `config`: ``eagle_config.h`` from a design: the controller's own model, limits, power-up set.
- `build`: write the sources out (``eagle-tuner firmware DIR``) and compile them.
- `wire`: the serial protocol's bytes (COBS frames, CRC-16, messages, the gain-set bytes), in Python.

docs/firmware.md is the manual; no zenoh and no viser here.
"""

from .build import BuildError, compile, host_program, write
from .config import FirmwareConfig, FirmwareError, config_header

__all__ = [
    "BuildError",
    "FirmwareConfig",
    "FirmwareError",
    "compile",
    "config_header",
    "host_program",
    "write",
]
