"""A predictor of the body rates that earns its place: fitted at the horizon it is judged on, judged
held out, against "rates stay as they are" (persistence) and the physics models.

Direct multi-step least squares (one model per horizon h, in records): per axis j,

    w_j[k+h] - w_j[k]  =  c_j . phi(k),
    phi(k) = (w(k), w(k-1), n_hat(k), n_hat(k-1), u(k), e(k), roll(k), pitch(k), 1)   (all axes)

with w the measured rates (rad/s), n_hat the vehicle observer's motor-speed deviations (rps), u
the applied inputs, e the attitude error (the rotation vector of q_ref* (x) q, rad, body axes: what
the controller acts on) and roll, pitch the measured tilt (rad: the pilot flies back to level).
The variant "arx+w_hat" adds the observer's rates w_hat(k) where the log has them (the firmware's
.dat logs do, the protocol's telemetry does not). Everything in phi is known at record k: the
predictor is causal, unlike the physics models (`fit.decimated.predict_rates`), which are driven
by the recorded inputs between k and k + h.

The fit is ridge least squares on standardised regressors, the ridge (relative to the rows, one of
`RIDGES`) chosen per axis inside the training part, and the predicted change clipped to the range
of the training targets: a 30 s log without them had coefficients +28 / -28 on the collinear pair
w, w_hat, which cancel in training and gave 15x persistence held out.

Two baselines: "persistence" (w[k+h] = w[k], rates stay as they are) and "mean" (w[k+h] = the
training records' mean rate: rates return to their average). On the shared logs the mean is as good
as the fitted model at 0.25 s (both ~0.7x persistence: at that horizon the rates hardly depend on
the state at k), while up to ~0.1 s the model beats both; the figures say which.

Judged held out (`validate`): the records of the flights' airborne parts in time order, the first
`1 - holdout` (75 %) to train, the rest to test; no training target reaches into the test part.
Which model an axis uses is chosen inside the training part (its first 75 % fitted, the rest to
validate): a candidate must beat persistence there by `MARGIN`, else the axis uses persistence.
It must also beat it significantly there: its mean squared-error advantage over `Z_SIGNIFICANT`
(2) standard errors from block means (blocks of the horizon or 1 s), since a few seconds of
validation records (a short log) would otherwise pick a model by chance. The held-out figures of
the chosen model are therefore honest: the test part chose nothing. Where
the chosen model still loses to persistence held out, the note says so and `Horizon.deployed`
(what a model fitted on this log uses from then on) falls back to persistence on that axis.

Across logs (`cross_validate`): trained on whole logs, tested on a whole other log; the choice is
made by leave-one-log-out among the training logs (or, with one, on its last 25 %).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from .data import FitError

__all__ = [
    "RateRecord",
    "Horizon",
    "Validation",
    "DirectModel",
    "fit_direct",
    "validate",
    "cross_validate",
    "HORIZONS_S",
    "MARGIN",
    "AXES",
]

AXES = ("roll", "pitch", "yaw")
#: The horizons the review and the fit judge (s): about one record, 0.1 s and 0.25 s.
HORIZONS_S = (0.03, 0.1, 0.25)
#: A candidate replaces persistence on an axis only if it validates at least this much better.
MARGIN = 0.02
#: Ridges tried (relative to the rows, on standardised columns): the one that validates best on
#: each axis is kept. Without one, the collinear pair w(k), w_hat(k) got coefficients of +28 and
#: -28 that cancel in training and made a 30 s log's held-out roll error 15x persistence's.
RIDGES = (1e-4, 1e-3, 1e-2, 1e-1)
#: A candidate replaces persistence only if its validation advantage is this many standard errors.
Z_SIGNIFICANT = 2.0
#: Fewest training and test rows a horizon needs before its figures mean anything ...
MIN_ROWS = 100
#: ... and the least airborne time, s (the test part then spans >= 6 s, the validation >= 4.5 s).
MIN_SPAN_S = 25.0
_KINDS = ("arx", "arx+w_hat", "mean")


@dataclass(frozen=True, eq=False)
class RateRecord:
    """The records a predictor reads (module doc): t (N,) s; w, n_hat, u, err (N, 3) in rad/s, rps,
    -, rad; tilt (N, 2) roll and pitch, rad; w_hat (N, 3) rad/s or None; segments: [(start, stop),
    ...] the stretches to use (the flights' airborne parts), records in each consecutive."""

    t: np.ndarray
    w: np.ndarray
    n_hat: np.ndarray
    u: np.ndarray
    err: np.ndarray
    tilt: np.ndarray
    w_hat: np.ndarray | None = None
    segments: tuple[tuple[int, int], ...] = ()
    name: str = ""

    def __post_init__(self) -> None:
        n = np.asarray(self.t).shape[0]
        for k, cols in (("w", 3), ("n_hat", 3), ("u", 3), ("err", 3), ("tilt", 2), ("w_hat", 3)):
            v = getattr(self, k)
            if v is None:
                continue
            a = np.asarray(v, dtype=float)
            if a.shape != (n, cols):
                raise FitError(f"{k}.shape", list(a.shape), f"({n}, {cols})")
            if not np.all(np.isfinite(a)):
                raise FitError(k, "non-finite values", "finite numbers")
            object.__setattr__(self, k, a)
        object.__setattr__(self, "t", np.asarray(self.t, dtype=float))
        segs = self.segments or ((0, n),)
        object.__setattr__(self, "segments", tuple((int(a), int(b)) for a, b in segs))

    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def step_s(self) -> float:
        """Median record spacing inside the segments, s."""
        d = np.concatenate([np.diff(self.t[a:b]) for a, b in self.segments] or [np.zeros(0)])
        return float(np.median(d)) if d.size else math.nan


def _rows(rec: RateRecord, h: int) -> np.ndarray:
    """The record indices k with k - 1 and k + h inside k's segment, in time order."""
    ks = [np.arange(a + 1, b - h) for a, b in rec.segments if b - h > a + 1]
    return np.concatenate(ks).astype(np.int64) if ks else np.zeros(0, np.int64)


def _features(rec: RateRecord, ks: np.ndarray, with_w_hat: bool) -> np.ndarray:
    cols = [rec.w[ks], rec.w[ks - 1], rec.n_hat[ks], rec.n_hat[ks - 1], rec.u[ks], rec.err[ks], rec.tilt[ks]]
    if with_w_hat:
        assert rec.w_hat is not None  # the caller offers the variant only where the log has w_hat
        cols.append(rec.w_hat[ks])
    return np.hstack(cols)


def feature_names(with_w_hat: bool) -> tuple[str, ...]:
    """The columns of phi(k) (module doc), the constant last."""
    names = []
    for g in ("w(k)", "w(k-1)", "n_hat(k)", "n_hat(k-1)", "u(k)", "e(k)"):
        names += [f"{g}{a}" for a in "xyz"]
    names += ["roll(k)", "pitch(k)"]
    if with_w_hat:
        names += [f"w_hat(k){a}" for a in "xyz"]
    return tuple(names) + ("1",)


@dataclass(frozen=True, eq=False)
class DirectModel:
    """w[k+h] - w[k] = ((phi(k) - mean) / scale, 1) @ coef per axis (module doc); coef (P + 1, 3);
    the predicted change clipped to [lo, hi] (3,), the range of the training targets (a direct model
    never extrapolates past what it was fitted on); ridge (3,) per axis, relative (module doc)."""

    h: int
    with_w_hat: bool
    mean: np.ndarray
    scale: np.ndarray
    coef: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    ridge: np.ndarray

    @property
    def kind(self) -> str:
        return _KINDS[int(self.with_w_hat)]

    def predict(self, rec: RateRecord, ks: np.ndarray) -> np.ndarray:
        """Predicted w[ks + h] (K, 3), rad/s, from what is known at records ks."""
        Z = (_features(rec, ks, self.with_w_hat) - self.mean) / self.scale
        change = np.einsum("kp,pj->kj", Z, self.coef[:-1]) + self.coef[-1]
        return rec.w[ks] + np.clip(change, self.lo, self.hi)


class _Normal:
    """The normal equations of one fit (standardised columns and the constant), solvable for several
    ridges: (G + ridge n I') c = Z'Y with I' the identity but for the constant (not shrunk)."""

    def __init__(self, parts: Sequence[tuple[RateRecord, np.ndarray]], h: int, with_w_hat: bool):
        X = np.vstack([_features(r, k, with_w_hat) for r, k in parts])
        Y = np.vstack([r.w[k + h] - r.w[k] for r, k in parts])
        self.mean = X.mean(axis=0)
        self.scale = X.std(axis=0)
        self.scale[self.scale <= 1e-12 * np.maximum(1.0, np.abs(self.mean))] = 1.0
        Z = np.column_stack([(X - self.mean) / self.scale, np.ones(X.shape[0])])
        # Normal equations by einsum (C loops, not BLAS): threaded BLAS on these thin matrices spent
        # 40x the CPU time of one thread on a loaded 2-core machine (1.6 s against 0.04 s a log).
        self.G = np.einsum("ki,kj->ij", Z, Z)
        self.ZY = np.einsum("ki,kj->ij", Z, Y)
        self.n = X.shape[0]
        self.lo, self.hi = Y.min(axis=0), Y.max(axis=0)
        self.h, self.with_w_hat = h, with_w_hat

    def solve(self, ridge: npt.ArrayLike) -> DirectModel:
        r = np.broadcast_to(np.asarray(ridge, dtype=float), (3,))
        coef = np.zeros_like(self.ZY)
        pen = np.ones(self.G.shape[0])
        pen[-1] = 0.0
        for lam in np.unique(r):
            A = self.G + np.diag(pen * (lam * self.n + 1e-12))
            cols = r == lam
            coef[:, cols] = np.linalg.solve(A, self.ZY[:, cols])
        return DirectModel(self.h, self.with_w_hat, self.mean, self.scale, coef, self.lo, self.hi, r.copy())


def fit_direct(
    parts: Sequence[tuple[RateRecord, np.ndarray]],
    h: int,
    *,
    with_w_hat: bool = False,
    ridge: npt.ArrayLike = RIDGES[0],
) -> DirectModel:
    """Ridge least squares of the module doc on the rows `ks` of each (record, ks) in `parts`.

    Parameters
    ----------
    parts : sequence of (RateRecord, ndarray (K,) of int)
        The records and the rows k to fit (targets w[k + h] inside each record's segment).
    h : int
        Horizon, records.
    with_w_hat : bool
        Add the observer's rates w_hat(k) to phi (every record must have them).
    ridge : float or array_like (3,)
        Ridge per axis relative to the rows (the standardised columns' penalty is ridge x rows).

    Returns
    -------
    DirectModel
        The fitted model (standardised regressors; an all-constant column gets scale 1).
    """
    return _Normal(parts, h, with_w_hat).solve(ridge)


def _rms(e: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(e**2, axis=0)) if e.shape[0] else np.full(3, math.nan)


@dataclass(frozen=True, eq=False)
class Horizon:
    """Held-out figures at one horizon: rms[name] (3,) rad/s per axis (roll, pitch, yaw) for
    "persistence", each candidate ("arx", "arx+w_hat"), each physics model given, and "fitted" (per
    axis the candidate chosen inside the training part, or persistence), "mean" (the training mean
    rate); chosen (3,) its kind per
    axis; deployed (3,) what a model of this log uses (persistence where "fitted" lost held out)."""

    horizon_s: float  #: median actual horizon of the test rows, s
    h: int  #: records
    train_rows: int
    test_rows: int
    rms: dict[str, np.ndarray]
    chosen: tuple[str, str, str]
    deployed: tuple[str, str, str]
    validation: dict[str, np.ndarray] = field(default_factory=dict)  #: inside the training part
    notes: tuple[str, ...] = ()
    #: held-out traces for the figure: t (K,), measured (K, 3), fitted (K, 3), persistence (K, 3)
    traces: dict[str, np.ndarray] = field(default_factory=dict)

    def ratio(self, name: str) -> np.ndarray:
        """rms[name] / rms["persistence"] per axis (below 1: better than persistence)."""
        return self.rms[name] / self.rms["persistence"]

    def as_dict(self) -> dict:
        """JSON-ready (finite numbers or None)."""
        f = lambda v: [float(x) if math.isfinite(x) else None for x in v]  # noqa: E731
        return {
            "horizon_s": self.horizon_s,
            "horizon_records": self.h,
            "train_rows": self.train_rows,
            "test_rows": self.test_rows,
            "rms": {k: f(v) for k, v in self.rms.items()},
            "ratio_to_persistence": {k: f(self.ratio(k)) for k in self.rms},
            "validation_rms": {k: f(v) for k, v in self.validation.items()},
            "chosen": list(self.chosen),
            "deployed": list(self.deployed),
            "notes": list(self.notes),
            "unit": "rad/s",
        }


@dataclass(frozen=True, eq=False)
class Validation:
    """A predictor judged held out at several horizons (module doc); `refused` the reason there
    are no figures (too few airborne records), else None."""

    horizons: tuple[Horizon, ...]
    name: str = ""
    split_s: float = math.nan  #: the first test record's time, s (the log's clock)
    holdout: float = 0.25
    refused: str | None = None
    method: str = "held out: first 75 % trained, rest tested"

    def at(self, horizon_s: float) -> Horizon | None:
        """The horizon nearest horizon_s (s), or None."""
        if not self.horizons:
            return None
        return min(self.horizons, key=lambda z: abs(z.horizon_s - horizon_s))

    @property
    def notes(self) -> tuple[str, ...]:
        return tuple(n for z in self.horizons for n in z.notes)

    def as_dict(self) -> dict:
        """JSON-ready."""
        return {
            "name": self.name,
            "method": self.method,
            "holdout": self.holdout,
            "split_s": self.split_s if math.isfinite(self.split_s) else None,
            "refused": self.refused,
            "horizons": [z.as_dict() for z in self.horizons],
        }


def _candidates(recs: Sequence[RateRecord]) -> tuple[str, ...]:
    if all(r.w_hat is not None for r in recs):
        return _KINDS
    return tuple(k for k in _KINDS if k != "arx+w_hat")


def _mean_prediction(parts: Sequence[tuple[RateRecord, np.ndarray]], h: int, ks: np.ndarray) -> np.ndarray:
    """The "mean" candidate: the training targets' mean rate, for every row in ks (K, 3)."""
    mean = np.vstack([r.w[k + h] for r, k in parts]).mean(axis=0)
    return np.broadcast_to(mean, (ks.size, 3))


def _folds_ridge(
    folds: Sequence[tuple[Sequence[tuple[RateRecord, np.ndarray]], tuple[RateRecord, np.ndarray]]],
    h: int,
    with_w_hat: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """(ridge per axis, its validation RMS relative to persistence, the worst over the folds): per
    axis the ridge of RIDGES with the smallest worst-fold ratio. folds: [(fit parts, (rec, rows))]."""
    worst = np.zeros((len(RIDGES), 3))
    for fit_parts, (vr, vk) in folds:
        ne = _Normal(fit_parts, h, with_w_hat)
        tgt = vr.w[vk + h]
        base = _rms(vr.w[vk] - tgt)
        for i, lam in enumerate(RIDGES):
            worst[i] = np.maximum(worst[i], _rms(ne.solve(lam).predict(vr, vk) - tgt) / base)
    best = np.argmin(worst, axis=0)
    return np.array([RIDGES[b] for b in best]), worst[best, np.arange(3)]


def _choose(val: dict[str, np.ndarray], sig: dict[str, np.ndarray] | None = None) -> tuple[str, str, str]:
    """Per axis the candidate with the smallest validation RMS if it beats persistence by MARGIN
    and, where `sig` is given, significantly (`_significant`)."""
    out = []
    for j in range(3):
        best, best_v = "persistence", float(val["persistence"][j]) * (1.0 - MARGIN)
        for k in _KINDS:
            if k in val and float(val[k][j]) < best_v and (sig is None or bool(sig[k][j])):
                best, best_v = k, float(val[k][j])
        out.append(best)
    return (out[0], out[1], out[2])


def _significant(t: np.ndarray, e_cand: np.ndarray, e_pers: np.ndarray, block_s: float) -> np.ndarray:
    """(3,) bool: the candidate's squared errors below persistence's by more than Z_SIGNIFICANT
    standard errors of the mean difference, from block means of `block_s` (neighbouring rows are
    correlated; with a few seconds of validation records the comparison is not trusted blindly)."""
    d = e_pers**2 - e_cand**2
    block = np.floor((t - t[0]) / block_s).astype(np.int64)
    counts = np.bincount(block)
    keep = counts > 0
    means = np.column_stack([np.bincount(block, weights=d[:, j])[keep] / counts[keep] for j in range(3)])
    b = means.shape[0]
    if b < 4:
        return np.zeros(3, dtype=bool)
    se = means.std(axis=0, ddof=1) / math.sqrt(b)
    return means.mean(axis=0) > Z_SIGNIFICANT * se


def _combine(chosen: tuple[str, ...], preds: dict[str, np.ndarray], hold: np.ndarray) -> np.ndarray:
    out = np.array(hold, dtype=float)
    for j, k in enumerate(chosen):
        if k != "persistence":
            out[:, j] = preds[k][:, j]
    return out


def _notes(
    name: str, hz: float, chosen: Sequence[str], ratio: np.ndarray, val: dict[str, np.ndarray]
) -> list[str]:
    notes = []
    for j, a in enumerate(AXES):
        if chosen[j] == "persistence":
            best = min((float(val[k][j] / val["persistence"][j]), k) for k in _KINDS if k in val)
            notes.append(
                f"{name}{a}, {hz:.2f} s: persistence (the best candidate, {best[1]}, was {best[0]:.2f}x "
                "persistence inside the training part: it did not earn its place)"
            )
        elif chosen[j] == "mean":
            notes.append(
                f"{name}{a}, {hz:.2f} s: the rates' mean (rates return to their average) validated as well as "
                "the model: at this horizon the records add nothing to it"
            )
        if chosen[j] != "persistence" and not ratio[j] < 1.0:
            notes.append(
                f"{name}{a}, {hz:.2f} s: the fitted predictor ({chosen[j]}) loses to persistence held out "
                f"({ratio[j]:.2f}x); a model of this log uses persistence on {a} at this horizon"
            )
    return notes


def validate(
    rec: RateRecord,
    horizons_s: Sequence[float] = HORIZONS_S,
    *,
    holdout: float = 0.25,
    physics: dict | None = None,
    traces_at: float | None = 0.25,
) -> Validation:
    """Held-out figures of the module doc for each horizon (s).

    Parameters
    ----------
    rec : RateRecord
        The log's records and the stretches to use.
    horizons_s : sequence of float
        Horizons, s (each rounded to whole records, at least one).
    holdout : float
        Share of the records tested, in [0.1, 0.5].
    physics : dict of str to callable, optional
        name -> f(h, start) returning (idx (K,), predicted w[idx] (K, 3)) for rows k = idx - h >= start:
        physics models shown beside (e.g. "preset's model" by fit.decimated.predict_rates).
    traces_at : float or None
        Keep the held-out traces of the horizon nearest this (s) for a figure.

    Returns
    -------
    Validation
        Per horizon the held-out RMS per axis and the choices; `refused` says why there are none.
    """
    if not 0.1 <= holdout <= 0.5:
        raise FitError("holdout", holdout, "a share in [0.1, 0.5]")
    step = rec.step_s
    out: list[Horizon] = []
    split_s = math.nan
    cands = _candidates([rec])
    hs = [max(1, int(round(H / step))) if math.isfinite(step) and step > 0 else 1 for H in horizons_s]
    keep = None if traces_at is None else int(np.argmin([abs(H - traces_at) for H in horizons_s]))
    for i, (H, h) in enumerate(zip(horizons_s, hs)):
        ks = _rows(rec, h)
        span = float(np.sum([rec.t[b - 1] - rec.t[a] for a, b in rec.segments if b > a]))
        if ks.size < 4 * MIN_ROWS or span < MIN_SPAN_S:
            return Validation(
                (),
                rec.name,
                refused=f"{span:.1f} s of airborne records ({ks.size} with a {H:g} s horizon): at least "
                f"{MIN_SPAN_S:g} s and {4 * MIN_ROWS} records needed to train, validate and test (with less, "
                "2 of 183 windows cut from the shared logs chose a model by chance and were 1.09-1.25x "
                "persistence held out)",
                holdout=holdout,
            )
        cut = ks[int(round(ks.size * (1.0 - holdout)))]
        split_s = float(rec.t[cut])
        train = ks[ks + h < cut]
        test = ks[ks >= cut]
        icut = train[int(round(train.size * 0.75))]
        inner, val_rows = train[train + h < icut], train[train >= icut]
        hold_val = rec.w[val_rows]
        target_val = rec.w[val_rows + h]
        val = {"persistence": _rms(hold_val - target_val)}
        sig = {}
        ridges = {}
        block_s = max(1.0, float(np.median(rec.t[val_rows + h] - rec.t[val_rows])))
        for k in cands:
            if k == "mean":
                p_val = _mean_prediction([(rec, inner)], h, val_rows)
            else:
                ne = _Normal([(rec, inner)], h, k == "arx+w_hat")
                tries = [ne.solve(lam).predict(rec, val_rows) for lam in RIDGES]
                best = np.argmin([_rms(x - target_val) for x in tries], axis=0)
                ridges[k] = np.array([RIDGES[b] for b in best])
                p_val = np.column_stack([tries[b][:, j] for j, b in enumerate(best)])
            val[k] = _rms(p_val - target_val)
            sig[k] = _significant(rec.t[val_rows], p_val - target_val, hold_val - target_val, block_s)
        chosen = _choose(val, sig)
        target = rec.w[test + h]
        rms = {"persistence": _rms(rec.w[test] - target)}
        preds = {}
        for k in cands:
            if k == "mean":
                preds[k] = _mean_prediction([(rec, train)], h, test)
            else:
                preds[k] = fit_direct(
                    [(rec, train)], h, with_w_hat=k == "arx+w_hat", ridge=ridges[k]
                ).predict(rec, test)
            rms[k] = _rms(preds[k] - target)
        fitted = _combine(chosen, preds, rec.w[test])
        rms["fitted"] = _rms(fitted - target)
        for name, fn in (physics or {}).items():
            idx, p = fn(h, int(test[0]))
            pos = {int(x): n for n, x in enumerate(np.asarray(idx) - h)}
            sel = [pos.get(int(k), -1) for k in test]
            if min(sel, default=-1) < 0:
                continue  # the model could not predict every test row (a segment's edge)
            rms[name] = _rms(np.asarray(p)[sel] - target)
        ratio = rms["fitted"] / rms["persistence"]
        deployed = tuple(
            c if (c == "persistence" or ratio[j] < 1.0) else "persistence" for j, c in enumerate(chosen)
        )
        hz = float(np.median(rec.t[test + h] - rec.t[test]))
        traces = {}
        if keep == i:
            traces = {"t": rec.t[test + h], "measured": target, "fitted": fitted, "persistence": rec.w[test]}
        out.append(
            Horizon(
                horizon_s=hz,
                h=h,
                train_rows=int(train.size),
                test_rows=int(test.size),
                rms=rms,
                chosen=chosen,
                deployed=(deployed[0], deployed[1], deployed[2]),
                validation=val,
                notes=tuple(_notes("", hz, chosen, ratio, val)),
                traces=traces,
            )
        )
    return Validation(tuple(out), rec.name, split_s=split_s, holdout=holdout)


def cross_validate(
    train: Sequence[RateRecord], test: RateRecord, horizons_s: Sequence[float] = HORIZONS_S
) -> Validation:
    """Trained on whole logs `train`, tested on the whole log `test` (module doc).

    Parameters
    ----------
    train : sequence of RateRecord
        The training logs (their segments).
    test : RateRecord
        The log never seen in training.
    horizons_s : sequence of float
        Horizons, s.

    Returns
    -------
    Validation
        Per horizon the RMS per axis on the test log; the choice made among the training logs.
    """
    if not train:
        raise FitError("train", "no logs", "at least one training log")
    step = test.step_s
    for r in train:
        if not abs(r.step_s - step) <= 0.1 * step:
            raise FitError(
                f"{r.name or 'train'}.step_s",
                round(r.step_s, 4),
                f"records {step * 1e3:.1f} ms apart as in the test log (a model at h records is one "
                "horizon in seconds only at one record spacing)",
            )
    # The measured signals only: w_hat is the firmware observer's estimate, and its relation to w
    # changes with that build's observer gains (across the shared logs a model with it went from
    # 0.87x to 1.6x persistence on one axis).
    cands = ("arx", "mean")
    out: list[Horizon] = []
    for H in horizons_s:
        h = max(1, int(round(H / step)))
        rows = [(r, _rows(r, h)) for r in train]
        ks = _rows(test, h)
        if ks.size < MIN_ROWS or any(k.size < MIN_ROWS for _, k in rows):
            return Validation(
                (), test.name, refused=f"too few airborne records for a {H:g} s horizon", method="across logs"
            )
        # choose among the training logs: leave one out, or the last 25 % of a single log
        folds = []
        if len(rows) >= 2:
            for i in range(len(rows)):
                folds.append(([p for j, p in enumerate(rows) if j != i], rows[i]))
        else:
            r, k = rows[0]
            icut = k[int(round(k.size * 0.75))]
            folds.append(([(r, k[k + h < icut])], (r, k[k >= icut])))
        # each candidate judged by its worst fold relative to persistence: a model that fails on one
        # unseen log is not trusted on the next
        val: dict[str, np.ndarray] = {"persistence": np.ones(3)}
        ridge, val["arx"] = _folds_ridge(folds, h, False)
        val["mean"] = np.zeros(3)
        for fit_parts, (vr, vk) in folds:
            tgt = vr.w[vk + h]
            val["mean"] = np.maximum(
                val["mean"], _rms(_mean_prediction(fit_parts, h, vk) - tgt) / _rms(vr.w[vk] - tgt)
            )
        chosen = _choose(val)
        target = test.w[ks + h]
        rms = {"persistence": _rms(test.w[ks] - target)}
        preds = {}
        preds["arx"] = fit_direct(rows, h, ridge=ridge).predict(test, ks)
        preds["mean"] = _mean_prediction(rows, h, ks)
        for c in cands:
            rms[c] = _rms(preds[c] - target)
        fitted = _combine(chosen, preds, test.w[ks])
        rms["fitted"] = _rms(fitted - target)
        ratio = rms["fitted"] / rms["persistence"]
        hz = float(np.median(test.t[ks + h] - test.t[ks]))
        deployed = tuple(
            c if (c == "persistence" or ratio[j] < 1.0) else "persistence" for j, c in enumerate(chosen)
        )
        out.append(
            Horizon(
                horizon_s=hz,
                h=h,
                train_rows=int(sum(k.size for _, k in rows)),
                test_rows=int(ks.size),
                rms=rms,
                chosen=chosen,
                deployed=(deployed[0], deployed[1], deployed[2]),
                validation=val,
                notes=tuple(_notes(f"{test.name}: ", hz, chosen, ratio, val)),
            )
        )
    names = ", ".join(r.name or "?" for r in train)
    return Validation(tuple(out), test.name, holdout=1.0, method=f"across logs: trained on {names}")
