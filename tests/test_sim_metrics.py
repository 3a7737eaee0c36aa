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


def _by_definition(y, r1, u, bits, ts):
    """The metrics of one axis stepping from y[0] to r1 at k = 0, by the definitions in plain numpy."""
    step = r1 - y[0]
    f = (y - y[0]) / step
    k10, k90 = int(np.argmax(f >= 0.1)), int(np.argmax(f >= 0.9))
    out_of_band = np.flatnonzero(np.abs(y - r1) > 0.02 * abs(step))
    tail = max(1, y.size // 10)
    return {
        "rise_s": (k90 - k10) * ts,
        "overshoot_pct": 100.0 * max(0.0, float(np.max((y - r1) / step))),
        "settling_s": (out_of_band[-1] + 1) * ts,
        "sse_deg": float(np.mean(r1 - y[-tail:])),
        "peak_err_deg": float(np.max(np.abs(r1 - y))),
        "peak_u": float(np.max(np.abs(u))),
        "saturated": bool(np.any(bits)),
    }


def test_each_metric_column_holds_the_metric_of_its_name():
    """The column order was written in three places (the kernel's positional writes, METRIC_FIELDS,
    from_array's positions) and auto-tune indexed by METRIC_FIELDS.index: reordering one of them
    silently gave auto-tune the wrong metric. Now sim/kernel.py states it once; here every metric
    has a distinct value, computed by its definition, and is read back by name from each reader."""
    from eagle_tuner.sim import metrics

    zeta, wn = 0.4, 20.0
    t = np.arange(0, 3.0, TS)
    wd = wn * math.sqrt(1 - zeta**2)
    y = 4.95 * (
        1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    )
    n = t.size
    u = np.zeros((n, 3))
    u[100, 0] = -0.42
    bits = np.zeros(n, dtype=np.uint8)
    bits[100] = 0b001
    want = _by_definition(y, 5.0, u[:, 0], bits, TS)
    assert len(set(want.values())) == len(METRIC_FIELDS)  # distinct: a swapped column cannot pass
    q = np.array([from_rpy(math.radians(a), 0.0, 0.0) for a in y])
    r = np.tile(from_rpy(math.radians(5.0), 0.0, 0.0), (n, 1))
    arr = metrics.metric_array(q, r, u, bits, TS)
    roll = metrics.from_array(arr).roll
    columns = {
        name: getattr(metrics, "M_" + const)
        for name, const in (
            ("rise_s", "RISE"),
            ("overshoot_pct", "OVERSHOOT"),
            ("settling_s", "SETTLING"),
            ("sse_deg", "SSE"),
            ("peak_err_deg", "PEAK_ERR"),
            ("peak_u", "PEAK_U"),
            ("saturated", "SATURATED"),
        )
    }
    assert sorted(columns.values()) == list(range(len(METRIC_FIELDS)))
    for name, value in want.items():
        assert arr[0, METRIC_FIELDS.index(name)] == pytest.approx(float(value), abs=1e-9), name
        assert arr[0, columns[name]] == pytest.approx(float(value), abs=1e-9), name  # auto-tune's index
        assert getattr(roll, name) == pytest.approx(float(value), abs=1e-9), name
    assert list(roll.__dataclass_fields__) == list(METRIC_FIELDS)
