"""Recorded telemetry as arrays, from plain arrays or an MCAP file of the link's recorder.

A `Flight` holds one vehicle's control samples k = 0..N-1 (docs/protocol.md, ``eagle.telemetry/1``):
t (N,) s, seq (N,), u (N, 3) the command after saturation, q (N, 4) attitude (w, x, y, z), w (N, 3)
body rates rad/s, n_hat (N, 3) the observer's motor-speed estimates rps. Every check raises
`FitError` naming the field, the value and what was expected; nothing is silently dropped:

- at least `MIN_SECONDS` of samples; finite numbers; shapes as above;
- seq increasing by exactly one (a gap means lost samples: the model's integrals would be wrong);
- t increasing, with steps within 25 % of the median step (the loop rate, fs = 1 / median step).

MCAP files (eagle_tuner/link/recorder.py) are read by the protocol's one reader of recordings
(`eagle_tuner.protocol.recording.read_telemetry`: its bounds for an untrusted file, its order and its
rule that a sample's q is a rotation); a file cut short gives the messages before the cut, and
`Flight.source` says so. A fit needs every sample of its stretch, so a message in it that the reader
skips (q not a unit quaternion) is a `FitError` naming that message.

The vehicle's model. A vehicle's observer (its n_hat) runs on the model its active set was
accepted against, and the vehicle accepts a set only when the set's Ad, Bd, Cd are its own model
(docs/protocol.md, code ``model``). A recording of the link's recorder holds the sets the vehicle
announced (``gains/active``) and each sample names the set that produced it (``gains_id``); when one
set flew the whole stretch and its provenance carries the parameters it was designed on, and those
parameters rebuild the set's own Ad, Bd, Cd (the same model id), they are the parameters of the
vehicle's model: `Flight.model_params`. Otherwise `Flight.model_note` says why they are unknown.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ..core import gainset as gs_mod
from ..core.errors import FieldError, shown
from ..core.params import Parameters
from ..protocol.messages import MessageError, decode
from ..protocol.recording import MAX_DECOMPRESSED_BYTES, MAX_MESSAGE_BYTES, UNIT_TOL, read_telemetry

__all__ = [
    "FitError",
    "Flight",
    "from_arrays",
    "load_mcap",
    "MIN_SECONDS",
    "model_params_of",
    "vehicle_model",
]

#: Shortest record accepted: the motor time constant needs many input changes to be seen.
MIN_SECONDS = 5.0


class FitError(FieldError, ValueError):
    """The data cannot give a fit: carries the field, the value and what was expected.

    Values may come from a corrupt file (huge integers, deep lists, bytes): shown bounded."""

    _show = staticmethod(shown)


@dataclass(frozen=True, eq=False)
class Flight:
    t: np.ndarray
    seq: np.ndarray
    u: np.ndarray
    q: np.ndarray
    w: np.ndarray
    n_hat: np.ndarray
    fs: float
    vehicle: str = ""
    source: str = ""
    #: the parameters behind the vehicle's model while it flew this record (module doc), or None
    model_params: Parameters | None = None
    #: why model_params is None, or which set it comes from
    model_note: str = ""

    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self) else 0.0

    def slice(self, start: int, stop: int) -> Flight:
        return Flight(
            self.t[start:stop],
            self.seq[start:stop],
            self.u[start:stop],
            self.q[start:stop],
            self.w[start:stop],
            self.n_hat[start:stop],
            self.fs,
            self.vehicle,
            self.source,
            self.model_params,
            self.model_note,
        )


def _array(name: str, value: npt.ArrayLike, cols: int | None, n: int | None) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError, RecursionError):
        raise FitError(name, type(value).__name__, "an array of finite numbers") from None
    shape = (n,) if cols is None else (n, cols)
    if (
        a.ndim != len(shape)
        or (cols is not None and a.shape[1] != cols)
        or (n is not None and a.shape[0] != n)
    ):
        want = "(N,)" if cols is None else f"(N, {cols})"
        raise FitError(f"{name}.shape", list(a.shape), f"{want} with N = {n if n is not None else 'len(t)'}")
    bad = ~np.isfinite(a)
    if bad.any():
        k = int(np.argwhere(bad)[0][0])
        raise FitError(f"{name}[{k}]", a[k].tolist(), "finite numbers (no NaN or inf)")
    a.setflags(write=False)
    return a


def from_arrays(
    t: npt.ArrayLike,
    u: npt.ArrayLike,
    q: npt.ArrayLike,
    w: npt.ArrayLike,
    n_hat: npt.ArrayLike,
    *,
    seq: npt.ArrayLike | None = None,
    vehicle: str = "",
    source: str = "arrays",
) -> Flight:
    """Validate plain arrays (module doc) into a Flight; seq defaults to 0..N-1."""
    t = _array("t", t, None, None)
    n = t.size
    u, q, w, n_hat = (
        _array(k, v, c, n) for k, v, c in (("u", u, 3), ("q", q, 4), ("w", w, 3), ("n_hat", n_hat, 3))
    )
    if n < 3:
        raise FitError("t", f"{n} samples", f"at least {MIN_SECONDS:g} s of samples")
    if seq is None:
        seq_a = np.arange(n, dtype=np.int64)
    else:
        s = np.asarray(seq)
        if s.shape != (n,) or not np.issubdtype(s.dtype, np.integer) and not np.all(np.mod(s, 1) == 0):
            raise FitError("seq", list(s.shape), f"(N,) integers with N = {n}")
        seq_a = s.astype(np.int64)
        ds = np.diff(seq_a)
        if ds.size and np.all(ds == ds[0]) and ds[0] > 1:
            raise FitError(
                "seq",
                f"every {int(ds[0])}th sample",
                "telemetry at the full loop rate (seq increasing "
                "by one): decimated telemetry hides the inputs between samples",
            )
        if np.any(ds != 1):
            k = int(np.argmax(ds != 1)) + 1
            raise FitError(
                f"seq[{k}]",
                int(seq_a[k]),
                f"{int(seq_a[k - 1]) + 1} (seq increasing by one; {int(np.sum(ds != 1))} gap(s), "
                f"{int(np.sum(np.maximum(ds - 1, 0)))} sample(s) lost)",
            )
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0)) + 1
        raise FitError(f"t[{k}]", float(t[k]), f"times increasing (t[{k - 1}] = {float(t[k - 1])!r})")
    step = float(np.median(dt))
    off = np.abs(dt - step) > 0.25 * step
    if off.any():
        k = int(np.argmax(off)) + 1
        raise FitError(
            f"t[{k}]",
            float(t[k]),
            f"a uniform sample grid (step {step:.6g} s, here {float(dt[k - 1]):.6g} s)",
        )
    if t[-1] - t[0] < MIN_SECONDS - 1.5 * step:
        raise FitError("t", f"{t[-1] - t[0]:.3g} s", f"at least {MIN_SECONDS:g} s of samples")
    seq_a.setflags(write=False)
    return Flight(t=t, seq=seq_a, u=u, q=q, w=w, n_hat=n_hat, fs=1.0 / step, vehicle=vehicle, source=source)


#: What a fit reads of each ``eagle.telemetry/1`` message (protocol.messages checks each by its rule).
_FIT_FIELDS = ("seq", "t", "u", "q", "w", "n_hat", "armed")


#: The parameters a GainSet was designed on, verified against its own matrices (core.gainset).
model_params_of = gs_mod.design_params


def vehicle_model(sets: tuple[bytes, ...], ids: Iterable[Any]) -> tuple[Parameters | None, str]:
    """The parameters of the vehicle's model over a stretch of samples, from a recording (module doc).

    Parameters
    ----------
    sets : tuple of bytes
        The recording's raw ``gains/active`` payloads (GainSets the vehicle announced).
    ids : array_like of str
        The ``gains_id`` of every sample of the stretch.

    Returns
    -------
    (Parameters or None, str)
        The parameters when one set flew the stretch and carries them (`model_params_of`), and a
        note saying which set they come from or why they are unknown.
    """
    flown = sorted({str(i) for i in ids})
    if len(flown) != 1:
        return None, f"the vehicle's model is not known: {len(flown)} sets flew this stretch"
    known: dict[str, Any] = {}
    for i, data in enumerate(sets):
        try:
            gs = decode(data, field=f"gains/active[{i}]", max_bytes=MAX_MESSAGE_BYTES)
        except MessageError:
            continue
        if isinstance(gs, dict) and isinstance(gs.get("id"), str):
            known[gs["id"]] = gs
    gs = known.get(flown[0])
    if gs is None:
        return None, f"the vehicle's model is not known: the recording lacks the set {flown[0]} it flew"
    params = model_params_of(gs)
    if params is None:
        return (
            None,
            f"the vehicle's model is not known: set {flown[0]} does not carry the parameters of its model",
        )
    return params, f"the vehicle's model: the parameters of its active set {flown[0]}"


def load_mcap(
    path: str | os.PathLike,
    *,
    vehicle: str | None = None,
    prefix: str = "eagle",
    armed_only: bool = True,
    max_bytes: int = MAX_DECOMPRESSED_BYTES,
) -> Flight:
    """The telemetry of one vehicle from an MCAP recording (module doc), validated by `from_arrays`.

    armed_only: keep the longest stretch of consecutive armed samples (on the ground the motors are
    off and the model, deviations from hover, does not hold). max_bytes: decompressed bytes at most.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            rec = read_telemetry(
                f, path, vehicle=vehicle, prefix=prefix, fields=_FIT_FIELDS, gains=True, max_bytes=max_bytes
            )
    except OSError as e:
        raise FitError("recording", path, f"a readable MCAP file ({e.strerror})") from None
    except MessageError as e:  # the reader's RecordingError, a bad vehicle name
        raise FitError(e.field, e.value, e.expected) from None
    cols = rec.columns
    n = len(rec)
    source = path
    if rec.notes:
        source = f"{path} (recovered {rec.messages} messages of a file cut short: {rec.notes[0]})"
    start, stop = 0, n
    if armed_only:
        armed = cols["armed"]
        if not armed.any():
            raise FitError(
                "armed",
                f"0 of {armed.size} samples",
                "armed samples (a flight, not the vehicle on the ground)",
            )
        edges = np.flatnonzero(np.diff(np.concatenate([[0], armed.astype(int), [0]])))
        starts, stops = edges[::2], edges[1::2]
        i = int(np.argmax(stops - starts))
        start, stop = int(starts[i]), int(stops[i])
        if start > 0 or stop < n:
            source = f"{source} (armed samples {start}..{stop - 1} of {n})"
    seq = cols["seq"][start:stop]
    if seq.size and rec.dropped.size:
        inside = (rec.dropped_seq >= seq.min()) & (rec.dropped_seq <= seq.max())
        if inside.any():
            k = int(rec.dropped[np.argmax(inside)])
            raise FitError(
                f"{rec.topic}[{k}].q",
                f"{int(np.count_nonzero(inside))} message(s) of the stretch",
                f"a unit quaternion (| |q| - 1 | < {UNIT_TOL:g}) in every sample of a fit",
            )
    pick = lambda k: cols[k][start:stop]  # noqa: E731
    fl = from_arrays(
        pick("t"), pick("u"), pick("q"), pick("w"), pick("n_hat"), seq=seq, vehicle=rec.vehicle, source=source
    )
    model, note = vehicle_model(rec.gains, pick("gains_id") if "gains_id" in cols else ())
    return dataclasses.replace(fl, model_params=model, model_note=note)
