"""A tab's live simulation: `sim.LoopStepper` stepped in real time at fs by one owning thread.

The thread runs on `sim.clock.FixedRateClock`, the same clock as the simulated vehicles (its module
doc states the one catch-up rule: late samples back to back, a stall beyond 0.25 s moves the
schedule instead). Readers get the newest sample and a bounded history; new gains are posted and
taken at the next sample boundary by the stepper itself.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Sequence
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from ..sim.clock import ClockStats, FixedRateClock

if TYPE_CHECKING:
    import numpy.typing as npt

    from ..core.design import Design

__all__ = ["LiveSim", "KICK_TORQUE", "KICK_SECONDS"]

KICK_TORQUE = (2.4, 1.5, 0.3)  # N m about body x, y, z: a 10-15 degree upset on eagle-2018
KICK_SECONDS = 0.08
HISTORY_S = 6.0


class LiveSim:
    # sim: the eagle_tuner.sim module once warm (Shared.sim; importing it here would load numba)
    def __init__(self, sim: ModuleType, design: Design, *, seed: int = 0) -> None:
        self._sim = sim
        self._lock = threading.Lock()
        self._stepper = sim.LoopStepper(design.params, design.controller(), seed=seed)
        self._design = design
        self._q_ref = np.array([1.0, 0.0, 0.0, 0.0])
        self._hist: deque = deque(maxlen=int(HISTORY_S * design.fs))
        self.latest = None
        self.steps = 0
        self.armed = True
        self._stop = threading.Event()
        self._clock: FixedRateClock | None = None
        self._thread = threading.Thread(target=self._run, name="eagle-live-sim", daemon=True)
        self._thread.start()

    def set_design(self, design: Design) -> None:
        """Take a new design at the next sample; a new fs needs a new stepper (the loop rate changes)."""
        with self._lock:
            if design is self._design:
                return
            if design.fs != self._stepper.fs:
                q = self.latest.q if self.latest is not None else None
                self._stepper = self._sim.LoopStepper(design.params, design.controller(), q0=q)
                self._hist = deque(maxlen=int(HISTORY_S * design.fs))
            else:
                if design.params is not self._design.params:
                    self._stepper.set_params(design.params)
                self._stepper.set_controller(design.controller())
            self._design = design

    def set_reference(self, q_ref: npt.ArrayLike) -> None:
        with self._lock:
            self._q_ref = np.asarray(q_ref, dtype=float).copy()

    def kick(self, torque: Sequence[float] = KICK_TORQUE, duration: float = KICK_SECONDS) -> None:
        with self._lock:
            self._stepper.kick(np.asarray(torque, dtype=float), duration)

    def reset(self) -> None:
        with self._lock:
            self._stepper.reset()
            self._hist.clear()

    def history(self) -> list:
        with self._lock:
            return list(self._hist)

    @property
    def clock(self) -> ClockStats | None:
        """Samples, missed deadlines and resyncs of the loop's clock (None before the first sample)."""
        c = self._clock
        return c.stats if c is not None else None

    def _run(self) -> None:
        clock, fs = None, None
        while True:
            with self._lock:
                stepper = self._stepper
            if clock is None or stepper.fs != fs:  # a new fs (set_design): a new schedule
                fs = stepper.fs
                clock = FixedRateClock(fs)
                self._clock = clock
            if not clock.wait(self._stop):
                return
            with self._lock:
                stepper, q_ref = self._stepper, self._q_ref
                s = stepper.step(q_ref)
                self._hist.append(s)
                self.latest = s
            self.steps += 1

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
