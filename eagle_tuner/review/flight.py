"""A recorded flight as arrays: the original EAGLE firmware's binary log or the project's MCAP.

`FlightLog` holds the samples of one vehicle, in time order, that carry a rotation (unit measured
quaternion), with their flights (`FlightSpan`: armed stretches). Both loaders give the same API:

- `load_dat(path_or_bytes)`: the original firmware's log, a flat array of 208-byte records (52
  little-endian four-byte words, ``../shared/flights/README.md``; `RECORD_DTYPE` names every field).
  A record becomes a sample when its measured quaternion is a rotation (| |q| - 1 | < 1e-3) and its
  numbers are finite; the others are counted in `FlightLog.skipped` with the reason. The file is
  refused (`FlightError`, naming the record) when its size is not a multiple of 208 bytes, when a
  frametime is not finite or outside the vehicle clock's range (`protocol.messages.T_RANGE`), or
  when frametime runs backwards.
- `load_mcap(path_or_bytes)`: ``eagle.telemetry/1`` messages (docs/protocol.md) on
  ``<prefix>/<vehicle>/telemetry``, as the link's recorder and ``eagle-tuner import`` write them,
  read by the protocol's one reader of recordings (`eagle_tuner.protocol.recording`, the fit's too);
  motor commands from ``<prefix>/<vehicle>/eagle_log`` when the recording was imported from a log.
- `load(path_or_bytes)`: either, by the MCAP magic bytes.
- `from_arrays(...)`: plain arrays (a live recording as it grows).

Armed: in a log, the attitude loop running (some u != 0; the firmware holds u = 0 on the ground
with the motors off); in telemetry, the message's ``armed``. A flight is an armed stretch of at
least `MIN_FLIGHT_S` that, when motor commands are known, reaches flight throttle (a motor command
>= `FLIGHT_MOTOR`): spinning the props up on the ground is not a flight. Its airborne part
(`FlightSpan.air_start`, `air_stop`) runs from the first to the last sample whose mean motor
command is at least `AIRBORNE_SHARE` of the flight's median (about the hover throttle): the pilot's
throttle ramp on the ground before lift-off (6-13 s in the shared logs) and the landing are left
out. Without motor commands the whole flight counts as airborne.

Frame changes (`frame_jumps`, `without_frame_jumps`): some firmware revisions rotate the logged
attitude and reference together by a yaw offset (eagle3.dat: 12 jumps of 17 deg); between two
records the measured attitude then turns by more than the gyro says. The tracking error does not
change (q_ref* (x) q is the same in both frames), but a simulator flying the logged reference would
see a 17 deg step; `without_frame_jumps` undoes them.
"""

from __future__ import annotations

import dataclasses
import io
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np
import numpy.typing as npt

from ..core import quaternion as quat
from ..core.errors import FieldError, cut
from ..core.vehicle_loop import LOOP_HZ
from ..protocol.messages import T_RANGE, MessageError
from ..protocol.recording import MCAP_MAGIC, NOT_UNIT_REASON, UNIT_TOL, read_telemetry
from . import eagle_log
from .eagle_log import RECORD_DTYPE, RECORD_FIELDS, RECORD_SIZE

__all__ = [
    "FlightError",
    "FlightLog",
    "FlightSpan",
    "RECORD_SIZE",
    "RECORD_DTYPE",
    "RECORD_FIELDS",
    "LOOP_HZ",
    "MIN_FLIGHT_S",
    "FLIGHT_MOTOR",
    "UNIT_TOL",
    "read_records",
    "load_dat",
    "load_mcap",
    "load",
    "from_arrays",
    "find_flights",
    "frame_jumps",
    "without_frame_jumps",
    "AIRBORNE_SHARE",
    "FRAME_JUMP_DEG",
]

Source = str | os.PathLike | bytes | bytearray | memoryview

#: Shortest armed stretch that counts as a flight, s.
MIN_FLIGHT_S = 1.0
#: A flight reaches this motor command (PWM duty) at least once; ground spin-ups stay near 0.1.
FLIGHT_MOTOR = 0.3
#: Airborne: the mean motor command at least this share of the flight's median (module doc).
AIRBORNE_SHARE = 0.9
#: A frame change: the attitude turns between records by this much more than the gyro says, about
#: an axis within FRAME_JUMP_AXIS_DEG of the vertical (a yaw offset), deg.
FRAME_JUMP_DEG = 5.0
FRAME_JUMP_AXIS_DEG = 25.0


def _repr80(value: Any) -> str:
    """repr of a value read from a file, at most 80 characters: never echo megabytes of it."""
    try:
        text = repr(value)
    except ValueError:  # an integer too long to print
        text = f"<{type(value).__name__}>"
    return cut(text, 80)


class FlightError(FieldError, ValueError):
    """A log or recording that cannot be read: carries the field, the value and what was expected."""

    _show = staticmethod(_repr80)


@dataclass(frozen=True)
class FlightSpan:
    """One flight: samples start..stop-1 of its FlightLog, from start_s to end_s (s, the log's clock);
    airborne from sample air_start to air_stop - 1 (module doc; -1: the whole flight)."""

    index: int  #: 0-based number of the flight in its log
    start: int  #: first sample (index into the FlightLog's arrays)
    stop: int  #: one past the last sample
    start_s: float  #: t of the first sample, s
    end_s: float  #: t of the last sample, s
    air_start: int = -1  #: first airborne sample (index into the FlightLog's arrays)
    air_stop: int = -1  #: one past the last airborne sample

    def __post_init__(self) -> None:
        if self.air_start < 0:
            object.__setattr__(self, "air_start", self.start)
        if self.air_stop < 0:
            object.__setattr__(self, "air_stop", self.stop)

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    @property
    def samples(self) -> int:
        return self.stop - self.start

    def as_dict(self) -> dict:
        return {
            "index": self.index,
            "start": self.start,
            "stop": self.stop,
            "start_s": self.start_s,
            "end_s": self.end_s,
            "duration_s": self.duration_s,
            "samples": self.samples,
            "air_start": self.air_start,
            "air_stop": self.air_stop,
        }


@dataclass(frozen=True, eq=False)
class FlightLog:
    """The samples of one recorded vehicle, k = 0..N-1, in time order (read-only arrays).

    t (N,) s on the vehicle's clock (a log: seconds since the flight controller booted);
    q (N, 4) measured attitude (w, x, y, z), unit; w (N, 3) measured body rates, rad/s;
    u (N, 3) attitude control signals as applied (fractions of full throttle);
    n_hat (N, 3) the vehicle observer's motor-speed deviations, rps (the seed's model);
    q_ref (N, 4) reference attitude (w, x, y, z); armed (N,) bool (module doc);
    thrust (N,) total thrust signal (0 where the log has none); motors (N, 4) motor commands
    (PWM duty 0..1) or None when not recorded; seq (N,) int64 the control sample index at
    `fs` (a log: round((t - t[0]) * 238), so gaps of ~7 samples between records are visible).
    flights: the armed stretches (FlightSpan, module doc). record (N,) int64: the sample's record
    (a log) or message (MCAP) index in the source. records: records/messages read; skipped:
    reason -> how many records were not made samples. w_hat (N, 3): the observer's rates, rad/s,
    where the source has them (a firmware log, an MCAP imported from one), else None. gains_id
    (N,) str: the gains each sample was flown with (telemetry's gains_id; a firmware log's
    "firmware-<configuration word>", the compiled set its RC knob selected), or None.
    """

    t: np.ndarray
    q: np.ndarray
    w: np.ndarray
    u: np.ndarray
    n_hat: np.ndarray
    q_ref: np.ndarray
    armed: np.ndarray
    thrust: np.ndarray
    motors: np.ndarray | None
    seq: np.ndarray
    flights: tuple[FlightSpan, ...] = ()
    vehicle: str = ""
    source: str = ""
    fs: float = LOOP_HZ
    record: np.ndarray | None = None
    records: int = 0
    skipped: Mapping[str, int] = field(default_factory=dict)
    #: (N,) the id of the GainSet that produced each sample (a recording of the link), else None
    gains_id: np.ndarray | None = None
    #: the raw ``gains/active`` payloads of the recording (the sets the vehicle announced)
    gainsets: tuple[bytes, ...] = ()
    w_hat: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def span_s(self) -> float:
        """Time from the first to the last sample, s."""
        return float(self.t[-1] - self.t[0]) if len(self) else 0.0

    @property
    def median_step_s(self) -> float:
        """Median time between samples, s (a log: ~29 ms, one record per ~7 control samples)."""
        return float(np.median(np.diff(self.t))) if len(self) > 1 else 0.0

    def slice(self, start: int, stop: int) -> FlightLog:
        """Samples start..stop-1 as a FlightLog of their own (flights found again)."""
        n = len(self)
        start, stop, _ = slice(start, stop).indices(n)
        return _make(
            t=self.t[start:stop],
            q=self.q[start:stop],
            w=self.w[start:stop],
            u=self.u[start:stop],
            n_hat=self.n_hat[start:stop],
            q_ref=self.q_ref[start:stop],
            armed=self.armed[start:stop],
            thrust=self.thrust[start:stop],
            motors=None if self.motors is None else self.motors[start:stop],
            seq=self.seq[start:stop],
            record=None if self.record is None else self.record[start:stop],
            w_hat=None if self.w_hat is None else self.w_hat[start:stop],
            gains_id=None if self.gains_id is None else self.gains_id[start:stop],
            vehicle=self.vehicle,
            source=self.source,
            fs=self.fs,
            records=stop - start,
            skipped={},
            gainsets=self.gainsets,
        )

    def flight(self, index: int) -> FlightLog:
        """The samples of flight `index` (0-based), FlightError if there is no such flight."""
        if (
            isinstance(index, bool)
            or not isinstance(index, (int, np.integer))
            or not (0 <= index < len(self.flights))
        ):
            raise FlightError(
                "flight",
                index,
                f"a flight number in 0..{len(self.flights) - 1}"
                if self.flights
                else "a log with a flight (none found: no armed stretch reaches flight throttle)",
            )
        f = self.flights[int(index)]
        return self.slice(f.start, f.stop)

    def summary(self) -> dict:
        """JSON-ready description: vehicle, source, samples, records, skipped, span, flights."""
        return {
            "vehicle": self.vehicle,
            "source": self.source,
            "samples": len(self),
            "records": self.records,
            "skipped": dict(self.skipped),
            "start_s": float(self.t[0]) if len(self) else None,
            "end_s": float(self.t[-1]) if len(self) else None,
            "span_s": self.span_s,
            "median_step_s": self.median_step_s,
            "motors": self.motors is not None,
            "flights": [f.as_dict() for f in self.flights],
        }


def find_flights(
    t: np.ndarray, armed: np.ndarray, motors: np.ndarray | None = None
) -> tuple[FlightSpan, ...]:
    """The flights of the module doc: armed stretches >= MIN_FLIGHT_S reaching FLIGHT_MOTOR, with
    their airborne parts when the motor commands are known."""
    a = np.asarray(armed, dtype=bool)
    if a.size == 0:
        return ()
    edges = np.flatnonzero(np.diff(np.concatenate([[0], a.astype(np.int8), [0]])))
    out: list[FlightSpan] = []
    for s, e in zip(edges[::2], edges[1::2]):
        s, e = int(s), int(e)
        if t[e - 1] - t[s] < MIN_FLIGHT_S:
            continue
        if motors is not None and not np.max(motors[s:e]) >= FLIGHT_MOTOR:
            continue
        up, down = (s, e) if motors is None else _airborne(np.asarray(motors[s:e]), s)
        out.append(FlightSpan(len(out), s, e, float(t[s]), float(t[e - 1]), up, down))
    return tuple(out)


def _airborne(motors: np.ndarray, offset: int) -> tuple[int, int]:
    """[first, last + 1) of the samples at AIRBORNE_SHARE of the median mean motor command."""
    level = np.mean(motors, axis=1)
    up = np.flatnonzero(level >= AIRBORNE_SHARE * float(np.median(level)))
    if up.size == 0:
        return offset, offset + motors.shape[0]
    return offset + int(up[0]), offset + int(up[-1]) + 1


def frame_jumps(t: np.ndarray, q: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(k (J,), D (J, 4)): the records k whose attitude q[k] differs from q[k-1] turned by the gyro
    (the mean of w[k-1] and w[k] over the step) by a rotation D (world frame, (w, x, y, z)) of more
    than FRAME_JUMP_DEG about a near-vertical axis (module doc). q (N, 4) unit, w (N, 3) rad/s."""
    q = np.asarray(q, dtype=float)
    if q.shape[0] < 2:
        return np.zeros(0, np.int64), np.zeros((0, 4))
    dt = np.diff(np.asarray(t, dtype=float))
    v = 0.5 * (w[1:] + w[:-1]) * dt[:, None]
    ang = np.sqrt(np.einsum("ij,ij->i", v, v))
    half = 0.5 * ang
    scale = np.where(ang > 1e-12, np.sin(half) / np.where(ang > 1e-12, ang, 1.0), 0.5)
    delta = np.column_stack([np.cos(half), v * scale[:, None]])
    D = quat.multiply(q[1:], quat.conjugate(quat.multiply(q[:-1], delta)))
    D = np.where(D[:, :1] < 0, -D, D)
    vn = np.sqrt(np.einsum("ij,ij->i", D[:, 1:], D[:, 1:]))
    turned = 2.0 * np.degrees(np.arctan2(vn, D[:, 0]))
    vertical = np.abs(D[:, 3]) >= math.cos(math.radians(FRAME_JUMP_AXIS_DEG)) * vn
    k = np.flatnonzero((turned > FRAME_JUMP_DEG) & vertical)
    return (k + 1).astype(np.int64), D[k]


def without_frame_jumps(log: FlightLog) -> tuple[FlightLog, int]:
    """(log with its frame changes undone, how many): q and q_ref of every record after a jump
    rotated back by the jumps so far (module doc); the same log when there is none."""
    k, D = frame_jumps(log.t, log.q, log.w)
    if k.size == 0:
        return log, 0
    R = np.tile(quat.IDENTITY, (len(log), 1)).astype(float)
    acc = np.array(quat.IDENTITY, dtype=float)
    bounds = list(k) + [len(log)]
    for j in range(k.size):
        acc = quat.multiply(D[j], acc)
        R[bounds[j] : bounds[j + 1]] = acc
    inv = quat.conjugate(R)
    fixed = dataclasses.replace(
        log,
        q=_ro(quat.normalise(quat.multiply(inv, log.q))),
        q_ref=_ro(quat.multiply(inv, log.q_ref)),
    )
    return fixed, int(k.size)


def _ro(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _make(**kw: Any) -> FlightLog:
    arrays = (
        "t",
        "q",
        "w",
        "u",
        "n_hat",
        "q_ref",
        "armed",
        "thrust",
        "motors",
        "seq",
        "record",
        "w_hat",
        "gains_id",
    )
    for k in arrays:
        if kw.get(k) is not None:
            kw[k] = _ro(np.ascontiguousarray(kw[k]))
    kw["flights"] = find_flights(kw["t"], kw["armed"], kw.get("motors"))
    return FlightLog(**kw)


# -- plain arrays ------------------------------------------------------------------------------------


def _array(
    name: str, value: npt.ArrayLike, cols: int | None, n: int | None, dtype: npt.DTypeLike = float
) -> np.ndarray:
    try:
        a = np.array(value, dtype=dtype)
    except (TypeError, ValueError):
        raise FlightError(name, type(value).__name__, "an array of numbers") from None
    want = (n,) if cols is None else (n, cols)
    if (
        a.ndim != len(want)
        or (cols is not None and a.shape[1] != cols)
        or (n is not None and a.shape[0] != n)
    ):
        shape = "(N,)" if cols is None else f"(N, {cols})"
        raise FlightError(f"{name}.shape", list(a.shape), f"{shape} with N = len(t)")
    if dtype is float:
        bad = ~np.isfinite(a)
        if bad.any():
            k = int(np.argwhere(bad)[0][0])
            raise FlightError(f"{name}[{k}]", a[k].tolist(), "finite numbers")
    return a


def from_arrays(
    t: npt.ArrayLike,
    q: npt.ArrayLike,
    w: npt.ArrayLike,
    u: npt.ArrayLike,
    n_hat: npt.ArrayLike,
    q_ref: npt.ArrayLike,
    armed: npt.ArrayLike,
    *,
    thrust: npt.ArrayLike | None = None,
    motors: npt.ArrayLike | None = None,
    seq: npt.ArrayLike | None = None,
    fs: float = LOOP_HZ,
    vehicle: str = "",
    source: str = "arrays",
    gains_id: Iterable[Any] | None = None,
) -> FlightLog:
    """A FlightLog from plain arrays (shapes and units as FlightLog's), validated.

    t must not decrease; q must be unit (| |q| - 1 | < UNIT_TOL) and finite; seq defaults to
    round((t - t[0]) fs). FlightError names the first offending field and sample.
    """
    t = _array("t", t, None, None)
    n = t.size
    q = _array("q", q, 4, n)
    w, u, n_hat = (_array(k, v, 3, n) for k, v in (("w", w), ("u", u), ("n_hat", n_hat)))
    q_ref = _array("q_ref", q_ref, 4, n)
    armed_a = _array("armed", armed, None, n, dtype=bool)
    thrust_a = np.zeros(n) if thrust is None else _array("thrust", thrust, None, n)
    motors_a = None if motors is None else _array("motors", motors, 4, n)
    _check_range("t", t)
    dt = np.diff(t)
    if np.any(dt < 0):
        k = int(np.argmax(dt < 0)) + 1
        raise FlightError(f"t[{k}]", float(t[k]), f"times not decreasing (t[{k - 1}] = {float(t[k - 1])!r})")
    off = np.abs(np.linalg.norm(q, axis=1) - 1.0) >= UNIT_TOL
    if off.any():
        k = int(np.argmax(off))
        raise FlightError(f"q[{k}]", q[k].tolist(), f"a unit quaternion (| |q| - 1 | < {UNIT_TOL:g})")
    if seq is None:
        seq_a = np.round((t - t[0]) * fs).astype(np.int64) if n else np.zeros(0, np.int64)
    else:
        seq_a = _array("seq", seq, None, n, dtype=np.int64)
    return _make(
        t=t,
        q=q,
        w=w,
        u=u,
        n_hat=n_hat,
        q_ref=q_ref,
        armed=armed_a,
        thrust=thrust_a,
        motors=motors_a,
        seq=seq_a,
        record=np.arange(n, dtype=np.int64),
        gains_id=None if gains_id is None else _gains_ids(gains_id, n),
        vehicle=vehicle,
        source=source,
        fs=float(fs),
        records=n,
        skipped={},
    )


# -- the firmware's binary log ------------------------------------------------------------------------


def _read_bytes(src: Source, what: str) -> tuple[bytes | memoryview, str]:
    if isinstance(src, (bytes, bytearray, memoryview)):
        return memoryview(src).cast("B"), f"<{len(src)} bytes>"
    path = os.fspath(src)
    try:
        with open(path, "rb") as f:
            return f.read(), str(path)
    except OSError as e:
        raise FlightError(what, str(path), f"a readable file ({e.strerror})") from None


def read_records(src: Source) -> np.ndarray:
    """The log's records as a structured array of RECORD_DTYPE (N,) (no check beyond the size)."""
    data, name = _read_bytes(src, "log")
    size = len(data)
    if size % RECORD_SIZE:
        raise FlightError(
            "log size",
            f"{size} bytes" + ("" if name.startswith("<") else f" ({name})"),
            f"a multiple of {RECORD_SIZE} bytes (whole records; {size // RECORD_SIZE} records and "
            f"{size % RECORD_SIZE} bytes left over: a truncated or different file)",
        )
    return np.frombuffer(data, dtype=RECORD_DTYPE)


def check_time(frametime: np.ndarray) -> None:
    """Refuse a non-finite frametime or one that runs backwards, naming the record (FlightError)."""
    t = np.asarray(frametime, dtype=np.float64)
    bad = ~np.isfinite(t)
    if bad.any():
        k = int(np.argmax(bad))
        raise FlightError(f"record {k} frametime", float(t[k]), "a finite time in s (a float32 word)")
    _check_range("frametime", t, record=True)
    back = np.diff(t) < 0
    if back.any():
        k = int(np.argmax(back)) + 1
        raise FlightError(
            f"record {k} frametime",
            _f32(t[k]),
            f">= {_f32(t[k - 1])!r} s of record {k - 1} (frametime running forwards; byte offset "
            f"{k * RECORD_SIZE})",
        )


def _check_range(name: str, t: np.ndarray, *, record: bool = False) -> None:
    """Refuse a time outside the protocol's range of a vehicle's clock (protocol.messages.T_RANGE:
    a t of 3e38 s, which a float32 word holds, overflowed the review's arithmetic)."""
    out = (t < T_RANGE[0]) | (t > T_RANGE[1])
    if out.any():
        k = int(np.argmax(out))
        raise FlightError(
            f"record {k} {name}" if record else f"{name}[{k}]",
            float(t[k]),
            f"a time in s in [{T_RANGE[0]:g}, {T_RANGE[1]:g}] (the vehicle's clock, docs/protocol.md)",
        )


def _f32(x: float) -> float:
    """A float32 word as the shortest decimal that reads back to it (4.36, not 4.360000133514404)."""
    return float(np.format_float_positional(np.float32(x), unique=True, trim="-"))


def record_validity(rec: np.ndarray) -> tuple[np.ndarray, dict[str, int]]:
    """(valid (N,) bool, reason -> count) for records that become samples (module doc)."""
    q = rec["q"].astype(np.float64)
    nq = np.sqrt(np.einsum("ij,ij->i", q, q))
    zero = nq == 0.0
    off = ~zero & ~(np.abs(nq - 1.0) < UNIT_TOL)  # NaN compares False: counted as not unit
    finite = np.ones(rec.size, dtype=bool)
    for name in ("q_ref", "w", "u", "n_hat", "motors", "thrust"):
        v = rec[name]
        finite &= np.isfinite(v).all(axis=1) if v.ndim == 2 else np.isfinite(v)
    t = rec["frametime"].astype(np.float64)
    repeat = np.zeros(rec.size, dtype=bool)
    repeat[1:] = t[1:] == t[:-1]
    valid = ~zero & ~off & finite & ~repeat
    skipped: dict[str, int] = {}
    for reason, mask in (
        ("q = (0, 0, 0, 0): IMU not ready", zero),
        (NOT_UNIT_REASON, off),
        ("non-finite q_ref, w, u, n_hat, motors or thrust", ~zero & ~off & ~finite),
        ("same frametime as the record before", ~zero & ~off & finite & repeat),
    ):
        c = int(np.count_nonzero(mask))
        if c:
            skipped[reason] = c
    return valid, skipped


def load_dat(src: Source, *, vehicle: str | None = None) -> FlightLog:
    """A FlightLog from the original firmware's binary log (module doc); vehicle defaults to the stem."""
    rec = read_records(src)
    name = "" if isinstance(src, (bytes, bytearray, memoryview)) else os.fspath(src)
    if vehicle is None:
        vehicle = os.path.splitext(os.path.basename(name))[0] if name else "eagle"
    if rec.size == 0:
        raise FlightError("log", name or "<0 bytes>", "at least one record")
    check_time(rec["frametime"])
    return log_from_records(rec, vehicle=vehicle, source=name or f"<{rec.size * RECORD_SIZE} bytes>")


def log_from_records(rec: np.ndarray, *, vehicle: str, source: str) -> FlightLog:
    """The FlightLog of time-checked records (module doc): the samples load_dat and the import share."""
    valid, skipped = record_validity(rec)
    idx = np.flatnonzero(valid)
    r = rec[idx]
    f64 = lambda k: r[k].astype(np.float64)  # noqa: E731
    t = f64("frametime")
    u = f64("u")
    seq = np.round((t - t[0]) * LOOP_HZ).astype(np.int64) if t.size else np.zeros(0, np.int64)
    return _make(
        t=t,
        q=f64("q"),
        w=f64("w"),
        u=u,
        n_hat=f64("n_hat"),
        q_ref=f64("q_ref"),
        armed=np.any(u != 0.0, axis=1),
        thrust=f64("thrust"),
        motors=f64("motors"),
        w_hat=f64("w_hat"),
        gains_id=firmware_gains_ids(r["configuration"]),
        seq=seq,
        record=idx.astype(np.int64),
        vehicle=vehicle,
        source=source,
        fs=LOOP_HZ,
        records=int(rec.size),
        skipped=skipped,
    )


# -- the project's MCAP -------------------------------------------------------------------------------

#: What the review reads of each ``eagle.telemetry/1`` message (protocol.messages checks each by its rule).
_TELEMETRY_KEYS = ("seq", "t", "q", "w", "u", "n_hat", "q_ref", "armed", "thrust", "gains_id")


def load_mcap(src: Source, *, vehicle: str | None = None, prefix: str = "eagle") -> FlightLog:
    """A FlightLog from the telemetry of one vehicle in an MCAP recording (module doc).

    Read by `eagle_tuner.protocol.recording.read_telemetry` (fit's reader too): samples in time
    order (t, then seq); messages whose q is not a unit quaternion are counted in `skipped`. A
    recording still being written (no summary yet, a chunk cut off) is read up to its last complete
    record: the link's recorder finishes a chunk at least every 0.5 s, so a live recording is
    readable while it grows; the source says where a file cut short ended.
    """
    if isinstance(src, (bytes, bytearray, memoryview)):
        stream: IO[bytes] = io.BytesIO(bytes(src))
        name = f"<{len(src)} bytes>"
    else:
        name = os.fspath(src)
        try:
            stream = open(name, "rb")
        except OSError as e:
            raise FlightError("recording", name, f"a readable MCAP file ({e.strerror})") from None
    try:
        with stream:
            rec = read_telemetry(
                stream,
                name,
                vehicle=vehicle,
                prefix=prefix,
                fields=_TELEMETRY_KEYS,
                eagle_log=True,
                gains=True,
            )
    except MessageError as e:  # the reader's RecordingError, a bad vehicle name
        raise FlightError(e.field, e.value, e.expected) from None
    c = rec.columns
    n = rec.messages
    return _make(
        t=c["t"],
        q=c["q"],
        w=c["w"],
        u=c["u"],
        n_hat=c["n_hat"],
        q_ref=c["q_ref"],
        armed=c["armed"],
        thrust=c["thrust"],
        **_log_columns(list(rec.eagle_log), c["t"]),
        seq=c["seq"],
        gains_id=c["gains_id"],
        record=rec.record,
        vehicle=rec.vehicle,
        source=f"{name} (recovered {n} messages of a file cut short: {rec.notes[0]})" if rec.notes else name,
        fs=_loop_rate(c["seq"], c["t"]),
        records=n,
        skipped=dict(rec.skipped),
        gainsets=rec.gains,
    )


def firmware_gains_ids(configuration: np.ndarray) -> np.ndarray:
    """(N,) str "firmware-<word>" of a firmware log's configuration words (the import's gains_id)."""
    words, inverse = np.unique(np.asarray(configuration), return_inverse=True)
    return np.array([f"firmware-{int(w)}" for w in words], dtype=object)[inverse.reshape(-1)]


def _gains_ids(value: Iterable[Any], n: int) -> np.ndarray:
    a = np.array([str(v) for v in value], dtype=object)
    if a.shape != (n,):
        raise FlightError("gains_id", f"{a.size} values", f"one gains id per sample ({n})")
    return a


def _loop_rate(seq: np.ndarray, t: np.ndarray) -> float:
    """Control samples per second from seq against t (238 Hz when it cannot be told)."""
    if seq.size < 2 or t[-1] <= t[0] or seq[-1] <= seq[0]:
        return LOOP_HZ
    fs = float((seq[-1] - seq[0]) / (t[-1] - t[0]))
    return fs if math.isfinite(fs) and fs > 0 else LOOP_HZ


def _log_columns(raw: list[bytes] | None, t: np.ndarray) -> dict[str, np.ndarray | None]:
    """{"motors": (N, 4), "w_hat": (N, 3)} from imported eagle_log messages at the samples' times
    (each None where the messages do not give it for every sample)."""
    out: dict[str, np.ndarray | None] = {"motors": None, "w_hat": None}
    if not raw:
        return out
    try:
        rows = [eagle_log.decode(b) for b in raw]
        lt = np.array([r["frametime"] for r in rows], dtype=float)
    except (ValueError, KeyError, TypeError):
        return out
    order = np.argsort(lt, kind="stable")
    lt = lt[order]
    i = np.clip(np.searchsorted(lt, t), 0, lt.size - 1)
    if not np.all(lt[i] == t):
        return out  # not the log these samples were imported from
    for name, cols in (("motors", 4), ("w_hat", 3)):
        try:
            v = np.array([rows[k][name] for k in order], dtype=float)
        except (ValueError, KeyError, TypeError):
            continue
        if v.ndim == 2 and v.shape[1] == cols and np.all(np.isfinite(v[i])):
            out[name] = v[i]
    return out


def load(src: Source, *, vehicle: str | None = None, prefix: str = "eagle") -> FlightLog:
    """load_mcap for an MCAP recording (by its magic bytes, or a .mcap name), else load_dat."""
    if isinstance(src, (bytes, bytearray, memoryview)):
        head = bytes(memoryview(src)[: len(MCAP_MAGIC)])
    else:
        path = os.fspath(src)
        try:
            with open(path, "rb") as f:
                head = f.read(len(MCAP_MAGIC))
        except OSError as e:
            raise FlightError("flight", str(path), f"a readable .dat or .mcap file ({e.strerror})") from None
    if head == MCAP_MAGIC:
        return load_mcap(src, vehicle=vehicle, prefix=prefix)
    return load_dat(src, vehicle=vehicle)
