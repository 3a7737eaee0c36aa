"""SimOptions: the on/off switches of the sampled-data loop (each documented in docs/simulator.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..core.vehicle_loop import VEHICLE_OBSERVER, VEHICLE_SATURATION
from .plant import SATURATION_MODES, SaturationMode, SimError

__all__ = ["SimOptions", "SUBSTEPS"]

#: Integration steps per control sample, the default of every tool that flies the loop (SimOptions,
#: LoopStepper, the named scenarios, auto-tune, the simulated vehicle): the exact solution of the
#: linear part leaves RK4 only the attitude and the gyroscopic term, and one step is within 1e-8 in q
#: of the former four-step RK4 on all ten states (docs/simulator.md, tests/test_sim.py).
SUBSTEPS = 1


def _variances(field: str, value: object, n: int) -> tuple[float, ...] | None:
    if value is None:
        return None
    try:
        a = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise SimError(field, value, f"{n} variances >= 0") from None
    if a.shape != (n,) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise SimError(field, value, f"{n} finite variances >= 0")
    return tuple(float(v) for v in a)


@dataclass(frozen=True)
class SimOptions:
    """How the loop is simulated.

    substeps: integration steps per control sample (ZOH input; the motor and rate dynamics are
    solved exactly, RK4 integrates the attitude and the gyroscopic term; the default `SUBSTEPS`
    stays within 1e-8 in q of the former 4-step RK4, docs/simulator.md); observer: the Kalman observer of the
    controller in the loop (False: full-state feedback on the true state); noise: Gaussian
    measurement noise on y = (q1..q3, w) at sensor_var; process_noise: Gaussian noise added to the
    applied input at process_var; saturation: "both" (the default and the vehicle's: u_max,
    then the motor throttles, core.vehicle_loop), "physical" (motor throttles in [0, 1] only),
    "u_max" (symmetric) or "none"; delay: u[k] acts one sample late (computation delay, unknown to the
    observer); seed: the noise generator's seed; omega_limit: |w| in rad/s beyond which the run is
    "diverged" and stops; observer_init: "true" starts the estimate at the true initial state,
    "zero" at hover. sensor_var (6,) / process_var (3,): None takes them from the Design's
    ObserverSpec when a Design is simulated, else core.design.ObserverSpec()'s defaults.
    metrics_on: "twin" (default) takes a noisy run's metrics on its noise-free twin, which
    `simulate` flies alongside (sim/metrics.py says why); "flight" on the noisy run itself.
    """

    substeps: int = SUBSTEPS
    observer: bool = VEHICLE_OBSERVER
    noise: bool = True
    process_noise: bool = False
    saturation: SaturationMode = VEHICLE_SATURATION
    delay: bool = False
    seed: int = 0
    omega_limit: float = 50.0
    observer_init: Literal["true", "zero"] = "true"
    sensor_var: tuple | None = None
    process_var: tuple | None = None
    metrics_on: Literal["twin", "flight"] = "twin"

    def __post_init__(self) -> None:
        s = self.substeps
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or not 1 <= s <= 1000:
            raise SimError("substeps", s, "an integer in [1, 1000]")
        object.__setattr__(self, "substeps", int(s))
        for name in ("observer", "noise", "process_noise", "delay"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise SimError(name, getattr(self, name), "True or False")
        if self.saturation not in SATURATION_MODES:
            raise SimError("saturation", self.saturation, f"one of {SATURATION_MODES}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise SimError("seed", self.seed, "an integer >= 0")
        w = self.omega_limit
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(w) or w <= 0:
            raise SimError("omega_limit", w, "a positive number of rad/s")
        if self.observer_init not in ("true", "zero"):
            raise SimError("observer_init", self.observer_init, "'true' or 'zero'")
        if self.metrics_on not in ("twin", "flight"):
            raise SimError("metrics_on", self.metrics_on, "'twin' or 'flight'")
        object.__setattr__(self, "sensor_var", _variances("sensor_var", self.sensor_var, 6))
        object.__setattr__(self, "process_var", _variances("process_var", self.process_var, 3))
