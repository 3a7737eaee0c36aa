"""Model fit: motor time constant, Gamma_n, Gamma_u and the implied inertias from telemetry (docs/fit.md).

- `Flight`, `from_arrays(t, u, q, w, n_hat, *, seq=None)`, `load_mcap(path, *, vehicle=None, prefix="eagle")`.
- `fit(flight, params, *, holdout=0.25, window_s=0.05, model="seed"|"free") -> FitResult` with
  `Estimate`s (value, 95 % interval), the held-out `Prediction`, `as_dict()`.
- `report.table(result)`, `report.plot(result, "fit.png")`, `report.proposal(result, preset) -> Proposal`.
- `FitError(ValueError)`: bad data, with .field, .value, .expected.
- `fit.identify.judge(result, halves)`: an interval only where the data bound it and the value is
  physically possible, cross-checked on the log's halves (`Estimate.why` otherwise).
- `fit.predictor`: the rate predictor fitted at its horizon, judged held out (`validate`) and
  across logs (`cross_validate`) against persistence and the rates' mean.
- `fit.numeric`: the first-order filter, bounded minimiser and t / chi-square the fit needs,
  without scipy.
"""

from .data import MIN_SECONDS, FitError, Flight, from_arrays, load_mcap
from .estimate import Estimate, FitResult, Prediction, fit, implied_inertia
from .report import Proposal, figure, image, plot, proposal, table

__all__ = [
    "Flight",
    "from_arrays",
    "load_mcap",
    "MIN_SECONDS",
    "FitError",
    "fit",
    "FitResult",
    "Estimate",
    "Prediction",
    "implied_inertia",
    "Proposal",
    "proposal",
    "table",
    "plot",
    "figure",
    "image",
]
