"""Recorded telemetry as arrays, from plain arrays or an MCAP file of the link's recorder.

A `Flight` holds one vehicle's control samples k = 0..N-1 (docs/protocol.md, ``eagle.telemetry/1``):
t (N,) s, seq (N,), u (N, 3) the command after saturation, q (N, 4) attitude (w, x, y, z), w (N, 3)
body rates rad/s, n_hat (N, 3) the observer's motor-speed estimates rps. Every check raises
`FitError` naming the field, the value and what was expected; nothing is silently dropped:

- at least `MIN_SECONDS` of samples; finite numbers; shapes as above;
- seq increasing by exactly one (a gap means lost samples: the model's integrals would be wrong);
- t increasing, with steps within 25 % of the median step (the loop rate, fs = 1 / median step).

MCAP files (eagle_tuner/link/recorder.py): channel topic ``<prefix>/<vehicle>/telemetry``, message
encoding ``json``, one ``eagle.telemetry/1`` object per message; read with the ``mcap`` package's
stream reader, chunk by chunk, under bounds (a file is untrusted input, e.g. a page upload):

- a chunk declaring more than `MAX_CHUNK_BYTES` decompressed, or a file whose chunks add up to more
  than ``max_bytes`` (default `MAX_DECOMPRESSED_BYTES`), is refused before it is inflated; a chunk
  is inflated through a bounded stream, so one that lies about its size cannot grow past it
  (a 33 KB file that inflates to 1 GiB is refused in milliseconds);
- at most `MAX_MESSAGES` telemetry messages of at most `MAX_MESSAGE_BYTES` each;
- corrupt data (a bit-flipped chunk, deep or broken JSON, a seq that is not an integer) is a
  `FitError` naming the field; nothing raises anything else;
- a file cut short (a recorder killed with kill -9 writes no index) gives the messages before the
  cut, and `Flight.source` says so.
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import zstandard
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk

from ..protocol.messages import MessageError, decode, telemetry_fields

__all__ = [
    "FitError",
    "Flight",
    "from_arrays",
    "load_mcap",
    "MIN_SECONDS",
    "MAX_DECOMPRESSED_BYTES",
    "MAX_CHUNK_BYTES",
    "MAX_MESSAGES",
    "MAX_MESSAGE_BYTES",
    "mcap_messages",
]

#: Shortest record accepted: the motor time constant needs many input changes to be seen.
MIN_SECONDS = 5.0
#: Reading bounds (module doc). A telemetry message is ~450 bytes, so 256 MiB is ~10 h at 238 Hz;
#: the message cap (about 70 min at 238 Hz) bounds the arrays and the work of a fit.
MAX_DECOMPRESSED_BYTES = 256 << 20
MAX_CHUNK_BYTES = 32 << 20  # our recorder writes a chunk at least every 0.5 s: ~60 KB
MAX_MESSAGES = 1_000_000
MAX_MESSAGE_BYTES = 64 << 10
_INT64 = 2**63


class FitError(ValueError):
    """The data cannot give a fit: carries the field, the value and what was expected."""

    def __init__(self, field: str, value: Any, expected: str):
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f"{field} = {_shown(value)}: expected {expected}")


def _shown(value: Any, limit: int = 80) -> str:
    """A short ASCII repr that cannot fail (huge integers, deep lists, bytes from a corrupt file)."""
    if isinstance(value, (list, tuple, dict)) and len(value) > 8:
        return f"<{type(value).__name__} of {len(value)}>"
    try:
        shown = ascii(value)
    except (ValueError, RecursionError):
        shown = f"<{type(value).__name__}>"
    return shown if len(shown) <= limit else shown[: limit - 3] + "..."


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


class _Budget:
    """What a recording may still cost: decompressed bytes and messages (module doc)."""

    def __init__(self, max_bytes: int):
        self.left = max_bytes
        self.max_bytes = max_bytes


def _inflate(chunk, budget: _Budget, path: str) -> list:
    """The records of one chunk, decompressed through a bounded stream (module doc)."""
    size = chunk.uncompressed_size
    if size > MAX_CHUNK_BYTES or size > budget.left:
        raise FitError(
            "recording",
            path,
            f"an MCAP file of at most {budget.max_bytes >> 20} MiB decompressed, chunks of at most "
            f"{MAX_CHUNK_BYTES >> 20} MiB (a chunk declares {size} bytes: refused before inflating it)",
        )
    if chunk.compression == "zstd":
        try:
            with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(chunk.data)) as r:
                data = r.read(size + 1)  # never more than declared (+1 to see a lie)
        except zstandard.ZstdError as e:
            raise FitError("recording", path, f"intact zstd chunks (corrupt chunk: {str(e)[:60]})") from None
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise FitError("recording.compression", chunk.compression, "zstd or none (what eagle-tuner writes)")
    if len(data) != size:
        raise FitError("recording", path, f"chunks of their declared size ({size} bytes, got {len(data)})")
    budget.left -= size
    plain = Chunk(
        compression="",
        data=data,
        message_end_time=chunk.message_end_time,
        message_start_time=chunk.message_start_time,
        uncompressed_crc=0,
        uncompressed_size=size,
    )
    return breakup_chunk(plain)


def _records(f, path: str, budget: _Budget, notes: list[str]):
    """Every record of the file, chunks opened under the budget; a cut-short file ends with a note."""
    reader = StreamReader(f, emit_chunks=True, record_size_limit=MAX_CHUNK_BYTES + (1 << 16))
    it = iter(reader.records)
    while True:
        try:
            rec = next(it)
        except StopIteration:
            return
        except Exception as e:  # mcap raises EndOfFile, struct.error, ValueError, ... for a cut file
            notes.append(f"{type(e).__name__} at byte {f.tell()}")
            return
        if isinstance(rec, Chunk):
            yield from _inflate(rec, budget, path)
        else:
            yield rec


def mcap_messages(
    f, path: str, *, max_bytes: int = MAX_DECOMPRESSED_BYTES, notes: list[str] | None = None
) -> Iterator[tuple[Any, Any]]:
    """(channel, message) of every message of the MCAP stream `f`, read under the module's bounds.

    The one way this project reads a recording it did not write itself (fit, review, the page's
    uploads): chunks are inflated through a bounded stream, never beyond their declared size, and
    at most `max_bytes` in all; a message larger than MAX_MESSAGE_BYTES or more than MAX_MESSAGES
    messages are a FitError naming the file. A file cut short (kill -9 while recording) ends with
    a note appended to `notes` instead of an error.
    """
    budget = _Budget(max_bytes)
    notes = [] if notes is None else notes
    channels: dict[int, Channel] = {}
    count = 0
    for rec in _records(f, path, budget, notes):
        if isinstance(rec, Channel):
            channels[rec.id] = rec
            continue
        if not isinstance(rec, Message):
            continue
        channel = channels.get(rec.channel_id)
        if channel is None:
            continue
        if len(rec.data) > MAX_MESSAGE_BYTES:
            where = f"{channel.topic}[{rec.sequence}]"
            raise FitError(where, f"<{len(rec.data)} bytes>", f"at most {MAX_MESSAGE_BYTES} bytes")
        count += 1
        if count > MAX_MESSAGES:
            raise FitError("recording", path, f"at most {MAX_MESSAGES} messages")
        yield channel, rec


#: What a fit reads of each ``eagle.telemetry/1`` message (protocol.messages checks each by its rule).
_FIT_FIELDS = ("seq", "t", "u", "q", "w", "n_hat", "armed")


def _telemetry_row(data: bytes, where: str) -> dict:
    """The fields a fit uses, by the protocol's rules, or a FitError naming the message and field."""
    try:
        return telemetry_fields(decode(data, field=where, max_bytes=MAX_MESSAGE_BYTES), _FIT_FIELDS)
    except MessageError as e:
        field = where if e.field in (where, "payload") else f"{where}.{e.field}"
        raise FitError(field, e.value, e.expected) from None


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
    rows: dict[str, list[dict]] = {}
    notes: list[str] = []
    try:
        with open(path, "rb") as f:
            for channel, rec in mcap_messages(f, path, max_bytes=max_bytes, notes=notes):
                parts = channel.topic.split("/")
                if len(parts) != 3 or parts[0] != prefix or parts[2] != "telemetry":
                    continue
                if vehicle is not None and parts[1] != vehicle:
                    continue
                where = f"{channel.topic}[{rec.sequence}]"
                if channel.message_encoding != "json":
                    raise FitError(f"{channel.topic}.message_encoding", channel.message_encoding, "json")
                rows.setdefault(parts[1], []).append(_telemetry_row(rec.data, where))
    except OSError as e:
        raise FitError("recording", path, f"a readable MCAP file ({e.strerror})") from None
    except FitError:
        raise
    except Exception as e:  # anything else a corrupt file provokes: one line, never a traceback
        raise FitError("recording", path, f"an MCAP file ({type(e).__name__}: {str(e)[:80]})") from None
    if not rows:
        if notes:
            raise FitError("recording", path, f"an MCAP file ({notes[0]}, before any telemetry)")
        want = f"{prefix}/{vehicle or '<vehicle>'}/telemetry"
        raise FitError("recording", path, f"telemetry messages on {want}")
    if len(rows) > 1:
        raise FitError("vehicle", None, f"one of {sorted(rows)} (the recording has several; pick one)")
    name, msgs = next(iter(rows.items()))
    order = np.argsort(np.array([m["seq"] for m in msgs], dtype=np.int64), kind="stable")
    source = path
    if notes:
        source = f"{path} (recovered {len(msgs)} messages of a file cut short: {notes[0]})"
    if armed_only:
        armed = np.array([msgs[i]["armed"] for i in order])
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
            source = f"{source} (armed samples {starts[i]}..{stops[i] - 1} of {armed.size})"
        order = order[starts[i] : stops[i]]
    pick = lambda k: [msgs[i][k] for i in order]  # noqa: E731
    seq = np.asarray(pick("seq"), dtype=np.int64)
    return from_arrays(
        pick("t"), pick("u"), pick("q"), pick("w"), pick("n_hat"), seq=seq, vehicle=name, source=source
    )
