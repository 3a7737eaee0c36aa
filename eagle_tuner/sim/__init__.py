"""Fast sampled-data nonlinear simulator of the EAGLE attitude loop (docs/simulator.md).

Imports only the core and numba (never viser or zenoh). Public API:

- `LoopStepper`, `Sample`: one control sample at a time (live view, simulated vehicle).
- `simulate(params, controller, scenario, options) -> SimResult`; `Scenario`, `SimOptions`.
- `simulate_batch(params_list, controller | controllers, scenario, options) -> BatchResult`,
  `sample_params(base, ranges, n, seed)`.
- `warm_up()` / `warm_up_async()`: compile or load the kernels off the request path.
- `SimError(ValueError)`: bad input, with .field, .value, .expected.
"""

from .plant import SimError
from .stepper import LoopStepper, Sample
from .warm import warm_up, warm_up_async

__all__ = ["LoopStepper", "Sample", "SimError", "warm_up", "warm_up_async"]
