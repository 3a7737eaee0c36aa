"""`autotune`: search the LQR weights for a specification; the result, its report and its preset.

One run: build the `Evaluator` (nominal design, robust plant batch, the spec's cases), map the
optimiser's points through the `WeightSpace` (log10 weights) to per-axis weights, solve all
Riccati equations of a population at once, simulate the population's step responses in batch
(every case, every plant), score them with `cost`, and stop when the cost reaches 0 (every limit
met with the spec's margin), the time or simulation budget is spent, the stop flag is set, or the
search stagnates (`STALL_EVALS`, optimisers.minimise: no 1 % improvement for as long as the
search before it took, at least STALL_EVALS candidates), which a spec that cannot be met ends in.

The report's point is then flown once more through each case's `NamedScenario.run` (simulate and
judge, as the Tune page, `eagle-tuner simulate` and the Vehicle tab do): *met* needs every limit
in every case and a "fine" nonlinear verdict in each (what the push dialog asks about). When it
is not met, `diagnosis` says which requirement binds, the best value reached for it with the
rest of the spec held, and why (diagnose.py). The simulations use the simulator's default 4 RK4
substeps, so what the search sees is what is reported (2 substeps agree to a sample and are
~1.5x faster: ``substeps=2``).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.design import Weights
from ..core.presets import Preset
from ..sim import SUBSTEPS
from . import cost as _cost
from .diagnose import Reach, explain
from .evaluate import Evaluator
from .optimisers import METHODS, Method, minimise
from .space import WeightSpace
from .spec import AXES, METRICS, AutotuneError, Robustness, Spec

__all__ = ["Progress", "AutotuneResult", "autotune", "DEFAULT_METHOD", "STALL_EVALS"]

#: Chosen on benchmarks/bench_autotune.py's evidence (docs/autotune.md).
DEFAULT_METHOD: Method = "cmaes"
#: The shortest plateau (candidates) after which a search that has not reached its target stops
#: as stagnated (module doc); the plateau is also at least as long as the search before it.
STALL_EVALS = 400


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
    #: "target" (met with margin), "time", "evals", "stopped", "stagnated", "finished"
    reason: str
    sims: int
    iterations: int
    elapsed_s: float
    history: tuple  #: (sims, seconds, best cost) at each improvement
    first_met: tuple | None = None  #: (sims, seconds) when a candidate first met every limit (no margin)
    scenario: str = ""  #: the line naming what the metrics were measured on (Evaluator.describe)
    cases: tuple[str, ...] = ()  #: the spec's cases, the order of case_values
    case_values: np.ndarray | None = None  #: (C, 3, 4) worst over the plants per case, NaN = not stepped
    #: per case the nonlinear verdict of the nominal plant (sim.judge: "fine", "slow", ...)
    verdicts: tuple[tuple[str, str, str], ...] = ()  #: (case, kind, detail)
    diagnosis: tuple[str, ...] = ()  #: why not met (diagnose.py); empty when met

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
        """One row per constrained (axis, metric): value, limit, unit, ratio, binding, ok, and
        clamped (a peak_u limit of 1 or more, which the vehicle's u_max clamp holds by itself)."""
        out = []
        held = _cost.clamped(self.spec)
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
                        "clamped": bool(held[j, i]),
                    }
                )
        return out

    def per_case(self, axis: int, metric: int) -> dict[str, float]:
        """{case: value} of one requirement in each case that steps the axis (worst over the plants)."""
        if self.case_values is None:
            return {}
        return {
            c: float(self.case_values[k, axis, metric])
            for k, c in enumerate(self.cases)
            if np.isfinite(self.case_values[k, axis, metric])
        }

    def table(self) -> str:
        """The result as a text table with units: the worst value, then each case's."""
        lines = [f"scenario {self.scenario}"] if self.scenario else []
        alone = "alone" if any(c != "together" for c in self.cases) else ""
        both = "together" if "together" in self.cases else ""
        lines.append(
            f"{'axis':6} {'metric':10} {'value':>9} {alone:>9} {both:>9} {'limit':>9} {'unit':8} {'ratio':>6}  status"
        )
        for r in self.rows():
            status = ("ok" if r["ok"] else "VIOLATED") + (", binds" if r["binding"] else "")
            status += " (the u_max clamp)" if r["clamped"] else ""
            cases = self.per_case(AXES.index(r["axis"]), list(METRICS).index(r["metric"]))
            a = next((v for c, v in cases.items() if c != "together"), None)
            t = cases.get("together")
            lines.append(
                f"{r['axis']:6} {r['metric']:10} {r['value']:9.4g} "
                f"{'' if a is None else f'{a:.4g}':>9} {'' if t is None else f'{t:.4g}':>9} "
                f"{r['limit']:9.4g} {r['unit']:8} {r['ratio']:6.3f}  {status}"
            )
        for case, kind, detail in self.verdicts:
            if kind != "fine":
                lines.append(f"nonlinear verdict of {case}: {kind} - {detail}")
        Q, R = self.weights.Q, self.weights.R
        lines.append("Q = diag(" + ", ".join(f"{v:.6g}" for v in Q) + ")")
        lines.append("R = diag(" + ", ".join(f"{v:.6g}" for v in R) + ")")
        lines.append(
            f"cost {self.cost:.4g}; spec {'MET' if self.met else 'NOT met'}"
            f"{f' (worst of {self.robust.samples} plants)' if self.robust else ''}; "
            f"{self.method}, {self.sims} simulations, {self.iterations} iterations, "
            f"{self.elapsed_s:.2f} s, stopped: {self.reason}"
        )
        lines += [f"why: {d}" for d in self.diagnosis]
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
            "cases": list(self.cases),
            "case_values": {
                f"{AXES[j]}.{m}": self.per_case(j, i) for j in range(3) for i, m in enumerate(METRICS)
            },
            "verdicts": [{"case": c, "kind": k, "detail": d} for c, k, d in self.verdicts],
            "diagnosis": list(self.diagnosis),
        }


def _check_budget(
    name: str, value: Any, lo: float, kind: type[int] | type[float] | tuple[type[int], type[float]]
) -> Any:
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
    substeps: int = SUBSTEPS,
    progress: Callable[[Progress], None] | None = None,
    stop: threading.Event | None = None,
    x0: np.ndarray | None = None,
    delay: bool = False,
    stall_evals: int | None = STALL_EVALS,
) -> AutotuneResult:
    """Search log10 weights (space.py) from the preset's weights until `spec` is met (module doc).

    progress(Progress) runs on this thread about 10 times a second; setting `stop` ends the search
    at the next evaluation with the best found so far. delay: simulate a one-sample computation
    delay. stall_evals: the shortest plateau that ends the search as stagnated (None: never).
    Raises AutotuneError on bad options.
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
    sims_per_point = len(ev.plants) * len(ev.cases)  # one run per plant and case per candidate

    first_met: list = []
    best_met: list = [np.inf, None]  # the lowest-cost candidate that met every limit (no margin)
    counted = [0]
    reach = Reach(len(ev.cases))

    def f(X: np.ndarray) -> np.ndarray:
        K, ok = ev.gains(space.axis_weights(X))
        e = ev.evaluate(K)
        rc, _ = _cost.case_ratios(e, spec, ev.u_max)
        reach.update(rc, ok)
        r = np.where(np.isnan(rc), -np.inf, rc).max(axis=1)
        r = np.where(np.isinf(r), np.nan, r)
        shaped, _ = _cost.ratios(e, spec, ev.u_max, demand=True)
        c = _cost.cost(shaped, spec.margin)
        counted[0] += X.shape[0]
        met = ok & np.all(np.nan_to_num(r, nan=0.0) <= 1.0, axis=(1, 2))
        if met.any():
            if not first_met:
                first_met.append((counted[0] * sims_per_point, time.perf_counter() - t0))
            i = int(np.argmin(np.where(met, c, np.inf)))
            if c[i] < best_met[0]:
                best_met[:] = [float(c[i]), np.array(X[i])]
        return np.where(ok, c, np.inf)

    def on_iter(it: int, x: np.ndarray, fbest: float, evals: int) -> None:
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
        stall_evals=stall_evals,
    )
    # The best point's report (the optimiser keeps only its cost): one more evaluation. The summed
    # cost can rank a point with one slight violation above one that meets every limit inside the
    # margin band; a candidate that met the spec is preferred.
    sims_before = ev.sims
    # Nothing evaluated (the stop flag was already set): the report is the starting point's.
    x_best = start if res.x is None else res.x

    def report(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        K, _ = ev.gains(space.axis_weights(x))
        e = ev.evaluate(K)
        rc, vc = _cost.case_ratios(e, spec, ev.u_max)
        r, v = _cost.ratios(e, spec, ev.u_max)
        shaped, _ = _cost.ratios(e, spec, ev.u_max, demand=True)
        return K, rc, vc, r, v, float(_cost.cost(shaped, spec.margin)[0])

    K, rc, vc, r, v, c = report(x_best)
    if not np.all(np.nan_to_num(r[0], nan=0.0) <= 1.0) and best_met[1] is not None:
        x_best = best_met[1]
        K, rc, vc, r, v, c = report(x_best)
    limits_met = bool(np.all(np.nan_to_num(r[0], nan=0.0) <= 1.0))
    # Each case flown as every other tool flies it (NamedScenario.run: simulate + judge), nominal plant.
    outcomes = ev.run_cases(K[0])
    verdicts = tuple((name, o.verdict.kind, o.verdict.detail) for name, o in outcomes.items())
    fine = all(kind == "fine" for _, kind, _ in verdicts)
    met = limits_met and fine
    diagnosis: tuple[str, ...] = ()
    if not limits_met:
        d = ev.design
        diagnosis = explain(
            spec,
            reach,
            ev.case_names,
            rc[0],
            Ad=d.Ad,
            Bd=d.Bd,
            u_max=ev.u_max,
            fs=d.fs,
            u_hover=preset.params.derived.u_hover,
            sims=res.evals * sims_per_point,
        )
    elif not fine:
        diagnosis = tuple(
            f"every limit holds, but the nonlinear verdict of {name} is {kind}: {detail} "
            "(the push dialog asks for a confirmation)"
            for name, kind, detail in verdicts
            if kind != "fine"
        )
    return AutotuneResult(
        preset=preset,
        spec=spec,
        robust=robust,
        weights=space.weights(x_best),
        K=K[0],
        cost=c,
        ratios=r[0],
        values=v[0],
        met=met,
        binding=tuple(_cost.binding(np.where(_cost.clamped(spec), np.nan, r[0]), spec.margin)),
        method=method,
        reason=res.reason,
        sims=res.evals * sims_per_point + (ev.sims - sims_before) + len(outcomes),
        iterations=res.iterations,
        elapsed_s=time.perf_counter() - t0,
        history=tuple((e * sims_per_point, s, b) for e, s, b in res.history),
        first_met=first_met[0] if first_met else None,
        scenario=ev.describe(),
        cases=ev.case_names,
        case_values=vc[0],
        verdicts=verdicts,
        diagnosis=diagnosis,
    )
