"""The attitude step response estimated from a flight, beside the one the design predicts.

What PX4's flight review and PIDtoolbox show their users: how the attitude answers a unit step of
the pilot's reference, from an ordinary flight, without a step ever having been flown. Per body
axis (roll, pitch, yaw: the ZYX angles of q_ref and q, frame changes undone), over the flight's
airborne part:

1. Both angles on a uniform grid at the records' median spacing (~29 ms in a firmware log: the log
   is decimated 1:7 from the 238 Hz loop, so the response is known at those lags only), linearly
   interpolated between records, their means removed (the constant tracking bias is review.trim's).
2. A regularised deconvolution: the impulse response h (lags 0 .. `length_s`) of the linear model
   y[k] = sum_i h[i] r[k - i] + c + e[k], by least squares with a penalty on h's second difference
   (a smooth response; the weight chosen by 5-fold cross-validation over contiguous blocks of the
   flight, each fold held out once). The step response is s[j] = sum_{i <= j} h[i].
3. Uncertainty: a moving-block bootstrap (blocks of `BLOCK_S`, neighbouring records being
   correlated; 200 resamples) gives the 95 % band of s at every lag and intervals for its rise time
   and overshoot; the first and second half of the flight are estimated apart as a check.

Where the flight cannot support it the estimate is refused with the reason ("cannot, because"):
fewer than `MIN_SPAN_S` of airborne flight, a reference that moves less than `MIN_MOVE_DEG` RMS
(its changes between records), too little of both (`MIN_EXCITATION`: the move squared times the
airborne time), or a band wider than +-`MAX_HALF_WIDTH` of the step. What it needs, measured on
simulated flights decimated like the firmware's (benchmarks/bench_step.py, docs/review.md): about
25 s airborne with the reference moving ~0.36 deg between records (2 deg RMS of stick), 40 s at
~0.27 deg, 80 s at ~0.18 deg; there the band held the true step on 214 of 215 curves held out,
while shorter or stiller flights lost it on 2-7 of 16 (band x1.5; why they are refused). The shared
logs have that on roll and pitch and not on yaw.

What the ~34 Hz log supports: the shape of the response at 29 ms lags (a rise time of 0.1-0.3 s
spans 4-10 lags; a figure finer than one lag is not claimed), its steady gain and overshoot. It
does not support what happens between records (the first 30 ms) or above ~10 Hz. The pilot closes
a loop around the vehicle (the stick answers the attitude): a slow disturbance that the pilot
corrects then looks like part of the response; the split halves and the band say how much that
moves the estimate, not whether it is there.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from ..core import quaternion as quat
from ..core.design import Design
from ..core.gainset import Controller
from ..core.params import Parameters
from ..sim.named import axis_step
from ..sim.native import run_prepared
from ..sim.runner import prepare
from .flight import FlightLog, without_frame_jumps
from .trim import airborne
from .whatif import AXES

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "AxisStep",
    "FlightStep",
    "estimate_step",
    "flight_step",
    "predicted_step",
    "step_metrics",
    "with_prediction",
    "format_step",
    "figure",
    "from_dict",
    "LENGTH_S",
    "MIN_SPAN_S",
    "MIN_MOVE_DEG",
    "MIN_EXCITATION",
    "MAX_HALF_WIDTH",
]

LENGTH_S = 1.5  #: the response estimated: lags 0 .. 1.5 s (the eagle-2018 design settles in ~0.8 s)
BLOCK_S = 2.0  #: bootstrap block (s): longer than the response, so a block keeps its correlations
N_BOOT = 200
MIN_BOOT = 20  #: fewer resamples have no 95th percentile worth the name
MIN_SPAN_S = 20.0  #: at least this much airborne flight (s; with 15 s the band held on 9 of 16 curves)
MIN_MOVE_DEG = 0.15  #: the reference must change by at least this RMS between records (deg)
#: move_deg**2 * span_s at least this (deg^2 s): 0.18 deg over 30-40 s (1.0-1.3) lost the truth on
#: 4 and 2 of 16 simulated curves, 0.36 deg over 20 s (2.6) and 0.27 deg over 30 s (2.2) on 1 of 16
MIN_EXCITATION = 2.0
#: The bootstrap's simultaneous band is widened by this factor (a block bootstrap of ~15 blocks is
#: narrow, and it does not see the penalty's bias). Set on simulated flights (tests/step_flights.py,
#: roll and pitch, seeds 100-115 at 25-35 s and 2-4 deg of stick: x1.5 lost the true step at some
#: lag on 17 of 160 curves, x2 on 5); held out on seeds 200-215 (bench_step.py, docs/review.md).
BAND_SCALE = 2.0
MAX_HALF_WIDTH = 0.25  #: refused when the 95 % band is wider than +-0.25 of the step at any lag
LAMBDAS = tuple(10.0**k for k in np.arange(-3.0, 4.01, 0.5))  #: the penalty weights tried


@dataclass(frozen=True, eq=False)
class AxisStep:
    """One axis's estimated unit-step response (module doc).

    `t` (L,) s lags; `step` (L,) the estimate (1 = the reference's step); `lo`, `hi` (L,) its
    95 % band; `halves` (2, L) the first and second half's estimates (or None where a half is
    too short); `metrics` / `metrics_ci` step_metrics of the estimate and their 95 % intervals
    (None where undefined); `refused` the reason when the flight cannot support it (then the
    arrays may still be there, for a plot, but are not claimed); `span_s`, `records`, `move_deg`
    (RMS change of the reference between records), `dt` (grid spacing, s), `lam` (penalty chosen).
    """

    axis: str
    t: np.ndarray
    step: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    halves: np.ndarray | None
    metrics: dict
    metrics_ci: dict
    refused: str | None
    span_s: float
    records: int
    move_deg: float
    dt: float
    lam: float

    @property
    def half_width(self) -> float:
        """The band's largest half-width over the lags (fraction of the step)."""
        return float(np.max(self.hi - self.lo) / 2.0) if self.t.size else math.inf

    def as_dict(self) -> dict:
        """JSON-ready (review.report.finite makes NaN None)."""
        return {
            "axis": self.axis,
            "refused": self.refused,
            "dt_s": self.dt,
            "span_s": self.span_s,
            "records": self.records,
            "reference_move_deg_rms": self.move_deg,
            "band_half_width": self.half_width,
            "penalty": self.lam,
            "t_s": self.t.tolist(),
            "step": self.step.tolist(),
            "lo": self.lo.tolist(),
            "hi": self.hi.tolist(),
            "halves": None if self.halves is None else self.halves.tolist(),
            "metrics": dict(self.metrics),
            "metrics_ci95": {k: None if v is None else list(v) for k, v in self.metrics_ci.items()},
        }


@dataclass(frozen=True, eq=False)
class FlightStep:
    """The three axes' AxisStep of one flight, and the design's prediction (`predicted`: axis ->
    (t (M,) s, step (M,)) or empty) with `against` per axis: the largest |estimate - prediction|
    over the lags and the share of lags where the prediction lies inside the band."""

    axes: dict[str, AxisStep]
    start_s: float
    end_s: float
    predicted: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    against: dict[str, dict | None] = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {
            "start_s": self.start_s,
            "end_s": self.end_s,
            "axes": {a: s.as_dict() for a, s in self.axes.items()},
            "predicted": {a: {"t_s": t.tolist(), "step": s.tolist()} for a, (t, s) in self.predicted.items()},
            "against_prediction": dict(self.against),
        }


def step_metrics(t: np.ndarray, s: np.ndarray) -> dict:
    """Rise time (s, 10 to 90 % of the final value, linear between lags), overshoot (% of the
    final value) and the final value (mean over the last 20 % of the lags) of a step response.

    Parameters
    ----------
    t : ndarray (L,)
        Lags, s.
    s : ndarray (L,)
        The response to a unit step.

    Returns
    -------
    dict
        ``final``, ``rise_s``, ``overshoot_pct``; None where undefined (no rise to 90 %, a final
        value that is not positive).
    """
    t = np.asarray(t, dtype=float)
    s = np.asarray(s, dtype=float)
    final = float(np.mean(s[-max(1, s.size // 5) :]))
    out: dict = {"final": final, "rise_s": None, "overshoot_pct": None}
    if not final > 0.05:
        return out

    def cross(level: float) -> float | None:
        k = np.nonzero(s >= level * final)[0]
        if k.size == 0:
            return None
        j = int(k[0])
        if j == 0:
            return float(t[0])
        return float(t[j - 1] + (t[j] - t[j - 1]) * (level * final - s[j - 1]) / (s[j] - s[j - 1]))

    a, b = cross(0.1), cross(0.9)
    if a is not None and b is not None:
        out["rise_s"] = b - a
    out["overshoot_pct"] = float(max(0.0, 100.0 * (np.max(s) - final) / final))
    return out


def _grid(t: np.ndarray, dt: float) -> np.ndarray:
    n = int(math.floor((t[-1] - t[0]) / dt)) + 1
    return t[0] + dt * np.arange(n)


def _regressors(r: np.ndarray, L: int) -> np.ndarray:
    """Rows k = L-1 .. N-1: [r[k], r[k-1], ..., r[k-L+1], 1]."""
    N = r.size
    cols = [r[L - 1 - i : N - i] for i in range(L)]
    return np.column_stack(cols + [np.ones(N - L + 1)])


def _penalty(L: int) -> np.ndarray:
    """Second differences of h (smoothness), the intercept free: (L+1) x (L+1)."""
    D = np.zeros((L - 2, L + 1))
    for i in range(L - 2):
        D[i, i : i + 3] = (1.0, -2.0, 1.0)
    return D.T @ D


class _Blocks:
    """Normal equations accumulated per contiguous block of rows, for folds and the bootstrap:
    `G` (B, P, P), `g` (B, P), `yy` (B,); a short tail joins the last block."""

    def __init__(self, X: np.ndarray, y: np.ndarray, rows: int):
        starts = list(range(0, X.shape[0], rows))
        if len(starts) > 1 and X.shape[0] - starts[-1] < rows // 2:
            starts.pop()
        ends = starts[1:] + [X.shape[0]]
        self.G = np.array([X[a:b].T @ X[a:b] for a, b in zip(starts, ends)])
        self.g = np.array([X[a:b].T @ y[a:b] for a, b in zip(starts, ends)])
        self.yy = np.array([float(y[a:b] @ y[a:b]) for a, b in zip(starts, ends)])

    def __len__(self) -> int:
        return int(self.G.shape[0])

    def sums(self, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The normal equations of the blocks taken `counts` (B,) times each."""
        c = np.asarray(counts, dtype=float)
        return np.tensordot(c, self.G, 1), c @ self.g


def _solve(G: np.ndarray, g: np.ndarray, P: np.ndarray, lam: float, scale: float) -> np.ndarray:
    A = G + lam * scale * P
    A[-1, -1] += 1e-9 * scale  # the intercept: defined even where a resample has no variance
    return np.linalg.solve(A, g)


def _choose_lambda(blocks: _Blocks, P: np.ndarray, scale: float) -> float:
    """The penalty with the least held-out squared error over 5 folds of contiguous blocks."""
    nb = len(blocks)
    folds = np.array_split(np.arange(nb), min(5, nb))
    best, best_err = LAMBDAS[len(LAMBDAS) // 2], math.inf
    for lam in LAMBDAS:
        err = 0.0
        for f in folds:
            held = np.zeros(nb)
            held[f] = 1.0
            x = _solve(*blocks.sums(1.0 - held), P, lam, scale)
            Gh, gh = blocks.sums(held)  # held-out error: x' G x - 2 x' g + y'y
            err += float(x @ Gh @ x - 2.0 * x @ gh + blocks.yy[f].sum())
        if err < best_err:
            best, best_err = lam, err
    return best


def _fit(
    r: np.ndarray, y: np.ndarray, L: int, dt: float, *, lam: float | None, boot: int, seed: int
) -> tuple[np.ndarray, np.ndarray, float]:
    """(step (L,), boot steps (B, L), lam): the deconvolution of the module doc on one grid."""
    X = _regressors(r, L)
    yk = y[L - 1 :]
    blocks = _Blocks(X, yk, max(L + 1, int(round(BLOCK_S / dt))))
    P = _penalty(L)
    nb = len(blocks)
    scale = float(np.trace(blocks.G.sum(axis=0)) / (L + 1))  # the penalty in the data's own units
    if lam is None:
        lam = _choose_lambda(blocks, P, scale) if nb >= 2 else 1.0
    h = _solve(*blocks.sums(np.ones(nb)), P, lam, scale)[:L]
    rng = np.random.default_rng(seed)
    steps = np.empty((boot, L))
    for b in range(boot):
        counts = np.bincount(rng.integers(0, nb, nb), minlength=nb)
        steps[b] = np.cumsum(_solve(*blocks.sums(counts), P, lam, scale)[:L])
    return np.cumsum(h), steps, lam


def estimate_step(
    t: npt.ArrayLike,
    r_deg: npt.ArrayLike,
    y_deg: npt.ArrayLike,
    *,
    axis: str = "",
    length_s: float = LENGTH_S,
    dt: float | None = None,
    boot: int = N_BOOT,
    seed: int = 0,
) -> AxisStep:
    """The unit-step response from reference `r_deg` to attitude `y_deg` (module doc).

    Parameters
    ----------
    t : array_like (N,)
        Record times, s, increasing.
    r_deg, y_deg : array_like (N,)
        The reference and the measured angle of one axis, deg.
    axis : str
        Its name (for the result and the reasons).
    length_s : float
        The response's length, s.
    dt : float, optional
        The grid spacing, s; default the records' median spacing.
    boot : int
        Bootstrap resamples, at least `MIN_BOOT` (the band is their 95th percentile).
    seed : int
        The bootstrap's generator seed (the result is reproducible).

    Returns
    -------
    AxisStep
        The estimate, its band, halves and metrics, or `refused` with the reason.

    Raises
    ------
    ValueError
        On `boot` below `MIN_BOOT`.
    """
    if not isinstance(boot, int) or boot < MIN_BOOT:
        raise ValueError(
            f"boot = {boot!r}: expected at least {MIN_BOOT} resamples (the band is their 95th percentile)"
        )
    t = np.asarray(t, dtype=float)
    r = np.asarray(r_deg, dtype=float)
    y = np.asarray(y_deg, dtype=float)
    n = t.size
    span = float(t[-1] - t[0]) if n > 1 else 0.0
    dt = float(np.median(np.diff(t))) if dt is None and n > 1 else float(dt or 0.0)
    move = float(np.sqrt(np.mean(np.diff(r) ** 2))) if n > 1 else 0.0
    L = int(round(length_s / dt)) + 1 if dt > 0 else 0

    def refused(why: str, **arrays: Any) -> AxisStep:
        e = np.zeros(0)
        return AxisStep(
            axis, arrays.get("t", e), arrays.get("step", e), arrays.get("lo", e), arrays.get("hi", e),
            arrays.get("halves"), arrays.get("metrics", {}), arrays.get("metrics_ci", {}), why,
            span, n, move, dt, arrays.get("lam", math.nan),
        )  # fmt: skip

    if n < 2 or not dt > 0 or span < MIN_SPAN_S or span < 4 * length_s:
        return refused(
            f"{axis}: {span:.1f} s airborne: expected at least {max(MIN_SPAN_S, 4 * length_s):.0f} s "
            "(the response's lags need many independent stretches)"
        )
    if move < MIN_MOVE_DEG:
        return refused(
            f"{axis}: the reference moved {move:.3f} deg RMS between records: expected at least "
            f"{MIN_MOVE_DEG} deg (the pilot hardly moved this axis's stick; nothing to deconvolve)"
        )
    if move**2 * span < MIN_EXCITATION:
        return refused(
            f"{axis}: the reference moved {move:.2f} deg RMS between records over {span:.0f} s airborne "
            f"({move**2 * span:.1f} deg^2 s): expected at least {MIN_EXCITATION:g} deg^2 s (with less, "
            f"on simulated flights, the true step left the 95 % band far more often than 1 in 20); "
            f"{MIN_EXCITATION / move**2:.0f} s of such flight would do"
        )
    tg = _grid(t, dt)
    rg = np.interp(tg, t, r)
    yg = np.interp(tg, t, y)
    rg -= rg.mean()
    yg -= yg.mean()
    step, boots, lam = _fit(rg, yg, L, dt, lam=None, boot=boot, seed=seed)
    lags = dt * (np.arange(L) + 0.5)  # a grid step under linear interpolation is a ramp centred dt/2 early
    # A simultaneous band: the whole curve, not each lag alone (the lags' errors move together).
    sd = np.maximum(boots.std(axis=0), 1e-9)
    c = BAND_SCALE * float(np.percentile(np.max(np.abs(boots - step) / sd, axis=1), 95.0))
    lo, hi = step - c * sd, step + c * sd
    half = len(tg) // 2
    halves = None
    if half * dt >= max(MIN_SPAN_S / 2, 2 * length_s):
        halves = np.array(
            [_fit(part, yp, L, dt, lam=lam, boot=0, seed=seed)[0] for part, yp in ((rg[:half], yg[:half]), (rg[half:], yg[half:]))]
        )  # fmt: skip
    metrics = step_metrics(lags, step)
    per = [step_metrics(lags, s) for s in boots]
    ci: dict = {}
    for k in ("final", "rise_s", "overshoot_pct"):
        vals = [m[k] for m in per if m[k] is not None]
        ci[k] = (
            (float(np.percentile(vals, 2.5)), float(np.percentile(vals, 97.5)))
            if len(vals) >= 0.9 * len(per)
            else None
        )
    width = float(np.max(hi - lo) / 2.0)
    why = None
    if width > MAX_HALF_WIDTH:
        why = (
            f"{axis}: the 95 % band is +-{width:.2f} of the step (at most +-{MAX_HALF_WIDTH} supported): "
            f"the reference moved {move:.2f} deg RMS between records over {span:.0f} s airborne: too "
            "little flight or stick for its response to stand out of the rest of the motion"
        )
    return AxisStep(axis, lags, step, lo, hi, halves, metrics, ci, why, span, n, move, dt, lam)


def _angles(q: np.ndarray) -> np.ndarray:
    """ZYX angles in deg, yaw unwrapped (a heading through +-180 deg is not a 360 deg step)."""
    a = np.degrees(quat.to_rpy(np.asarray(q, dtype=float)))
    a[:, 2] = np.degrees(np.unwrap(np.radians(a[:, 2])))
    return a


def flight_step(
    flight: FlightLog, *, length_s: float = LENGTH_S, boot: int = N_BOOT, seed: int = 0
) -> FlightStep:
    """AxisStep per axis of one flight's airborne part, frame changes undone (module doc).

    Parameters
    ----------
    flight : FlightLog
        One flight (`log.flight(i)`).
    length_s : float
        The response's length, s.
    boot : int
        Bootstrap resamples.
    seed : int
        The bootstrap's seed.

    Returns
    -------
    FlightStep
        Without a prediction (`with_prediction` adds one).
    """
    fl, _ = without_frame_jumps(flight)
    a, b = airborne(fl)
    t = fl.t[a:b]
    r = _angles(fl.q_ref[a:b])
    y = _angles(fl.q[a:b])
    axes = {
        ax: estimate_step(t, r[:, j], y[:, j], axis=ax, length_s=length_s, boot=boot, seed=seed)
        for j, ax in enumerate(AXES)
    }
    return FlightStep(axes, float(t[0]) if t.size else math.nan, float(t[-1]) if t.size else math.nan)


def predicted_step(
    params: Parameters,
    design: Design | Controller,
    axis: str,
    *,
    length_s: float = LENGTH_S,
    step_deg: float = 10.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(t (M,) s, step (M,)): the design's response to a `step_deg` step of one axis, in the
    vehicle's loop (sim.named.axis_step: u_max then the motors, the observer, noise off), as a
    fraction of the step.

    Parameters
    ----------
    params : Parameters
        The plant.
    design : Design or Controller
        The gains.
    axis : {"roll", "pitch", "yaw"}
        The axis stepped.
    length_s : float
        Simulated time, s.
    step_deg : float
        The step, deg (10 deg: the response is within 1 % of a 2 deg step's on eagle-2018).

    Returns
    -------
    (ndarray, ndarray)
        Sample times and the angle over the step.
    """
    j = AXES.index(axis)
    # sim.native: the flight `axis_step(...).run` would fly, without numba's start in a command
    named = axis_step(axis, step_deg, duration=length_s)
    res = run_prepared(prepare(params, design, named.scenario, named.options))
    return np.asarray(res.t, dtype=float), np.degrees(quat.to_rpy(np.asarray(res.q)))[:, j] / step_deg


def with_prediction(fs: FlightStep, params: Parameters, design: Design | Controller) -> FlightStep:
    """`fs` with the design's predicted step per axis and how the estimate compares (FlightStep)."""
    predicted: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    against: dict[str, dict | None] = {}
    for ax, est in fs.axes.items():
        length = float(est.t[-1]) if est.t.size else LENGTH_S
        tp, sp = predicted_step(params, design, ax, length_s=max(length, 0.1))
        predicted[ax] = (tp, sp)
        if est.t.size == 0:
            against[ax] = None
            continue
        at = np.interp(est.t, tp, sp)
        inside = (at >= est.lo) & (at <= est.hi)
        against[ax] = {
            "max_abs_diff": float(np.max(np.abs(est.step - at))),
            "share_inside_band": float(np.mean(inside)),
            "predicted_metrics": step_metrics(est.t, at),
        }
    return FlightStep(fs.axes, fs.start_s, fs.end_s, predicted, against)


def _ci(ci: Sequence[float] | None) -> str:
    return "" if ci is None else f" [{ci[0]:.2f}, {ci[1]:.2f}]"


def format_step(fs: FlightStep, *, indent: str = "  ") -> list[str]:
    """The text lines of one flight's step responses (eagle-tuner review --step)."""
    lines = [
        f"{indent}step response from the flight (reference -> attitude, airborne {fs.start_s:.1f}-{fs.end_s:.1f} s; "
        "regularised deconvolution, 95 % band by block bootstrap):"
    ]
    head = (
        f"{indent}  {'axis':6} {'rise 10-90 % (s)':>22} {'overshoot (%)':>20} {'steady gain':>18} {'band':>7}"
    )
    rows = []
    for ax, s in fs.axes.items():
        if s.refused and s.t.size == 0:
            rows.append(f"{indent}  {ax:6} cannot, because {s.refused.split(': ', 1)[-1]}")
            continue
        m, ci = s.metrics, s.metrics_ci
        rise = "-" if m.get("rise_s") is None else f"{m['rise_s']:.2f}{_ci(ci.get('rise_s'))}"
        over = (
            "-"
            if m.get("overshoot_pct") is None
            else f"{m['overshoot_pct']:.0f}"
            + (
                ""
                if ci.get("overshoot_pct") is None
                else f" [{ci['overshoot_pct'][0]:.0f}, {ci['overshoot_pct'][1]:.0f}]"
            )
        )
        final = f"{m['final']:.2f}{_ci(ci.get('final'))}"
        row = f"{indent}  {ax:6} {rise:>22} {over:>20} {final:>18} {'+-' + format(s.half_width, '.2f'):>7}"
        if s.refused:
            row = f"{indent}  {ax:6} cannot, because {s.refused.split(': ', 1)[-1]}"
        rows.append(row)
        vs = fs.against.get(ax)
        if vs and not s.refused:
            pm = vs["predicted_metrics"]
            rows.append(
                f"{indent}  {'':6} design predicts rise {_num(pm.get('rise_s'), '.2f')} s, overshoot "
                f"{_num(pm.get('overshoot_pct'), '.0f')} %, gain {_num(pm.get('final'), '.2f')}; inside the band at "
                f"{100 * vs['share_inside_band']:.0f} % of the lags, largest difference {vs['max_abs_diff']:.2f} of the step"
            )
    lag = next((s.dt for s in fs.axes.values() if s.dt > 0), math.nan)
    lines += [head, *rows]
    lines.append(
        f"{indent}  (lags every {1000 * lag:.0f} ms, the records' spacing: a rise time is good to about one lag)"
    )
    return lines


def _num(x: float | None, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def figure(steps: list[tuple[str, FlightStep]], *, dpi: int = 100) -> Figure:
    """Matplotlib Figure (Agg-safe, no pyplot state): per axis, each flight's estimated step with
    its band, and the design's prediction (dashed)."""
    # lazy: matplotlib.figure costs ~280 ms (-X importtime, 2026-12-15); only a plot draws it
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 3.6), dpi=dpi)
    axs = fig.subplots(1, 3, sharey=True)
    for j, ax_name in enumerate(AXES):
        ax = axs[j]
        for k, (label, fs) in enumerate(steps):
            s = fs.axes[ax_name]
            colour = f"C{k % 10}"
            if s.t.size and not s.refused:
                ax.fill_between(s.t, s.lo, s.hi, color=colour, alpha=0.2, linewidth=0)
                ax.plot(s.t, s.step, color=colour, marker=".", label=f"{label}: from the flight")
            if k == 0 and ax_name in fs.predicted:
                tp, sp = fs.predicted[ax_name]
                ax.plot(tp, sp, "k--", linewidth=1.2, label="the design predicts")
        ax.set_title(
            ax_name + ("" if any(not fs.axes[ax_name].refused for _, fs in steps) else ": cannot (see text)")
        )
        ax.set_xlabel("s after a unit step of the reference")
        ax.axhline(1.0, color="0.6", linewidth=0.6)
        ax.grid(alpha=0.3)
    axs[0].set_ylabel("attitude / reference step (-)")
    axs[0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return fig


def from_dict(d: dict) -> FlightStep:
    """The FlightStep of its `as_dict()` (after review.report.finite: None back to NaN)."""

    def arr(v: Iterable[float | None] | None) -> np.ndarray:
        return np.array([math.nan if x is None else x for x in (v or [])], dtype=float)

    axes = {}
    for ax, a in d["axes"].items():
        ci = {k: None if v is None else tuple(v) for k, v in (a.get("metrics_ci95") or {}).items()}
        axes[ax] = AxisStep(
            ax, arr(a["t_s"]), arr(a["step"]), arr(a["lo"]), arr(a["hi"]),
            None if a.get("halves") is None else np.array(a["halves"], dtype=float),
            dict(a.get("metrics") or {}), ci, a.get("refused"), float(a.get("span_s") or 0.0),
            int(a.get("records") or 0), float(a.get("reference_move_deg_rms") or 0.0),
            float(a.get("dt_s") or math.nan), float(a.get("penalty") or math.nan),
        )  # fmt: skip
    predicted = {ax: (arr(p["t_s"]), arr(p["step"])) for ax, p in (d.get("predicted") or {}).items()}
    start, end = d.get("start_s"), d.get("end_s")
    return FlightStep(
        axes,
        math.nan if start is None else float(start),
        math.nan if end is None else float(end),
        predicted,
        dict(d.get("against_prediction") or {}),
    )
