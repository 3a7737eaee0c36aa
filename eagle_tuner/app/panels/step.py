"""A reference step on a vehicle, measured, beside what the model predicts.

The Vehicle tab's "Step on the vehicle" sends the selected vehicle a reference step: the axis's
Z-Y-X Euler angle of the vehicle's current reference plus `size_deg` degrees for `duration_s`
seconds, then back to the reference it had. Telemetry from PRE_S before the step to TAIL_S after
the return is captured from the link (`StepCapture`, fed by the app's telemetry pump).

The prediction is this tab's model (its parameters; the nonlinear simulator of the Tune preview)
flying the GainSet that is active on the vehicle through the same recorded reference, from the
first captured sample's attitude and rate, in the vehicle's loop (`sim.replay`: the set's u_max,
then the motors, its observer; sensor noise off), so the two curves start together and differ
only by what the model gets wrong (and the vehicle's noise).

Metrics: sim.metrics (one definition for every table of the app) on the part of the record up to
the return, so the event each metric is measured from is the step itself; the measured and the
predicted response get the same function, the same samples and the same sample time.
Pure functions apart from `StepCapture`'s lock.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ... import sim
from ...core import gainset as gs_mod
from ...core import quaternion as quat
from ...core.errors import FieldError
from ...sim import METRIC_FIELDS, METRIC_UNITS
from ...sim.metrics import AxisMetrics, compute_metrics

if TYPE_CHECKING:
    from ...core.params import Parameters
    from ...protocol.messages import Telemetry

__all__ = [
    "AXES",
    "PRE_S",
    "TAIL_S",
    "StepError",
    "StepRequest",
    "StepCapture",
    "StepResult",
    "stepped_reference",
    "analyse",
    "metrics_markdown",
    "as_json",
]

AXES = ("roll", "pitch", "yaw")
PRE_S = 0.3  #: s of telemetry before the step: the start state and the baseline
TAIL_S = 1.0  #: s of telemetry after the reference returns
MAX_SIZE_DEG = 30.0  #: a bigger step is a flight manoeuvre, not a tuning test
DURATION_S = (0.2, 5.0)  #: long enough to settle, short enough to hold in view


class StepError(FieldError, ValueError):
    """A step that cannot be made or analysed: the field, the value and what was expected."""

    after_value = " refused"


@dataclass(frozen=True)
class StepRequest:
    axis: str  #: "roll", "pitch" or "yaw"
    size_deg: float  #: deg, added to the axis's current reference angle
    duration_s: float  #: s the stepped reference is held

    def __post_init__(self) -> None:
        if self.axis not in AXES:
            raise StepError("step axis", self.axis, "one of roll, pitch, yaw")
        try:
            size = float(self.size_deg)
        except (TypeError, ValueError):
            size = math.nan
        if not (math.isfinite(size) and 0.0 < abs(size) <= MAX_SIZE_DEG):
            raise StepError("step size", self.size_deg, f"a non-zero angle within +-{MAX_SIZE_DEG:g} deg")
        try:
            dur = float(self.duration_s)
        except (TypeError, ValueError):
            dur = math.nan
        lo, hi = DURATION_S
        if not (math.isfinite(dur) and lo <= dur <= hi):
            raise StepError("step duration", self.duration_s, f"a duration in [{lo:g}, {hi:g}] s")
        object.__setattr__(self, "size_deg", size)
        object.__setattr__(self, "duration_s", dur)

    @property
    def index(self) -> int:
        return AXES.index(self.axis)


def stepped_reference(q_base: ArrayLike, axis: str, size_deg: float) -> np.ndarray:
    """q_base (w, x, y, z) with `size_deg` added to its `axis` Euler angle (Z-Y-X, core.quaternion)."""
    rpy = np.array(quat.to_rpy(np.asarray(q_base, dtype=float)), dtype=float)
    rpy[AXES.index(axis)] += math.radians(size_deg)
    return np.asarray(quat.from_rpy(*rpy), dtype=float)


class StepCapture:
    """A sink for the app's telemetry pump (it calls `write_telemetry` as it does for recorders)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._samples: list[Telemetry] = []

    def write_telemetry(self, tm: Telemetry) -> None:
        with self._lock:
            self._samples.append(tm)

    def samples(self) -> list[Telemetry]:
        with self._lock:
            return list(self._samples)


@dataclass(frozen=True)
class StepResult:
    request: StepRequest
    vehicle: str
    gains_id: str  #: the set active on the vehicle during the step (and flown by the prediction)
    t: np.ndarray  #: (n,) s from the step
    ref_deg: np.ndarray  #: (n,) the axis's reference angle
    measured_deg: np.ndarray  #: (n,) the axis's measured angle
    predicted_deg: np.ndarray | None  #: (n,) the model's, None if it could not be computed
    measured: AxisMetrics  #: of the stepped axis
    predicted: AxisMetrics | None
    notes: tuple[str, ...] = ()


def _same(q: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Rows of q (n, 4) that are the rotation `target` (q and -q are one rotation)."""
    return np.abs(q @ target) > 1.0 - 1e-9


def _sat_bits(u: np.ndarray, u_max: ArrayLike) -> np.ndarray:
    """Bit j set where axis j's input sits at its limit (the telemetry has one flag for all axes)."""
    lim = np.asarray(u_max, dtype=float).reshape(1, 3) * (1.0 - 1e-6)
    at = np.abs(u) >= lim
    return (at[:, 0] * 1 + at[:, 1] * 2 + at[:, 2] * 4).astype(np.uint8)


def _predict(
    params: Parameters, active: dict, q0: ArrayLike, w0: ArrayLike, q_ref: np.ndarray, decimation: int
) -> tuple[np.ndarray, np.ndarray]:
    """The model's (q (n, 4), u (n, 3)) flying `active` through q_ref from (q0, w0), noise off."""
    c = gs_mod.validate(active, gs_mod.VehicleRules(fs=float(active["fs"]), k_limit=float("inf")))
    n = len(q_ref)
    # The vehicle's loop (u_max, then the motors; its observer), as every named scenario flies it.
    named = sim.replay(
        max(n * decimation, 1) / c.fs, np.asarray(q0, dtype=float), np.asarray(w0, dtype=float)
    )
    st = named.stepper(params, c)
    q, u = np.empty((n, 4)), np.empty((n, 3))
    for i in range(n):
        r = np.ascontiguousarray(q_ref[i], dtype=float)
        s = st.step(r)  # the published sample of each group of `decimation` loop samples
        for _ in range(decimation - 1):
            st.step(r)
        q[i], u[i] = s.q, s.u
    return q, u


def analyse(
    request: StepRequest,
    vehicle: str,
    samples: list[Telemetry],
    q_step: ArrayLike,
    *,
    params: Parameters,
    active: dict | None,
    fs: float,
) -> StepResult:
    """Measured and predicted step response from captured telemetry (module doc); StepError if
    the record does not hold the step."""
    if len(samples) < 10:
        raise StepError("telemetry", len(samples), "at least 10 samples during the step (is it publishing?)")
    t = np.array([tm.t for tm in samples], dtype=float)
    q = np.array([tm.q for tm in samples], dtype=float)
    qr = np.array([tm.q_ref for tm in samples], dtype=float)
    u = np.array([tm.u for tm in samples], dtype=float)
    stepped = _same(qr, np.asarray(q_step, dtype=float))
    if not stepped.any():
        raise StepError("telemetry", "no stepped reference", "samples flown with the stepped reference")
    i0 = int(np.argmax(stepped))
    after = np.nonzero(~stepped[i0:])[0]
    i1 = i0 + int(after[0]) if after.size else len(samples)  # the return (or the end of the record)
    notes = []
    if not after.size:
        notes.append("the record ends before the reference returned")
    if not all(tm.armed for tm in samples):
        notes.append("the vehicle was disarmed during the step: the response is not a flight")
    ids = {tm.gains_id for tm in samples}
    gains_id = samples[i0].gains_id
    if len(ids) > 1:
        notes.append(f"the active gains changed during the step ({', '.join(sorted(ids))})")
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0 / fs
    decimation = max(1, int(round(dt * fs)))
    seqs = np.array([tm.seq for tm in samples])
    lost = int(np.sum(np.diff(seqs) - 1)) if len(seqs) > 1 else 0
    if lost > 0:
        notes.append(f"{lost} telemetry samples were lost: metrics assume evenly spaced samples")
    u_max = (active or {}).get("u_max", [math.inf] * 3)
    k = request.index
    seg = slice(0, i1)
    measured = compute_metrics(q[seg], qr[seg], u[seg], _sat_bits(u[seg], u_max), dt).axes[k]
    predicted_deg = predicted = None
    if active is None:
        notes.append("the vehicle's active gains are unknown: no prediction")
    elif active.get("id") != gains_id:
        notes.append(f"the step flew {gains_id}, the vehicle now runs {active.get('id')}: no prediction")
    else:
        try:
            pq, pu = _predict(params, active, q[0], samples[0].w, qr, decimation)
        except (gs_mod.Rejected, ValueError, KeyError, TypeError) as e:
            notes.append(f"no prediction: {e}")
        else:
            predicted = compute_metrics(pq[seg], qr[seg], pu[seg], _sat_bits(pu[seg], u_max), dt).axes[k]
            predicted_deg = np.degrees(quat.to_rpy(pq))[:, k]
    return StepResult(
        request=request,
        vehicle=vehicle,
        gains_id=gains_id,
        t=t - t[i0],
        ref_deg=np.degrees(quat.to_rpy(qr))[:, k],
        measured_deg=np.degrees(quat.to_rpy(q))[:, k],
        predicted_deg=predicted_deg,
        measured=measured,
        predicted=predicted,
        notes=tuple(notes),
    )


def _fmt(v: float | None) -> str:
    if v is None:
        return "-"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    return f"{float(v):.3g}"


def metrics_markdown(r: StepResult) -> str:
    """The step's two metric tables side by side: measured on the vehicle | predicted by the model."""
    q = r.request
    head = (
        f"**Step {q.axis} {q.size_deg:+g} deg for {q.duration_s:g} s on {r.vehicle}**, gains "
        f"`{r.gains_id}`. Prediction: this tab's model flying the same gains through the recorded "
        "reference from the recorded start (nonlinear simulator, the vehicle's u_max then motor limits, noise off).\n\n"
    )
    rows = "".join(
        f"| {f} ({METRIC_UNITS[f]}) | {_fmt(getattr(r.measured, f))} | "
        f"{_fmt(getattr(r.predicted, f)) if r.predicted is not None else '-'} |\n"
        for f in METRIC_FIELDS
    )
    table = f"| {q.axis} | measured on {r.vehicle} | predicted |\n|---|---|---|\n" + rows
    notes = "".join(f"\n⚠️ {n}" for n in r.notes)
    return head + table + notes


def as_json(r: StepResult) -> dict:
    """The record of a step (for download): request, samples of the axis, both metric tables."""

    def clean(a: Iterable[float] | None) -> list[float | None] | None:

        return None if a is None else [float(x) if np.isfinite(x) else None for x in a]

    return {
        "vehicle": r.vehicle,
        "gains_id": r.gains_id,
        "axis": r.request.axis,
        "size_deg": r.request.size_deg,
        "duration_s": r.request.duration_s,
        "t_s": clean(r.t),
        "reference_deg": clean(r.ref_deg),
        "measured_deg": clean(r.measured_deg),
        "predicted_deg": clean(r.predicted_deg),
        "metrics": {
            "measured": asdict(r.measured),
            "predicted": asdict(r.predicted) if r.predicted is not None else None,
        },
        "notes": list(r.notes),
    }
