"""Auto-tune: search the LQR weights for a step-response specification (docs/autotune.md).

Imports the core and the simulator only. Public API:

- `Spec`, `AxisSpec`, `Robustness`, `load_spec(path)`, `spec_from_dict(d)`; `AutotuneError(ValueError)`.
- `autotune(preset, spec, *, robust, method, seed, max_time, max_sims, progress, stop) -> AutotuneResult`
  (`.weights`, `.K`, `.cost`, `.met`, `.binding`, `.table()`, `.as_dict()`, `.to_preset(name, group=)`),
  `Progress` (what the callback receives), `DEFAULT_METHOD`.
- `Evaluator` (batched gains and step responses), `WeightSpace`, `minimise` and `METHODS`.
"""

from .evaluate import Evaluator
from .optimisers import METHODS, minimise
from .search import DEFAULT_METHOD, AutotuneResult, Progress, autotune
from .space import WeightSpace
from .spec import AutotuneError, AxisSpec, Robustness, Spec, load_spec, spec_from_dict

__all__ = [
    "autotune",
    "AutotuneResult",
    "Progress",
    "DEFAULT_METHOD",
    "Spec",
    "AxisSpec",
    "Robustness",
    "load_spec",
    "spec_from_dict",
    "AutotuneError",
    "Evaluator",
    "WeightSpace",
    "minimise",
    "METHODS",
]
