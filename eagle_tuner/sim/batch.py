"""Batches: one scenario over many parameter sets at once (robustness of a controller to the plant).

Two uses (`mode`):
- ``"fixed"`` (the main one): the same gains on every plant: how one controller copes with
  plant uncertainty (inertia, tau, battery voltage, C_T within their ranges);
- ``"redesign"``: each parameter set gets its own core.design.design with the same weights: how
  the tuned behaviour itself varies with the plant.

The sets run in parallel in `kernel.run_batch` (numba prange over the cores); only the metrics of
each run are kept (3 axes x 7 metrics), so 1000 runs of 5 s need no trajectory memory. Noise and
kicks are shared by all sets (common random numbers), so the spread reflects the plants.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..core.design import ControlSpec, Design, DesignError, ObserverSpec, design
from ..core.gainset import Controller
from ..core.params import ParameterError, Parameters
from ..core.quaternion import to_rpy
from .columns import N_METRICS
from .metrics import METRIC_FIELDS, Metrics, from_array
from .options import SimOptions
from .plant import (
    CTRL_SIZE,
    PLANT_SIZE,
    SimError,
    observer_code,
    pack_controller,
    pack_plant,
    saturation_code,
)
from .runner import as_controller, initial_states, noise_block, zero_noise
from .scenario import AXES, Scenario, sample_scenario

__all__ = ["simulate_batch", "sample_params", "BatchResult"]

# numba's default "workqueue" threading layer aborts the process if two threads launch parallel
# kernels at once (the app's callbacks run on a thread pool): one batch at a time.
_batch_lock = threading.Lock()

# Worst case per metric: the largest value (|sse_deg| by magnitude); an undefined rise or settling
# time (never reached / never settled) is worse than any number.
_WORST_ABS = {"sse_deg"}


@dataclass(frozen=True, eq=False)
class BatchResult:
    """metrics (P, 3, 7) in the order METRIC_FIELDS per axis (roll, pitch, yaw), NaN = not defined;
    verdict per set ("stable", "diverged", or "design_failed" in redesign mode with the reason in
    errors); diverged_at_s (P,) NaN when stable; angles_deg and u only with keep="angles"."""

    params: tuple
    metrics: np.ndarray
    verdict: tuple
    diverged_at_s: np.ndarray
    errors: tuple
    mode: str
    t: np.ndarray | None = None  #: (N,) s, the control grid
    angles_deg: np.ndarray | None = None  #: (P, N, 3) roll/pitch/yaw with keep="angles", else None
    u: np.ndarray | None = None  #: (P, N, 3) with keep="angles", else None

    def __len__(self) -> int:
        return len(self.params)

    def metric(self, name: str, axis: str) -> np.ndarray:
        """One metric of one axis over all runs.

        Parameters
        ----------
        name : str
            A field of METRIC_FIELDS (rise_s in s, overshoot_pct in %, ... as METRIC_UNITS says).
        axis : {"roll", "pitch", "yaw"}
            The axis.

        Returns
        -------
        ndarray (P,)
            The metric per run, NaN where undefined or the design failed.

        Raises
        ------
        SimError
            On an unknown field or axis.
        """
        if name not in METRIC_FIELDS or axis not in AXES:
            raise SimError("metric", f"{name}/{axis}", f"a field of {METRIC_FIELDS} and an axis of {AXES}")
        return self.metrics[:, AXES.index(axis), METRIC_FIELDS.index(name)]

    def run_metrics(self, i: int) -> Metrics:
        """The metrics of run `i` as a Metrics object.

        Parameters
        ----------
        i : int
            Index into the parameter sets.

        Returns
        -------
        Metrics
            Per axis, None where undefined.
        """
        return from_array(self.metrics[i])

    def spread(self) -> dict:
        """{axis: {field: {"min", "median", "max", "undefined"}}} over the runs that ran.

        Returns
        -------
        dict
            Per axis and metric the min, median and max (units of METRIC_UNITS; None if no run had a
            value) and the count of runs where it was undefined.
        """
        ok = np.array([v != "design_failed" for v in self.verdict])
        out: dict[str, dict[str, dict]] = {}
        for a, axis in enumerate(AXES):
            out[axis] = {}
            for f, name in enumerate(METRIC_FIELDS):
                v = self.metrics[ok, a, f]
                fin = v[np.isfinite(v)]
                out[axis][name] = {
                    "min": float(fin.min()) if fin.size else None,
                    "median": float(np.median(fin)) if fin.size else None,
                    "max": float(fin.max()) if fin.size else None,
                    "undefined": int(v.size - fin.size),
                }
        return out

    def worst(self) -> dict:
        """{axis: {field: {"value", "index"}}}: the worst run per metric (module constants).

        Returns
        -------
        dict
            Per axis and metric the worst value (units of METRIC_UNITS; None if undefined there) and
            the index of its run (None if every design failed).
        """
        ok = np.array([v != "design_failed" for v in self.verdict])
        out: dict[str, dict[str, dict]] = {}
        for a, axis in enumerate(AXES):
            out[axis] = {}
            for f, name in enumerate(METRIC_FIELDS):
                v = self.metrics[:, a, f].copy()
                score = np.abs(v) if name in _WORST_ABS else v.copy()
                score[np.isnan(score)] = np.inf
                score[~ok] = -np.inf
                if not ok.any():
                    out[axis][name] = {"value": None, "index": None}
                    continue
                i = int(np.argmax(score))
                out[axis][name] = {"value": None if math.isnan(v[i]) else float(v[i]), "index": i}
        return out

    @property
    def n_diverged(self) -> int:
        """Number of runs that diverged."""
        return sum(v == "diverged" for v in self.verdict)


def sample_params(
    base: Parameters,
    ranges: Mapping[str, tuple[float, float]],
    n: int,
    *,
    seed: int = 0,
    include_nominal: bool = True,
    method: Literal["uniform", "latin"] = "uniform",
) -> list[Parameters]:
    """n parameter sets with each key of `ranges` ("airframe.Ixx": (lo, hi)) drawn from its range.

    Parameters
    ----------
    base : Parameters
        The nominal plant; every drawn set is `base` with the keys of `ranges` replaced.
    ranges : mapping of str to (float, float)
        "section.field" -> (lo, hi) in the field's own unit (kg m^2, s, V, ...).
    n : int
        Number of sets returned, the nominal one included when `include_nominal`.
    seed : int
        Seed of ``numpy.random.default_rng``; the same seed gives the same sets.
    include_nominal : bool
        The first set is `base` itself.
    method : {"uniform", "latin"}
        "uniform": independent uniform draws (n rows are drawn; with include_nominal the first is
        replaced by `base`). "latin": a Latin hypercube over the drawn sets (one draw in each of
        m equal strata per key, m = the number of drawn sets), so a few samples cover each range;
        auto-tune's robust plants use it.

    Returns
    -------
    list of Parameters
        n sets. ParameterError (field, value, expected) if a key or a range is invalid; SimError
        if a range is empty or reversed.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= 1_000_000:
        raise SimError("n", n, "an integer in [1, 1000000]")
    rng = np.random.default_rng(seed)
    keys = list(ranges)
    lows, highs = [], []
    for key in keys:
        lo, hi = ranges[key]
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise SimError(f"ranges[{key!r}]", (lo, hi), "finite (lo, hi) with lo <= hi")
        base.replace(key, float(lo))  # validates the key and the bounds now, before drawing
        base.replace(key, float(hi))
        lows.append(lo)
        highs.append(hi)
    if method == "latin":
        m = n - 1 if include_nominal else n
        draws = np.zeros((n, len(keys)))
        for j, (lo, hi) in enumerate(zip(lows, highs)):
            strata = (rng.permutation(m) + rng.random(m)) / m if m else np.zeros(0)
            draws[n - m :, j] = lo + (hi - lo) * strata
    elif method == "uniform":
        draws = (
            rng.uniform(np.array(lows), np.array(highs), size=(n, len(keys))) if keys else np.zeros((n, 0))
        )
    else:
        raise SimError("method", method, '"uniform" or "latin"')
    out = []
    for i in range(n):
        if include_nominal and i == 0:
            out.append(base)
            continue
        p = base
        for key, v in zip(keys, draws[i]):
            p = p.replace(key, float(v))
        out.append(p)
    return out


def simulate_batch(
    params_list: Sequence[Parameters],
    controller: Controller | Design | list[Controller] | tuple[Controller, ...],
    scenario: Scenario | None = None,
    options: SimOptions | None = None,
    *,
    mode: Literal["fixed", "redesign"] = "fixed",
    control: ControlSpec | None = None,
    observer: ObserverSpec | None = None,
    keep: Literal["metrics", "angles"] = "metrics",
) -> BatchResult:
    """The same scenario for every parameter set (module doc).

    Parameters
    ----------
    params_list : sequence of Parameters
        The P plants (SI units), at least one.
    controller : Controller, Design or sequence of Controller
        Fixed mode: the gains every plant gets (a Design or Controller), or one Controller per set
        (all of one fs and observer form). Redesign mode: a Design whose ControlSpec/ObserverSpec
        are reused unless `control` / `observer` are given.
    scenario : Scenario, optional
        Setpoints, kicks and duration (s); Scenario() if None.
    options : SimOptions, optional
        Noise (common random numbers: every set gets the same draws), observer, saturation, delay;
        SimOptions() if None.
    mode : {"fixed", "redesign"}
        "redesign": each plant gets its own design (a failed design is reported, not raised).
    control : ControlSpec, optional
        Redesign mode: the LQR weights, fs (Hz) and u_max to design with.
    observer : ObserverSpec, optional
        Redesign mode: the Kalman variances and form.
    keep : {"metrics", "angles"}
        "angles" also returns every set's roll/pitch/yaw (deg) and u, (P, N, 3) each, NaN after a
        divergence (for envelopes in a plot; 8 bytes x 6 x N per set).

    Returns
    -------
    BatchResult
        Per set the step metrics (P, 3, 7) (units of METRIC_UNITS), the verdict ("stable",
        "diverged", "design_failed"), the divergence time (s) and the design errors.

    Raises
    ------
    SimError
        (field, value, expected) on a bad argument, or if every design failed.
    """
    if keep not in ("metrics", "angles"):
        raise SimError("keep", keep, "'metrics' or 'angles'")
    scenario = Scenario() if scenario is None else scenario
    options = SimOptions() if options is None else options
    if mode not in ("fixed", "redesign"):
        raise SimError("mode", mode, "'fixed' or 'redesign'")
    params_list = tuple(params_list)
    P = len(params_list)
    if P == 0:
        raise SimError("params_list", [], "at least one Parameters")
    errors: list[str] = [""] * P
    ok = np.ones(P, dtype=bool)
    pcs = np.empty((P, PLANT_SIZE))
    ctrls = np.empty((P, CTRL_SIZE))
    for i, p in enumerate(params_list):
        pcs[i] = pack_plant(p)
    c0: Controller | None  # the first controller: its fs and observer form hold for the whole batch
    if mode == "fixed":
        if isinstance(controller, (list, tuple)):
            if len(controller) != P:
                raise SimError("controller", f"{len(controller)} controllers", f"one per parameter set ({P})")
            pairs = [as_controller(c) for c in controller]
        else:
            pairs = [as_controller(controller)] * P
        c0, spec = pairs[0]
        # one controller for many plants (the usual case): packed and checked once, not per set
        # (1000 packs were 0.09 s of serial Python beside a 0.25 s CPU batch)
        packed: dict[int, np.ndarray] = {}
        for i, (c, _) in enumerate(pairs):
            v = packed.get(id(c))
            if v is None:
                v = packed[id(c)] = pack_controller(c)
            ctrls[i] = v
            if abs(c.fs - c0.fs) > 1e-9 * c0.fs or c.observer != c0.observer:
                raise SimError(
                    f"controller[{i}]",
                    (c.fs, c.observer),
                    f"the same fs and observer form as the first ({c0.fs}, {c0.observer})",
                )
    else:
        if control is None or observer is None:
            if not isinstance(controller, Design):
                raise SimError(
                    "controller",
                    type(controller).__name__,
                    "a Design (or control= and observer=) in redesign mode",
                )
            control = controller.control if control is None else control
            observer = controller.observer_spec if observer is None else observer
        spec = observer
        c0 = None
        for i, p in enumerate(params_list):
            try:
                c = design(p, control, observer).controller()
            except (DesignError, ParameterError) as e:
                errors[i] = str(e)
                ok[i] = False
                ctrls[i] = 0.0
                continue
            ctrls[i] = pack_controller(c)
            c0 = c0 or c
        if c0 is None:
            c0 = as_controller(controller)[0] if isinstance(controller, Design) else None
        if c0 is None:
            raise SimError("params_list", "every design failed", "at least one designable parameter set")
    fs = float(c0.fs)
    Ts = 1.0 / fs
    t, qref, torque = sample_scenario(scenario, fs)
    n = t.size
    noise = noise_block(options, spec, n)
    ref_deg = np.ascontiguousarray(np.degrees(to_rpy(qref)).T)
    x0, xh0 = initial_states(scenario, options)
    metrics = np.full((P, 3, N_METRICS), np.nan)
    rows = np.zeros(P, dtype=np.int64)
    diverged = np.zeros(P, dtype=np.bool_)
    idx = np.flatnonzero(ok)
    sub_m = np.empty((idx.size, 3, N_METRICS))
    sub_r = np.zeros(idx.size, dtype=np.int64)
    sub_d = np.zeros(idx.size, dtype=np.bool_)
    keep_all = keep == "angles"
    Yall = np.full((idx.size, 3, n) if keep_all else (1, 3, 1), np.nan)
    Uall = np.full((idx.size, 3, n) if keep_all else (1, 3, 1), np.nan)

    def launch(
        noise: np.ndarray,
        keep_all: bool,
        Yall: np.ndarray,
        Uall: np.ndarray,
        sub_m: np.ndarray,
        sub_r: np.ndarray,
        sub_d: np.ndarray,
    ) -> None:
        import numba  # lazy: numba + its first kernel load, ~1.2 s CPU, paid where a batch is flown

        from . import kernel  # lazy: as numba above

        with _batch_lock:
            # Chunks of 16 sets handed out on demand rather than one static half per core: when another
            # process holds a core (4 engineers share 2 here) the free thread takes over more of the work.
            old_chunk = numba.set_parallel_chunksize(16)
            try:
                kernel.run_batch(
                    x0,
                    xh0,
                    np.ascontiguousarray(ctrls[idx]),
                    np.ascontiguousarray(pcs[idx]),
                    observer_code(options.observer, c0.observer),
                    saturation_code(options.saturation),
                    bool(options.delay),
                    options.substeps,
                    Ts,
                    float(options.omega_limit),
                    qref,
                    ref_deg,
                    noise,
                    torque,
                    sub_m,
                    sub_r,
                    sub_d,
                    keep_all,
                    Yall,
                    Uall,
                )
            finally:
                numba.set_parallel_chunksize(old_chunk)

    launch(noise, keep_all, Yall, Uall, sub_m, sub_r, sub_d)
    if options.metrics_on == "twin" and np.any(noise):
        # The metrics of the noise-free twins, as `simulate` takes them (sim/metrics.py).
        one = np.full((1, 3, 1), np.nan)
        launch(zero_noise(n), False, one, one, sub_m, np.zeros_like(sub_r), np.zeros_like(sub_d))
    metrics[idx], rows[idx], diverged[idx] = sub_m, sub_r, sub_d
    verdict = tuple(
        "design_failed" if not ok[i] else ("diverged" if diverged[i] else "stable") for i in range(P)
    )
    div_at = np.where(diverged, rows * Ts, np.nan)
    angles = u = None
    if keep_all:
        angles = np.full((P, n, 3), np.nan)
        u = np.full((P, n, 3), np.nan)
        for j, i in enumerate(idx.tolist()):
            ran = int(sub_r[j])  # samples this set flew before it ended or diverged
            angles[i, :ran] = Yall[j, :, :ran].T
            u[i, :ran] = Uall[j, :, :ran].T
    return BatchResult(
        params=params_list,
        metrics=metrics,
        verdict=verdict,
        diverged_at_s=div_at,
        errors=tuple(errors),
        mode=mode,
        t=t,
        angles_deg=angles,
        u=u,
    )
