"""Fast sampled-data nonlinear simulator of the EAGLE attitude loop (docs/simulator.md).

Imports only the core and numba (never viser or zenoh). Public API:

- `LoopStepper`, `Sample`: one control sample at a time (live view, simulated vehicle).
- `simulate(params, controller, scenario=None, options=None) -> SimResult`; `Scenario` (with
  `Setpoint`, `Kick`), `SimOptions`, `Metrics` / `AxisMetrics`, `METRIC_FIELDS`, `METRIC_UNITS`.
- `simulate_attitudes(params_list, controller, scenario=None, options=None) -> (q (k, N, 4), diverged)`:
  the attitude of one controller on several plants (robustness bands).
- `simulate_batch(params_list, controller, scenario=None, options=None, *, mode="fixed"|"redesign")
  -> BatchResult`, `sample_params(base, ranges, n, *, seed=0)`.
- `warm_up()` / `warm_up_async()`: compile or load the kernels off the request path.
- `SimError(ValueError)`: bad input, with .field, .value, .expected.
"""

from .batch import BatchResult, sample_params, simulate_batch
from .metrics import METRIC_FIELDS, METRIC_UNITS, AxisMetrics, Metrics
from .options import SimOptions
from .plant import SimError
from .result import SimResult
from .runner import simulate, simulate_attitudes
from .scenario import AXES, Kick, Scenario, Setpoint
from .stepper import LoopStepper, Sample
from .warm import warm_up, warm_up_async

__all__ = [
    "simulate",
    "simulate_attitudes",
    "SimResult",
    "SimOptions",
    "Scenario",
    "Setpoint",
    "Kick",
    "AXES",
    "Metrics",
    "AxisMetrics",
    "METRIC_FIELDS",
    "METRIC_UNITS",
    "simulate_batch",
    "sample_params",
    "BatchResult",
    "LoopStepper",
    "Sample",
    "warm_up",
    "warm_up_async",
    "SimError",
]
