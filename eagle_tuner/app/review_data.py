"""What the Review tab shows of a recording, as arrays, and the windows its charts send (pure).

A `Track` is one recording (an imported EAGLE .dat, an MCAP file, or the live telemetry so far)
with everything the tab needs precomputed once, so that a scrub only slices: t (N,) s on the
recording's own clock, q and q_ref (N, 4) (w, x, y, z), their roll/pitch/yaw in deg, w (N, 3)
rad/s, u (N, 3) the applied attitude inputs (-), n_hat (N, 3) the observer's motor-speed
deviations (rps), motors (N, 4) the motor commands (PWM duty 0..1) where the recording has them
(else None), armed (N,) and the flights: armed stretches as [start, stop) index pairs.

`LiveBuffer` collects a vehicle's telemetry while it arrives (it is attached to the link's feed
like an MCAP recorder: the feed's pump calls `write_telemetry`), bounded to `LIVE_MAX_S`.

`chart_window` is what a chart receives for a cursor time: the samples within +-half of it, every
k-th by absolute index (so that points do not shimmer as the window moves), at most `points` per
series, x in s relative to the cursor (the chart's x range never changes while scrubbing, so the
browser never rebuilds it), and two rows at x = 0 that draw the cursor as a vertical line.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np

from ..core import quaternion as quat
from ..core.vehicle_loop import LOOP_HZ

if TYPE_CHECKING:
    import numpy.typing as npt

    from ..protocol.messages import Telemetry
    from ..review.flight import FlightLog, FlightSpan

__all__ = [
    "Track",
    "LiveBuffer",
    "chart_window",
    "window_stride",
    "flights_of",
    "LIVE_MAX_S",
]

#: The live buffer keeps at most this much telemetry (10 min at 238 Hz: about 140k samples,
#: 30 MB of arrays); older samples are dropped, oldest first, a tenth at a time.
LIVE_MAX_S = 600.0


def flights_of(
    t: np.ndarray, armed: np.ndarray, motors: np.ndarray | None = None
) -> tuple[tuple[int, int], ...]:
    """The flights as eagle_tuner.review finds them (armed stretches of at least its MIN_FLIGHT_S
    that reach flight throttle), as [start, stop) index pairs: one definition for page and CLI."""
    # lazy: eagle_tuner.review costs ~0.5 s after the app's first tab (-X importtime, 2026-12-15);
    # this module is loaded with every page, the review package once a flight is reviewed
    from ..review import find_flights

    return tuple(
        (f.start, f.stop) for f in find_flights(np.asarray(t), np.asarray(armed, dtype=bool), motors)
    )


def _deg(q: np.ndarray) -> np.ndarray:
    return np.degrees(quat.to_rpy(np.asarray(q, dtype=float))) if len(q) else np.zeros((0, 3))


@dataclass(frozen=True, eq=False)
class Track:
    """One recording, ready to scrub (see the module doc for the fields and their units)."""

    name: str
    t: np.ndarray
    q: np.ndarray
    q_ref: np.ndarray
    rpy_deg: np.ndarray
    ref_deg: np.ndarray
    w: np.ndarray
    u: np.ndarray
    n_hat: np.ndarray
    motors: np.ndarray | None
    armed: np.ndarray
    flights: tuple[tuple[int, int], ...]
    source: object = None  #: what the track was made from (eagle_tuner.review.Flight), for the what-if

    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def dt(self) -> float:
        """Median sample spacing, s (29 ms in the EAGLE logs, 1/238 s in the link's recordings)."""
        return float(np.median(np.diff(self.t))) if len(self) > 1 else 1.0

    def index_at(self, t: float) -> int:
        """The newest sample at or before t (clamped to the recording)."""
        i = int(np.searchsorted(self.t, t, side="right")) - 1
        return min(max(i, 0), len(self) - 1)

    def span(self, flight: int | None) -> tuple[float, float]:
        """(first, last) time in s of flight `flight` (index into flights), or of the whole recording."""
        if flight is None or not (0 <= flight < len(self.flights)):
            return float(self.t[0]), float(self.t[-1])
        a, b = self.flights[flight]
        return float(self.t[a]), float(self.t[b - 1])

    @classmethod
    def from_arrays(
        cls,
        name: str,
        *,
        t: npt.ArrayLike,
        q: npt.ArrayLike,
        q_ref: npt.ArrayLike,
        w: npt.ArrayLike,
        u: npt.ArrayLike,
        n_hat: npt.ArrayLike,
        armed: npt.ArrayLike,
        motors: npt.ArrayLike | None = None,
        flights: Iterable[tuple[int, int]] | None = None,
        source: object = None,
        rpy_deg: npt.ArrayLike | None = None,
        ref_deg: npt.ArrayLike | None = None,
    ) -> Track:
        """Validated arrays (shapes of the module doc); rpy_deg/ref_deg when already computed."""
        t = np.asarray(t, dtype=float)
        n = t.size
        if n < 2:
            raise ValueError(f"{name}: t has {n} samples: expected at least 2 to review")
        if np.any(np.diff(t) < 0):
            k = int(np.flatnonzero(np.diff(t) < 0)[0]) + 1
            raise ValueError(f"{name}: t[{k}] = {t[k]:.6g} s runs backwards: expected time increasing")

        def arr(field: str, v: npt.ArrayLike, cols: int) -> np.ndarray:
            a = np.asarray(v, dtype=float)
            if a.shape != (n, cols):
                raise ValueError(f"{name}: {field} has shape {a.shape}: expected ({n}, {cols})")
            return a

        q, q_ref = arr("q", q, 4), arr("q_ref", q_ref, 4)
        armed = np.asarray(armed, dtype=bool).reshape(n)
        m = None if motors is None else arr("motors", motors, 4)
        if flights is None:
            flights = flights_of(t, armed, m)
        return cls(
            name=name,
            t=t,
            q=q,
            q_ref=q_ref,
            rpy_deg=_deg(q) if rpy_deg is None else arr("rpy_deg", rpy_deg, 3),
            ref_deg=_deg(q_ref) if ref_deg is None else arr("ref_deg", ref_deg, 3),
            w=arr("w", w, 3),
            u=arr("u", u, 3),
            n_hat=arr("n_hat", n_hat, 3),
            motors=m,
            armed=armed,
            flights=tuple((int(a), int(b)) for a, b in flights),
            source=source,
        )

    @classmethod
    def from_flight(cls, flight: FlightLog, name: str) -> Track:
        """From an `eagle_tuner.review.Flight` (h4-review's loaders: .dat and MCAP)."""
        flights = getattr(flight, "flights", None)
        if flights is not None:
            flights = [_pair(f) for f in flights]
        motors = getattr(flight, "motors", None)
        if motors is not None and np.asarray(motors).size == 0:
            motors = None
        return cls.from_arrays(
            name,
            t=flight.t,
            q=flight.q,
            q_ref=flight.q_ref,
            w=flight.w,
            u=flight.u,
            n_hat=flight.n_hat,
            armed=flight.armed,
            motors=motors,
            flights=flights,
            source=flight,
        )


def _pair(f: FlightSpan | tuple[int, int]) -> tuple[int, int]:
    if hasattr(f, "start") and hasattr(f, "stop"):
        span = cast("FlightSpan", f)  # mypy does not narrow by hasattr
        return int(span.start), int(span.stop)
    a, b = cast("tuple[int, int]", f)
    return int(a), int(b)


def window_stride(dt: float, half_s: float, points: int) -> int:
    """Every how many samples a window of +-half_s keeps at most `points` (stable per recording)."""
    return max(1, math.ceil(2.0 * half_s / max(dt, 1e-6) / max(points, 2) - 1e-9))  # 200/50 is 4, not 5


def chart_window(
    t: np.ndarray,
    series: list[np.ndarray],
    t_cursor: float,
    half_s: float,
    stride: int,
    y_range: tuple[float, float],
) -> list[np.ndarray]:
    """Columns for one uPlot chart: x (s, relative to the cursor), each of `series` ((N,) arrays on t),
    and last the cursor series (NaN except two rows at x = 0 spanning y_range: a vertical line).

    Inside the window every `stride`-th sample by absolute index is kept; two rows at x = 0 carry
    the series' values interpolated at the cursor, so the lines pass through it unbroken.
    """
    lo = int(np.searchsorted(t, t_cursor - half_s, side="left"))
    hi = int(np.searchsorted(t, t_cursor + half_s, side="right"))
    first = lo + (-lo) % stride
    idx = np.arange(first, hi, stride)
    x = t[idx] - t_cursor
    p = int(np.searchsorted(x, 0.0, side="left"))
    xs = np.concatenate((x[:p], [0.0, 0.0], x[p:]))
    # The cursor's value: linear between its two neighbours (np.interp would copy whole columns).
    j = min(max(int(np.searchsorted(t, t_cursor, side="right")), 1), len(t) - 1) if len(t) > 1 else 0
    i = max(j - 1, 0)
    f = 0.0 if t[j] == t[i] else min(max((t_cursor - t[i]) / (t[j] - t[i]), 0.0), 1.0)
    cols = [xs]
    for s in series:
        v = s[idx]
        c = float(s[i] + f * (s[j] - s[i]))
        cols.append(np.concatenate((v[:p], [c, c], v[p:])))
    cur = np.full(xs.size, np.nan)
    cur[p], cur[p + 1] = y_range
    cols.append(cur)
    return cols


class LiveBuffer:
    """A vehicle's telemetry as it arrives, for live review: `write_telemetry` from the link's pump
    thread (it is added to the feed's recorders), `track()` from a tab's thread.

    Keeps at most `max_s` of samples at the expected rate `fs`; when full, the oldest tenth is
    dropped (a copy of the rest), so an append stays O(1) on average.
    """

    def __init__(self, vehicle: str, *, fs: float = LOOP_HZ, max_s: float = LIVE_MAX_S):
        self.vehicle = vehicle
        self.capacity = max(16, int(max_s * fs))
        self._lock = threading.Lock()
        self._n = 0
        self._cols = {
            "t": np.zeros(self.capacity),
            "q": np.zeros((self.capacity, 4)),
            "q_ref": np.zeros((self.capacity, 4)),
            "w": np.zeros((self.capacity, 3)),
            "u": np.zeros((self.capacity, 3)),
            "n_hat": np.zeros((self.capacity, 3)),
            "armed": np.zeros(self.capacity, dtype=bool),
            "rpy_deg": np.zeros((self.capacity, 3)),
            "ref_deg": np.zeros((self.capacity, 3)),
        }
        self._angles = 0  # rows whose rpy_deg/ref_deg are computed (by track(), not the pump)
        self.dropped = 0  #: samples dropped for the bound
        self.messages = 0  #: samples received (the feed's recorder interface)

    def __len__(self) -> int:
        return self._n

    def write_telemetry(self, tm: Telemetry) -> None:
        """One `protocol.messages.Telemetry` (called by the feed's pump; quick). A sample out of time
        order or whose q is not a unit quaternion is skipped: the review's time must increase."""
        with self._lock:
            c, n = self._cols, self._n
            if n and not tm.t >= c["t"][n - 1]:
                return
            if not abs(math.sqrt(sum(x * x for x in tm.q)) - 1.0) < 1e-3:
                return  # not a rotation: not a sample (as eagle_tuner.review's loaders do)
            if n == self.capacity:
                cut = self.capacity // 10
                for a in c.values():
                    a[: n - cut] = a[cut:n]
                n -= cut
                self.dropped += cut
                self._angles = max(0, self._angles - cut)
            c["t"][n] = tm.t
            c["q"][n] = tm.q
            c["q_ref"][n] = tm.q_ref
            c["w"][n] = tm.w
            c["u"][n] = tm.u
            c["n_hat"][n] = tm.n_hat
            c["armed"][n] = bool(tm.armed)
            self._n = n + 1
            self.messages += 1

    def arrays(self) -> dict[str, np.ndarray]:
        """A copy of what arrived so far, with the angles of the new rows computed (once each)."""
        with self._lock:
            c, n, k = self._cols, self._n, self._angles
            if k < n:
                c["rpy_deg"][k:n] = _deg(c["q"][k:n])
                c["ref_deg"][k:n] = _deg(c["q_ref"][k:n])
                self._angles = n
            return {key: v[:n].copy() for key, v in c.items()}

    def track(self) -> Track | None:
        """The telemetry so far as a Track (None before two samples)."""
        a = self.arrays()
        if a["t"].size < 2:
            return None
        # lazy: eagle_tuner.review, ~0.5 s (see flights_of)
        from ..review import FlightError, from_arrays

        try:
            log = from_arrays(
                a["t"],
                a["q"],
                a["w"],
                a["u"],
                a["n_hat"],
                a["q_ref"],
                a["armed"],
                vehicle=self.vehicle,
                source="live",
            )
        except FlightError:
            log = None  # a non-finite number: the page still replays, the what-if refuses
        return Track.from_arrays(f"live: {self.vehicle}", **a, source=log)
