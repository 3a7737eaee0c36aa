"""Step metrics on signals whose answers are known in closed form (eagle_tuner/sim/metrics.py)."""

import math

import numpy as np
import pytest

from eagle_tuner.core.quaternion import from_rpy
from eagle_tuner.sim import METRIC_FIELDS, METRIC_UNITS
from eagle_tuner.sim.metrics import compute_metrics

FS = 1000.0
TS = 1.0 / FS


def _roll_signal(angle_deg: np.ndarray, ref_deg: np.ndarray, u=None, bits=None):
    q = np.array([from_rpy(math.radians(a), 0.0, 0.0) for a in angle_deg])
    r = np.array([from_rpy(math.radians(a), 0.0, 0.0) for a in ref_deg])
    n = len(angle_deg)
    u = np.zeros((n, 3)) if u is None else u
    bits = np.zeros(n, dtype=np.uint8) if bits is None else bits
    return compute_metrics(q, r, u, bits, TS)


def test_first_order_step():
    tau, t0 = 0.1, 0.5
    t = np.arange(0, 3.0, TS)
    ref = np.where(t >= t0, 10.0, 0.0)
    y = np.where(t >= t0, 10.0 * (1 - np.exp(-(t - t0) / tau)), 0.0)
    m = _roll_signal(y, ref).roll
    assert m.rise_s == pytest.approx(tau * math.log(9), abs=2 * TS)  # 10-90 % of a first-order lag
    assert m.settling_s == pytest.approx(tau * math.log(50), abs=2 * TS)  # within 2 %
    assert m.overshoot_pct == pytest.approx(0.0, abs=1e-9)
    assert abs(m.sse_deg) < 1e-6
    assert m.peak_err_deg == pytest.approx(10.0)


def test_second_order_overshoot():
    zeta, wn = 0.4, 20.0
    t = np.arange(0, 3.0, TS)
    wd = wn * math.sqrt(1 - zeta**2)
    y = 5.0 * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t)))
    m = _roll_signal(y, np.full(t.size, 5.0)).roll  # reference constant: the event is t = 0, y0 = 0
    assert m.overshoot_pct == pytest.approx(
        100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)), rel=1e-3
    )


def test_regulation_from_a_tilt_and_undefined_cases():
    t = np.arange(0, 2.0, TS)
    y = 3.0 * np.exp(-t / 0.2)
    m = _roll_signal(y, np.zeros(t.size))
    assert m.roll.rise_s == pytest.approx(0.2 * math.log(9), abs=2 * TS)
    assert m.pitch.rise_s is None and m.pitch.settling_s is None and m.pitch.overshoot_pct is None
    never = _roll_signal(np.full(t.size, 0.5), np.full(t.size, 10.0)).roll
    assert never.rise_s is None and never.settling_s is None  # never reached, never settled
    assert never.sse_deg == pytest.approx(9.5)


def test_peak_u_and_saturation_flags():
    n = 100
    u = np.zeros((n, 3))
    u[10, 1] = -0.3
    bits = np.zeros(n, dtype=np.uint8)
    bits[10] = 0b010
    m = _roll_signal(np.zeros(n), np.zeros(n), u, bits)
    assert m.pitch.peak_u == pytest.approx(0.3) and m.pitch.saturated
    assert not m.roll.saturated and not m.yaw.saturated
    assert m.saturated and m.peak_u == pytest.approx(0.3)


def test_every_metric_has_a_unit_and_dict_form():
    assert set(METRIC_UNITS) == set(METRIC_FIELDS)
    m = _roll_signal(np.zeros(10), np.zeros(10))
    d = m.as_dict()
    assert set(d) == {"roll", "pitch", "yaw"} and set(d["roll"]) == set(METRIC_FIELDS)
