"""A fixed-rate loop on absolute deadlines: sample k starts at t0 + k Ts, never at "last + Ts".

The one clock of every real-time loop in the project: the simulated vehicles (link/airframe.py) and
a tab's live simulation (app/live.py). It lives in sim because it needs nothing but the standard
library and both the link and the app sit above sim.

Sleeping "Ts after the previous sample" drifts by every sleep's overshoot (~0.1 ms here, i.e. 2.4 %
at 238 Hz); sleeping until the absolute deadline does not, so after N samples the wall clock is
t0 + N Ts within one overshoot.

The catch-up rule (the only one): a sample that starts more than half a period after its deadline
counts as *missed*; late samples then run back to back until the loop is on schedule again (a
simulated plant must see every sample). After a stall longer than ``max_lag`` (default 0.25 s: a
suspended process, a debugger, a loaded machine) the schedule moves forward instead of sprinting,
by whole periods so the phase is kept, and the skipped slots count as missed too.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["FixedRateClock", "ClockStats"]


@dataclass(frozen=True)
class ClockStats:
    samples: int  #: samples started so far
    missed: int  #: samples started more than Ts/2 late, plus slots skipped after a stall
    max_late: float  #: worst lateness seen (s)
    resyncs: int  #: stalls longer than max_lag that moved the schedule
    period: float = 0.0  #: s between deadlines (1 / fs)


class FixedRateClock:
    """``wait()`` returns at each sample's absolute deadline (see the module doc)."""

    def __init__(
        self,
        fs: float,
        *,
        max_lag: float = 0.25,
        now: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ):
        if not (isinstance(fs, (int, float)) and 0 < fs <= 100_000):
            raise ValueError(f"fs = {fs!r}: expected a rate in (0, 100000] Hz")
        self.period = 1.0 / float(fs)
        self.max_lag = float(max_lag)
        self._now = now
        self._sleep = sleep
        self._t0: float | None = None
        self._k = 0
        self._missed = 0
        self._max_late = 0.0
        self._resyncs = 0

    def wait(self, stop: threading.Event | None = None) -> bool:
        """Block until the next deadline; False if ``stop`` was set meanwhile.

        Parameters
        ----------
        stop : threading.Event, optional
            Ends the wait early when set.

        Returns
        -------
        bool
            True at the deadline (the caller runs its sample); False once `stop` is set.
        """
        now = self._now()
        if self._t0 is None:
            self._t0 = now
            self._k = 1
            return not (stop is not None and stop.is_set())
        deadline = self._t0 + self._k * self.period
        late = now - deadline
        if late < 0:
            if stop is not None:
                if stop.wait(-late):
                    return False
            else:
                self._sleep(-late)
            late = max(0.0, self._now() - deadline)
        if late > self.max_lag:
            skipped = int(late / self.period)
            self._missed += skipped + 1
            self._resyncs += 1
            self._t0 += skipped * self.period
        elif late > 0.5 * self.period:
            self._missed += 1
        self._max_late = max(self._max_late, late)
        self._k += 1
        return not (stop is not None and stop.is_set())

    @property
    def stats(self) -> ClockStats:
        """Samples so far, missed deadlines, the largest lateness (s), resyncs and the period (s)."""
        return ClockStats(
            samples=self._k,
            missed=self._missed,
            max_late=self._max_late,
            resyncs=self._resyncs,
            period=self.period,
        )

    @property
    def missed(self) -> int:
        """Deadlines missed so far: samples that started more than Ts/2 late, plus slots skipped
        after a stall (the module's one catch-up rule)."""
        return self._missed
