"""Fast sampled-data nonlinear simulator of the EAGLE attitude loop (docs/simulator.md).

Imports only the core and numba (never viser or zenoh). Public API:

- `LoopStepper`, `Sample`: one control sample at a time (live view, simulated vehicle).
- `simulate(params, controller, scenario=None, options=None) -> SimResult`; `Scenario` (with
  `Setpoint`, `Kick`), `SimOptions`, `Metrics` / `AxisMetrics`, `METRIC_FIELDS`, `METRIC_UNITS`.
- `simulate_attitudes(params_list, controller, scenario=None, options=None) -> (q (k, N, 4), diverged)`:
  the attitude of one controller on several plants (robustness bands).
- `simulate_batch(params_list, controller, scenario=None, options=None, *, mode="fixed"|"redesign")
  -> BatchResult`, `sample_params(base, ranges, n, *, seed=0)`.
- `judge(result) -> Verdict`: the nonlinear verdict (fine / slow / saturation-limited /
  oscillating / diverged, with the time); `AxisSaturation` (brief saturation vs tracking lost).
- `NamedScenario`, `tune_step()`, `axis_step()`, `replay()`, `vehicle_options()`: what a metrics
  table was measured on, with `describe()`; `run()` flies and judges it, `stepper()` flies its
  options sample by sample. Every tool takes its limits and observer from these (the vehicle's:
  u_max then the motors, the observer in the loop; sim/named.py).
- `FixedRateClock` (sim.clock): the fixed-rate loop of the live view and the simulated vehicles.
- `warm_up()` / `warm_up_async()`: compile or load the kernels off the request path.
- `SimError(ValueError)`: bad input, with .field, .value, .expected.
"""

from .batch import BatchResult, sample_params, simulate_batch
from .clock import ClockStats, FixedRateClock
from .metrics import METRIC_FIELDS, METRIC_UNITS, AxisMetrics, AxisSaturation, Metrics
from .named import (
    TUNE_DURATION_S,
    TUNE_STEP_DEG,
    NamedScenario,
    Outcome,
    axis_step,
    replay,
    tune_step,
    vehicle_options,
)
from .options import SUBSTEPS, SimOptions
from .plant import SimError
from .result import SimResult
from .runner import simulate, simulate_attitudes
from .scenario import AXES, Kick, Scenario, Setpoint
from .stepper import LoopStepper, Sample
from .verdict import VERDICTS, Verdict, judge
from .warm import warm_up, warm_up_async

__all__ = [
    "simulate",
    "simulate_attitudes",
    "SimResult",
    "SimOptions",
    "SUBSTEPS",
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
    "AxisSaturation",
    "judge",
    "Verdict",
    "VERDICTS",
    "NamedScenario",
    "Outcome",
    "tune_step",
    "axis_step",
    "replay",
    "vehicle_options",
    "TUNE_STEP_DEG",
    "TUNE_DURATION_S",
    "FixedRateClock",
    "ClockStats",
]
