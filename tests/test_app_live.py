"""app/live.py runs on sim.clock.FixedRateClock, the one fixed-rate clock (issue 13 item 1)."""

import dataclasses
import time

import pytest
from browser_helpers import assert_paced

from eagle_tuner import sim
from eagle_tuner.app.live import LiveSim
from eagle_tuner.core import presets
from eagle_tuner.core.design import design
from eagle_tuner.sim.clock import FixedRateClock


def _wait(pred, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.02)
    raise AssertionError("timed out")


def test_the_live_loop_is_the_shared_clock_and_follows_a_new_rate():
    assert FixedRateClock is sim.FixedRateClock  # one clock (sim.clock), exported by sim
    p = presets.load("eagle-2018")
    live = LiveSim(sim, p.design())
    try:
        _wait(lambda: live.clock is not None and live.steps > 50)
        stats = live.clock
        # Every step waited on the clock: its sample count is the loop's (within the one in flight).
        assert 0 <= stats.samples - live.steps <= 2
        # A design at another fs gets a new schedule at that rate (the stepper is replaced too).
        slow = design(p.params, dataclasses.replace(p.control, fs=100.0), p.observer)
        live.set_design(slow)
        _wait(lambda: live.clock.period == pytest.approx(0.01) and live.clock.samples > 5)
        # Real time at 100 Hz: half a second of samples arrives, and never ahead of the new clock
        # (bounds a loaded machine cannot break, where a rate measured over 0.5 s could).
        assert_paced(lambda: live.clock.samples, 100.0, seconds=0.5)
    finally:
        live.stop()
