"""Kept for imports from before the clock moved: the fixed-rate clock is `eagle_tuner.sim.clock`."""

from __future__ import annotations

from ..sim.clock import ClockStats, FixedRateClock

__all__ = ["FixedRateClock", "ClockStats"]
