"""`autotune`: search the LQR weights for a specification; the result, its report and its preset.

One run: build the `Evaluator` (nominal design, robust plant batch), map the optimiser's points
through the `WeightSpace` (log10 weights) to per-axis weights, solve all Riccati equations of a
population at once, simulate the population's step responses in batch, score them with `cost`,
and stop when the cost reaches 0 (every limit met with the spec's margin), the time or simulation
budget is spent, or the stop flag is set. The simulations use the simulator's default 4 RK4
substeps, so what the search sees is what is reported (2 substeps agree to a sample and are ~1.5x
faster: ``substeps=2``).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..core.design import Weights
from ..core.presets import Preset
from . import cost as _cost
from .evaluate import Evaluator
from .optimisers import METHODS, Method, minimise
from .space import WeightSpace
from .spec import AXES, METRICS, AutotuneError, Robustness, Spec

__all__ = ["Progress", "AutotuneResult", "autotune", "DEFAULT_METHOD"]

#: Chosen on benchmarks/bench_autotune.py's evidence (docs/autotune.md).
DEFAULT_METHOD: Method = "cmaes"


@dataclass(frozen=True, eq=False)
class Progress:
    """What a progress bar and a live preview need, after an optimiser iteration."""

    iteration: int
    best_cost: float
    best_weights: Weights
    best_K: np.ndarray  #: (3, 9) gain of the best weights on the nominal design
    sims: int  #: closed-loop simulations so far (one step run x plants per candidate)
    elapsed_s: float
    max_time_s: float | None


@dataclass(frozen=True, eq=False)
class AutotuneResult:
    """The best weights found and how they do against the spec (worst case over the plant batch)."""

    preset: Preset  #: the preset the search started from
    spec: Spec
    robust: Robustness | None
    weights: Weights
    K: np.ndarray
    cost: float
    ratios: np.ndarray  #: (3 axes, 4 metrics) value / limit, NaN where unconstrained
    values: np.ndarray  #: (3, 4) worst-case metric values (s, %, s, fraction of u_max)
    met: bool
    binding: tuple[str, ...]
    method: str
    reason: str  #: "target" (met with margin), "time", "evals", "stopped", "finished"
    sims: int
    iterations: int
    elapsed_s: float
    history: tuple  #: (sims, seconds, best cost) at each improvement
    first_met: tuple | None = None  #: (sims, seconds) when a candidate first met every limit (no margin)
    scenario: str = ""  #: the line naming what the metrics were measured on (sim.NamedScenario.describe)

    def to_preset(
        self,
        name: str,
        *,
        group: str | None = None,
        author: str = "eagle-tuner autotune",
        description: str | None = None,
    ) -> Preset:
        """The starting preset with the tuned weights and new metadata (save with PresetStore.save)."""
        p = self.preset
        desc = (
            description
            if description is not None
            else (
                f"auto-tuned from {p.meta.group}/{p.meta.name} ({self.method}, cost {self.cost:.3g}, "
                f"{'met' if self.met else 'NOT met'}; binding: {', '.join(self.binding) or 'none'})"
            )
        )
        meta = dataclasses.replace(
            p.meta, name=name, group=group or p.meta.group, author=author, description=desc, created=""
        )
        # The key paths of core/keypath.py, as the CLI's --set and the page use them.
        tuned = p.with_value("control.Q", self.weights.Q).with_value("control.R", self.weights.R)
        return dataclasses.replace(tuned, meta=meta)

    def rows(self) -> list[dict]:
        """One row per constrained (axis, metric): value, limit, unit, ratio, binding, ok."""
        out = []
        for j, axis in enumerate(AXES):
            lim = self.spec.axes[j].limits()
            for i, name in enumerate(METRICS):
                if lim[name] is None:
                    continue
                key = f"{axis}.{name}"
                out.append(
                    {
                        "axis": axis,
                        "metric": name,
                        "unit": METRICS[name][0],
                        "value": float(self.values[j, i]),
                        "limit": lim[name],
                        "ratio": float(self.ratios[j, i]),
                        "binding": key in self.binding,
                        "ok": bool(self.ratios[j, i] <= 1.0),
                    }
                )
        return out

    def table(self) -> str:
        """The result as a text table with units."""
        lines = [f"scenario {self.scenario}"] if self.scenario else []
        lines.append(f"{'axis':6} {'metric':10} {'value':>9} {'limit':>9} {'unit':8} {'ratio':>6}  status")
        for r in self.rows():
            status = ("ok" if r["ok"] else "VIOLATED") + (", binds" if r["binding"] else "")
            lines.append(
                f"{r['axis']:6} {r['metric']:10} {r['value']:9.4g} {r['limit']:9.4g} {r['unit']:8} "
                f"{r['ratio']:6.3f}  {status}"
            )
        Q, R = self.weights.Q, self.weights.R
        lines.append("Q = diag(" + ", ".join(f"{v:.6g}" for v in Q) + ")")
        lines.append("R = diag(" + ", ".join(f"{v:.6g}" for v in R) + ")")
        lines.append(
            f"cost {self.cost:.4g}; spec {'MET' if self.met else 'NOT met'}"
            f"{f' (worst of {self.robust.samples} plants)' if self.robust else ''}; "
            f"{self.method}, {self.sims} simulations, {self.iterations} iterations, "
            f"{self.elapsed_s:.2f} s, stopped: {self.reason}"
        )
        return "\n".join(lines)

    def as_dict(self) -> dict:
        return {
            "preset": f"{self.preset.meta.group}/{self.preset.meta.name}",
            "spec": self.spec.as_dict(),
            "robust": None
            if self.robust is None
            else {
                "samples": self.robust.samples,
                "ranges": {k: list(v) for k, v in self.robust.ranges.items()},
            },
            "Q": [float(v) for v in self.weights.Q],
            "R": [float(v) for v in self.weights.R],
            "K": np.asarray(self.K).tolist(),
            "cost": self.cost,
            "met": self.met,
            "binding": list(self.binding),
            "rows": self.rows(),
            "method": self.method,
            "reason": self.reason,
            "sims": self.sims,
            "iterations": self.iterations,
            "elapsed_s": self.elapsed_s,
            "scenario": self.scenario,
        }


def _check_budget(name, value, lo, kind):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, kind) or not value > lo:
        raise AutotuneError(name, value, f"a number > {lo} or None")
    return value


def autotune(
    preset: Preset,
    spec: Spec,
    *,
    robust: Robustness | None = None,
    method: Method = DEFAULT_METHOD,
    seed: int = 0,
    max_time: float | None = 10.0,
    max_sims: int | None = None,
    tie_roll_pitch: bool = True,
    popsize: int | None = None,
    sigma0: float = 1.0,
    substeps: int = 4,
    progress: Callable[[Progress], None] | None = None,
    stop: threading.Event | None = None,
    x0: np.ndarray | None = None,
    delay: bool = False,
) -> AutotuneResult:
    """Search log10 weights (space.py) from the preset's weights until `spec` is met (module doc).

    progress(Progress) runs on this thread about 10 times a second; setting `stop` ends the search
    at the next evaluation with the best found so far. delay: simulate a one-sample computation
    delay. Raises AutotuneError on bad options.
    """
    if not isinstance(preset, Preset):
        raise AutotuneError("preset", type(preset).__name__, "a core.presets.Preset")
    if not isinstance(spec, Spec):
        raise AutotuneError("spec", type(spec).__name__, "an autotune.Spec")
    if method not in METHODS:
        raise AutotuneError("method", method, f"one of {METHODS}")
    if robust is not None and not isinstance(robust, Robustness):
        raise AutotuneError("robust", robust, "an autotune.Robustness or None")
    max_time = _check_budget("max_time", max_time, 0, (int, float))
    max_sims = _check_budget("max_sims", max_sims, 0, int)
    if max_time is None and max_sims is None:
        raise AutotuneError("max_time", None, "a time or simulation budget (max_time or max_sims)")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise AutotuneError("seed", seed, "an integer >= 0")
    t0 = time.perf_counter()
    ev = Evaluator(preset, spec, robust=robust, seed=seed, substeps=substeps, delay=delay)
    space = WeightSpace(preset.control.weights, tie_roll_pitch=bool(tie_roll_pitch))
    sims_per_point = len(ev.plants)

    first_met: list = []
    best_met: list = [np.inf, None]  # the lowest-cost candidate that met every limit (no margin)
    counted = [0]

    def f(X: np.ndarray) -> np.ndarray:
        K, ok = ev.gains(space.axis_weights(X))
        r, _ = _cost.ratios(ev.evaluate(K), spec, ev.u_max)
        c = _cost.cost(r, spec.margin)
        counted[0] += X.shape[0]
        met = ok & np.all(np.nan_to_num(r, nan=0.0) <= 1.0, axis=(1, 2))
        if met.any():
            if not first_met:
                first_met.append((counted[0] * sims_per_point, time.perf_counter() - t0))
            i = int(np.argmin(np.where(met, c, np.inf)))
            if c[i] < best_met[0]:
                best_met[:] = [float(c[i]), np.array(X[i])]
        return np.where(ok, c, np.inf)

    def on_iter(it, x, fbest, evals):
        if progress is None:
            return
        K, _ = ev.gains(space.axis_weights(x))
        progress(
            Progress(
                iteration=it,
                best_cost=fbest,
                best_weights=space.weights(x),
                best_K=K[0],
                sims=evals * sims_per_point,
                elapsed_s=time.perf_counter() - t0,
                max_time_s=max_time,
            )
        )

    start = space.x0() if x0 is None else np.asarray(x0, dtype=float)
    if start.shape != (space.dim,):
        raise AutotuneError("x0", start.tolist(), f"{space.dim} log10 weights {space.names}")
    remaining = None if max_time is None else max(1e-3, max_time - (time.perf_counter() - t0))
    res = minimise(
        f,
        start,
        space.bounds,
        method=method,
        sigma0=sigma0,
        popsize=popsize,
        seed=seed,
        max_time=remaining,
        max_evals=None if max_sims is None else max(1, max_sims // sims_per_point),
        target=0.0,
        stop=stop,
        on_iter=on_iter,
    )
    # The best point's report (the optimiser keeps only its cost): one more evaluation. The summed
    # cost can rank a point with one slight violation above one that meets every limit inside the
    # margin band; a candidate that met the spec is preferred.
    sims_before = ev.sims
    # Nothing evaluated (the stop flag was already set): the report is the starting point's.
    x_best = start if res.x is None else res.x
    K, _ = ev.gains(space.axis_weights(x_best))
    r, v = _cost.ratios(ev.evaluate(K), spec, ev.u_max)
    if not np.all(np.nan_to_num(r[0], nan=0.0) <= 1.0) and best_met[1] is not None:
        x_best = best_met[1]
        K, _ = ev.gains(space.axis_weights(x_best))
        r, v = _cost.ratios(ev.evaluate(K), spec, ev.u_max)
    c = float(_cost.cost(r, spec.margin)[0])
    return AutotuneResult(
        preset=preset,
        spec=spec,
        robust=robust,
        weights=space.weights(x_best),
        K=K[0],
        cost=c,
        ratios=r[0],
        values=v[0],
        met=bool(np.all(np.nan_to_num(r[0], nan=0.0) <= 1.0)),
        binding=tuple(_cost.binding(r[0], spec.margin)),
        method=method,
        reason=res.reason,
        sims=res.evals * sims_per_point + (ev.sims - sims_before),
        iterations=res.iterations,
        elapsed_s=time.perf_counter() - t0,
        history=tuple((e * sims_per_point, s, b) for e, s, b in res.history),
        first_met=first_met[0] if first_met else None,
        scenario=ev.describe(),
    )
