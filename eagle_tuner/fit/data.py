"""Recorded telemetry as arrays, from plain arrays or an MCAP file of the link's recorder.

A `Flight` holds one vehicle's control samples k = 0..N-1 (docs/protocol.md, ``eagle.telemetry/1``):
t (N,) s, seq (N,), u (N, 3) the command after saturation, q (N, 4) attitude (w, x, y, z), w (N, 3)
body rates rad/s, n_hat (N, 3) the observer's motor-speed estimates rps. Every check raises
`FitError` naming the field, the value and what was expected; nothing is silently dropped:

- at least `MIN_SECONDS` of samples; finite numbers; shapes as above;
- seq increasing by exactly one (a gap means lost samples: the model's integrals would be wrong);
- t increasing, with steps within 25 % of the median step (the loop rate, fs = 1 / median step).

MCAP files (eagle_tuner/link/recorder.py): channel topic ``<prefix>/<vehicle>/telemetry``, message
encoding ``json``, one ``eagle.telemetry/1`` object per message; read with the ``mcap`` package.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["FitError", "Flight", "from_arrays", "load_mcap", "MIN_SECONDS"]

#: Shortest record accepted: the motor time constant needs many input changes to be seen.
MIN_SECONDS = 5.0


class FitError(ValueError):
    """The data cannot give a fit: carries the field, the value and what was expected."""

    def __init__(self, field: str, value: Any, expected: str):
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f"{field} = {value!r}: expected {expected}")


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
        )


def _array(name: str, value, cols: int | None, n: int | None) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise FitError(name, type(value).__name__, "an array of numbers") from None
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


def from_arrays(t, u, q, w, n_hat, *, seq=None, vehicle: str = "", source: str = "arrays") -> Flight:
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


def load_mcap(
    path: str | os.PathLike, *, vehicle: str | None = None, prefix: str = "eagle", armed_only: bool = True
) -> Flight:
    """The telemetry of one vehicle from an MCAP recording (module doc), validated by `from_arrays`.

    armed_only: keep the longest stretch of consecutive armed samples (on the ground the motors are
    off and the model, deviations from hover, does not hold).
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    path = os.fspath(path)
    rows: dict[str, list[dict]] = {}
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            for _schema, channel, message in reader.iter_messages():
                parts = channel.topic.split("/")
                if len(parts) != 3 or parts[0] != prefix or parts[2] != "telemetry":
                    continue
                if vehicle is not None and parts[1] != vehicle:
                    continue
                if channel.message_encoding != "json":
                    raise FitError(f"{channel.topic}.message_encoding", channel.message_encoding, "json")
                try:
                    obj = json.loads(message.data)
                except (ValueError, UnicodeDecodeError):
                    raise FitError(
                        f"{channel.topic}[{message.sequence}]", message.data[:40], "a JSON object"
                    ) from None
                rows.setdefault(parts[1], []).append(obj)
    except OSError as e:
        raise FitError("recording", path, f"a readable MCAP file ({e.strerror})") from None
    except (McapError, ValueError, KeyError, EOFError) as e:
        if isinstance(e, FitError):
            raise
        raise FitError("recording", path, f"an MCAP file ({type(e).__name__}: {e})") from None
    if not rows:
        want = f"{prefix}/{vehicle or '<vehicle>'}/telemetry"
        raise FitError("recording", path, f"telemetry messages on {want}")
    if len(rows) > 1:
        raise FitError("vehicle", None, f"one of {sorted(rows)} (the recording has several; pick one)")
    name, msgs = next(iter(rows.items()))
    cols: dict[str, list] = {k: [] for k in ("seq", "t", "u", "q", "w", "n_hat")}
    for i, m in enumerate(msgs):
        if not isinstance(m, dict) or m.get("schema") != "eagle.telemetry/1":
            raise FitError(
                f"telemetry[{i}].schema", m.get("schema") if isinstance(m, dict) else m, "eagle.telemetry/1"
            )
        for k in cols:
            if k not in m:
                raise FitError(f"telemetry[{i}].{k}", None, "present (eagle.telemetry/1)")
            cols[k].append(m[k])
    order = np.argsort(np.asarray(cols["seq"], dtype=np.int64), kind="stable")
    source = path
    if armed_only:
        armed = np.array([msgs[i].get("armed") is True for i in order])
        if not armed.any():
            raise FitError(
                "armed",
                f"0 of {armed.size} samples",
                "armed samples (a flight, not the vehicle on the ground)",
            )
        edges = np.flatnonzero(np.diff(np.concatenate([[0], armed.astype(int), [0]])))
        starts, stops = edges[::2], edges[1::2]
        i = int(np.argmax(stops - starts))
        if starts[i] > 0 or stops[i] < armed.size:
            source = f"{path} (armed samples {starts[i]}..{stops[i] - 1} of {armed.size})"
        order = order[starts[i] : stops[i]]
    pick = lambda k: [cols[k][i] for i in order]  # noqa: E731
    seq = np.asarray(pick("seq"), dtype=np.int64)
    return from_arrays(
        pick("t"), pick("u"), pick("q"), pick("w"), pick("n_hat"), seq=seq, vehicle=name, source=source
    )
