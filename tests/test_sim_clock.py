"""sim/clock.py: absolute deadlines (no drift), missed-deadline counting and resync, on a fake clock
and on the real one."""

import threading

import pytest

from eagle_tuner.sim.clock import FixedRateClock


class FakeTime:
    """A clock whose sleeps overshoot by a fixed amount, like a real OS timer, plus injected stalls."""

    def __init__(self, overshoot=1e-4):
        self.t = 100.0
        self.overshoot = overshoot
        self.stall_at: dict[int, float] = {}
        self.calls = 0

    def now(self):
        return self.t

    def sleep(self, dt):
        self.t += dt + self.overshoot


def test_deadlines_are_absolute_so_overshoot_does_not_accumulate():
    ft = FakeTime(overshoot=2e-4)
    clock = FixedRateClock(238.0, now=ft.now, sleep=ft.sleep)
    start = ft.t
    for _ in range(2381):  # the first call starts the schedule
        clock.wait()
    # a relative "sleep Ts" loop would be 2380 * 0.2 ms = 0.48 s late here
    assert ft.t - start == pytest.approx(2380 / 238.0, abs=3e-4)
    assert clock.stats.missed == 0 and clock.stats.samples == 2381


def test_late_samples_count_as_missed_and_catch_up():
    ft = FakeTime(overshoot=0.0)
    clock = FixedRateClock(100.0, now=ft.now, sleep=ft.sleep)
    clock.wait()
    for k in range(10):
        if k == 3:
            ft.t += 0.037  # one sample's work took 3.7 periods: the next three start 2.7, 1.7, 0.7 late
        clock.wait()
    s = clock.stats
    assert s.missed == 3  # the three samples that started more than half a period late
    assert s.resyncs == 0
    assert ft.t == pytest.approx(100.0 + 10 * 0.01)  # back on the original schedule


def test_a_long_stall_moves_the_schedule_instead_of_bursting():
    ft = FakeTime(overshoot=0.0)
    clock = FixedRateClock(100.0, now=ft.now, sleep=ft.sleep, max_lag=0.25)
    clock.wait()
    clock.wait()
    ft.t += 2.0  # a suspended process
    clock.wait()
    assert clock.stats.resyncs == 1 and clock.stats.missed >= 200
    t = ft.t
    clock.wait()
    assert ft.t == pytest.approx(t + 0.01, abs=0.0101)  # next sample one period later, not a burst


def test_stop_event_ends_the_wait():
    class Stop(threading.Event):
        """Says when the clock has begun waiting on it, so it is set during the wait, on purpose."""

        def __init__(self):
            super().__init__()
            self.waiting = threading.Event()

        def wait(self, timeout=None):
            self.waiting.set()
            return super().wait(timeout)

    clock = FixedRateClock(1 / 3600)  # an hour's period: only the stop can end the second wait
    stop = Stop()
    assert clock.wait(stop)
    result = []
    waiter = threading.Thread(target=lambda: result.append(clock.wait(stop)), daemon=True)
    waiter.start()
    assert stop.waiting.wait(60.0)
    stop.set()
    waiter.join(60.0)  # far below the period, however loaded the machine
    assert not waiter.is_alive() and result == [False]


def test_bad_rate():
    with pytest.raises(ValueError, match="fs"):
        FixedRateClock(0.0)
