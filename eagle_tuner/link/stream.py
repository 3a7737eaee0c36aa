"""TelemetryStream: one vehicle's telemetry handed from Zenoh's thread to the app through a bounded ring.

The subscriber callback (Zenoh's thread) parses, counts and appends to a `collections.deque` with
``maxlen``: O(1), never blocks, and when the consumer is slow the *oldest* samples fall out (counted
in ``overflowed``), so the newest state is always there. Consumers `drain()` or read `latest()`.

Counting, per the protocol's ``seq`` (one per control sample):
- ``lost``: seq jumped forward (seq - expected samples never arrived), by at most what the time
  since the previous sample allows (`MAX_RATE_HZ`, plus `GAP_SLACK`);
- ``restarts``: seq went backwards, jumped further forward than that (a seq no vehicle could have
  reached: a reboot that does not count from 0, or bad data, never "2.9e20 lost"), or the samples
  come under a new key (the vehicle restarted); counting continues from the new seq;
- ``bad``: payloads that are not valid telemetry (never raised into Zenoh's thread), and samples
  whose ``t`` runs ahead of the vehicle's clock so far faster than the protocol allows
  (`protocol.messages.ClockCheck`);
- ``spoofed``: samples not from the vehicle's own session (link/identity.py `SampleGate`): no
  signature by the key the vehicle announced covers them, or a replay (a seq not after the last one
  believed). They are dropped: never in the ring, never ``latest()``;
- ``unverified``: samples that could not be judged: two sessions announced different keys
  (``identity == "conflict"``), or more arrived before a key was known than the gate keeps.
``identity`` is ``"verified"``, ``"ended"`` (the vehicle's liveliness token left; its key still
covers its last samples), ``"unsigned"`` (the vehicle announces no key: a base-protocol vehicle;
samples are believed as before and the page says they cannot be told from forgeries),
``"conflict"`` or ``"unknown"`` (samples are kept, bounded, until the key is known).
Signed telemetry comes in batches (one signature per 8 samples or 20 ms), so a sample is believed
up to about 20 ms (+ one sample period) after it arrived: ``hold_p99``. ``latency`` stays
publication to arrival (the transport), as before.
Rate is measured over the last ``rate_window`` s of arrivals; latency is recv - stamp (the
vehicle's wall clock at publication, an extension of this project), kept for the last
``latency_window`` samples.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..protocol.messages import ClockCheck, Telemetry, parse_telemetry
from .identity import SampleGate, Verifier, attachment_bytes, sender_of

if TYPE_CHECKING:
    import zenoh

__all__ = ["TelemetryStream", "StreamStats", "MAX_RATE_HZ", "GAP_SLACK"]

MAX_RATE_HZ = 1000.0  #: fastest control loop a gap is counted for (EAGLE's is 238 Hz)
GAP_SLACK = 1000  #: samples a gap may exceed MAX_RATE_HZ x the time since the previous sample by


@dataclass(frozen=True)
class StreamStats:
    received: int
    lost: int
    restarts: int
    bad: int
    overflowed: int
    last_seq: int | None
    rate_hz: float
    latency_p50: float | None  #: s
    latency_p99: float | None  #: s
    spoofed: int = 0  #: samples dropped as not from the vehicle's session (module doc)
    unverified: int = 0  #: samples dropped while the vehicle's key was unknown or contested
    identity: str = "unknown"  #: "verified", "ended", "unsigned", "conflict" or "unknown"
    hold_p99: float | None = None  #: s, arrival to believed (waiting for the signature covering it)

    @property
    def identity_note(self) -> str:
        """One line for a page or a CLI: empty when all is well, else what is wrong with the sender."""
        parts = []
        if self.spoofed:
            parts.append(f"{self.spoofed} spoofed message(s) dropped (not from the vehicle's session)")
        if self.identity == "conflict":
            parts.append("two sessions claim this vehicle's name: no telemetry believed")
        elif self.identity == "unsigned":
            parts.append("telemetry unsigned: forgeries cannot be told apart")
        return "; ".join(parts)


class TelemetryStream:
    """Created by `TunerClient.subscribe_telemetry`; see the module doc. Close it when done."""

    def __init__(
        self, name: str, *, capacity: int = 4096, rate_window: float = 1.0, latency_window: int = 4096
    ):
        if isinstance(capacity, bool) or not isinstance(capacity, int) or not 1 <= capacity <= 10_000_000:
            raise ValueError(f"capacity = {capacity!r}: expected an integer in [1, 10000000]")
        self.name = name
        self._ring: collections.deque[Telemetry] = collections.deque(maxlen=capacity)
        self._arrivals: collections.deque[float] = collections.deque(maxlen=8192)  # > rate_window x 238 Hz
        self._latency: collections.deque[float] = collections.deque(maxlen=latency_window)
        self._hold: collections.deque[float] = collections.deque(maxlen=latency_window)  # arrival -> believed
        self._cond = threading.Condition()
        self._rate_window = rate_window
        self.received = 0
        self.lost = 0
        self.restarts = 0
        self.bad = 0
        self.overflowed = 0
        self._gate = SampleGate(self._believe)  # link/identity.py: which samples to believe
        self._clock = ClockCheck()  # the vehicle's t advances at most ~real time (protocol.messages)
        self._signed_seq: int | None = None  # last seq believed under the key of generation _seq_gen
        self._seq_gen = -1
        self._session_start = False  # the next sample starts a new session: no gap counted to it
        self._last: Telemetry | None = None
        self._subscriber: Any = None
        self._on_close: Callable[[], None] | None = None
        self._closed = False

    # -- wiring (the owner: link/tuner.py, or a test with a raw session) -----------------------------
    def listen(
        self, declare: Callable[[Callable[[Any], None]], Any], *, on_close: Callable[[], None] | None = None
    ) -> None:
        """Start receiving: ``declare(callback)`` declares the Zenoh subscriber that feeds this
        stream (e.g. ``lambda cb: session.declare_subscriber(key, cb)``). The stream owns it and
        undeclares it on `close()`, then calls `on_close()`."""
        if self._subscriber is not None:
            raise RuntimeError(f"telemetry stream {self.name!r} already listens")
        self._on_close = on_close
        self._subscriber = declare(self._on_sample)

    def on_spoof(self, callback: Callable[[], None] | None) -> None:
        """Call `callback()` (Zenoh's thread: quick) whenever a sample fails its signature check."""
        self._gate.on_spoof = callback

    # -- producer side (Zenoh's thread) --------------------------------------------------------------
    def set_identity(self, state: str, verifier: Verifier | None) -> None:
        """What the tuner learnt from the vehicle's info (link/tuner.py). Samples kept while the key was
        unknown are judged now, on the caller's thread."""
        self._gate.set_identity(state, verifier)

    @property
    def identity(self) -> str:
        return self._gate.state

    @property
    def spoofed(self) -> int:
        return self._gate.spoofed

    @property
    def unverified(self) -> int:
        return self._gate.unverified

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            raw = sample.payload.to_bytes()
        except Exception:  # a payload Zenoh could not hand over: never raise into Zenoh
            self.bad += 1
            return
        self._gate.offer(raw, attachment_bytes(sample), time.time(), sender_of(sample))

    def _believe(self, raw: bytes, recv: float) -> bool:
        """A sample the gate lets through (under its lock, in order); False if it is a replay."""
        try:
            tm = parse_telemetry(raw, recv=recv)  # latency: publication to arrival, as before
        except Exception:  # MessageError: never raise into Zenoh
            self.bad += 1
            return True
        if tm.vehicle != self.name:
            self.bad += 1
            return True
        gate = self._gate
        if gate.state != "unsigned":
            # A verbatim replay of a real sample verifies; its seq gives it away (one session's seq
            # only grows, and a restarted vehicle signs with a new key).
            if self._seq_gen == gate.gen and self._signed_seq is not None and tm.seq <= self._signed_seq:
                return False
            new_session = self._seq_gen != gate.gen and self._signed_seq is not None
            self._seq_gen, self._signed_seq = gate.gen, tm.seq
            if new_session:  # a new key is a new vehicle session: a restart, whatever its seq says
                with self._cond:
                    self.restarts += 1
                    self._session_start = True
        if self._clock.check(tm.t, recv) is not None:
            self.bad += 1  # a t far ahead of the vehicle's clock so far: not a sample to show
            return True
        self._hold.append(time.time() - recv)
        self.feed(tm, mono=time.monotonic())
        return True

    def feed(self, tm: Telemetry, *, mono: float | None = None) -> None:
        """Count and store one parsed sample (what the subscriber does; public for other transports)."""
        with self._cond:
            last = None if self._session_start else self._last
            self._session_start = False
            now = time.monotonic() if mono is None else mono
            if last is not None:
                expected = last.seq + 1
                if tm.seq > expected:
                    since = now - self._arrivals[-1] if self._arrivals else 0.0
                    if tm.seq - expected <= MAX_RATE_HZ * max(0.0, since) + GAP_SLACK:
                        self.lost += tm.seq - expected
                    else:  # no loop runs that fast: not a gap (module doc)
                        self.restarts += 1
                elif tm.seq < expected:
                    self.restarts += 1
            if len(self._ring) == self._ring.maxlen:
                self.overflowed += 1
            self._ring.append(tm)
            self._arrivals.append(now)
            lat = tm.latency
            if lat is not None:
                self._latency.append(lat)
            self._last = tm
            self.received += 1
            self._cond.notify_all()

    # -- consumer side -------------------------------------------------------------------------------
    def drain(self, max_items: int | None = None) -> list[Telemetry]:
        """Take (and remove) the buffered samples, oldest first. Never blocks on the producer."""
        with self._cond:
            n = len(self._ring) if max_items is None else min(max_items, len(self._ring))
            return [self._ring.popleft() for _ in range(n)]

    def latest(self) -> Telemetry | None:
        return self._last

    def wait_for(self, count: int, timeout: float) -> bool:
        """Block the *caller* until ``received >= count`` or ``timeout`` s passed."""
        end = time.monotonic() + timeout
        with self._cond:
            while self.received < count:
                left = end - time.monotonic()
                if left <= 0 or self._closed:
                    return self.received >= count
                self._cond.wait(left)
            return True

    def stats(self) -> StreamStats:
        with self._cond:  # copy under the lock, compute outside: the producer waits only for the copy
            now = time.monotonic()
            arrivals = list(self._arrivals)
            lat = list(self._latency)
            hold = list(self._hold)
            counts = (self.received, self.lost, self.restarts, self.bad, self.overflowed)
            more = (self._gate.spoofed, self._gate.unverified, self._gate.state)
            last_seq = self._last.seq if self._last is not None else None
        since = now - self._rate_window
        rate = sum(1 for t in arrivals if t >= since) / self._rate_window
        p50, p99 = (float(x) for x in np.percentile(lat, [50, 99])) if lat else (None, None)
        return StreamStats(
            received=counts[0],
            lost=counts[1],
            restarts=counts[2],
            bad=counts[3],
            overflowed=counts[4],
            last_seq=last_seq,
            rate_hz=rate,
            latency_p50=p50,
            latency_p99=p99,
            spoofed=more[0],
            unverified=more[1],
            identity=more[2],
            hold_p99=float(np.percentile(hold, 99)) if hold else None,
        )

    def latencies(self) -> np.ndarray:
        with self._cond:
            return np.array(self._latency)

    def close(self) -> None:
        sub, self._subscriber = self._subscriber, None
        if sub is not None:
            try:
                sub.undeclare()
            except Exception:
                pass
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        cb, self._on_close = self._on_close, None
        if cb is not None:
            cb()

    def __enter__(self) -> TelemetryStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
