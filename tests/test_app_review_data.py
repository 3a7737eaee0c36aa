"""The Review tab's data side without a browser: chart windows around the cursor, tracks, the live buffer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eagle_tuner.app.review_data import LiveBuffer, Track, chart_window, window_stride
from eagle_tuner.protocol.messages import Telemetry


def _track(n=1000, dt=0.01, armed_from=100):
    t = np.arange(n) * dt
    a = 0.1 * np.sin(t)
    q = np.column_stack([np.cos(a / 2), np.sin(a / 2), np.zeros(n), np.zeros(n)])
    armed = np.arange(n) >= armed_from
    z3 = np.zeros((n, 3))
    return Track.from_arrays("test", t=t, q=q, q_ref=q, w=z3, u=z3, n_hat=z3, armed=armed)


def test_a_window_is_centred_on_the_cursor_with_a_vertical_cursor_line():
    tr = _track()
    s = window_stride(tr.dt, 1.0, 50)
    assert s == 4  # 2 s of 10 ms samples in at most 50 points
    cols = chart_window(tr.t, [tr.rpy_deg[:, 0]], 5.003, 1.0, s, (-3.0, 3.0))
    x, roll, cur = cols
    assert x.min() >= -1.0 - 1e-9 and x.max() <= 1.0 + 1e-9
    assert len(x) <= 50 + 2 + 1
    assert np.all(np.diff(x) >= 0)  # uPlot needs sorted x
    k = np.flatnonzero(~np.isnan(cur))
    assert list(cur[k]) == [-3.0, 3.0] and list(x[k]) == [0.0, 0.0]
    want = np.interp(5.003, tr.t, tr.rpy_deg[:, 0])
    assert roll[k[0]] == pytest.approx(want) and roll[k[1]] == pytest.approx(want)


def test_points_keep_their_absolute_samples_as_the_window_moves():
    """Every stride-th sample by index: scrubbing by a sample does not shift which ones are drawn."""
    tr = _track()
    s = window_stride(tr.dt, 1.0, 50)
    x1 = chart_window(tr.t, [], 5.00, 1.0, s, (0, 1))[0] + 5.00
    x2 = chart_window(tr.t, [], 5.01, 1.0, s, (0, 1))[0] + 5.01
    idx1 = set(np.round(x1[x1 != 5.00] / tr.dt).astype(int))
    idx2 = set(np.round(x2[x2 != 5.01] / tr.dt).astype(int))
    assert all(i % s == 0 for i in idx1 | idx2)
    assert len(idx1 & idx2) >= len(idx1) - 2


def test_a_window_at_the_recording_edge_is_cut_not_broken():
    tr = _track()
    x, roll, cur = chart_window(tr.t, [tr.rpy_deg[:, 0]], 0.0, 1.0, 1, (0, 1))
    assert x[0] == 0.0 and x.max() <= 1.0
    x, roll, cur = chart_window(tr.t, [tr.rpy_deg[:, 0]], float(tr.t[-1]), 1.0, 1, (0, 1))
    assert x[-1] == 0.0 and np.isfinite(roll).all()


def test_a_track_refuses_time_running_backwards_naming_the_sample():
    tr = _track(10)
    t = tr.t.copy()
    t[6] = t[4]
    with pytest.raises(ValueError, match=r"t\[6\]"):
        Track.from_arrays("x", t=t, q=tr.q, q_ref=tr.q, w=tr.w, u=tr.u, n_hat=tr.n_hat, armed=tr.armed)


def _tm(k, t=None, q=(1.0, 0.0, 0.0, 0.0), armed=True):
    return Telemetry(
        vehicle="v",
        seq=k,
        t=k / 238 if t is None else t,
        q=q,
        w=(0.1, 0.0, 0.0),
        n_hat=(0.0, 0.0, 0.0),
        u=(0.0, 0.0, 0.0),
        q_ref=(1.0, 0.0, 0.0, 0.0),
        gains_id="g",
        armed=armed,
        thrust=0.5,
    )


def test_the_live_buffer_grows_skips_bad_samples_and_stays_bounded():
    buf = LiveBuffer("v", fs=238.0, max_s=1.0)  # 238 samples at most
    for k in range(100):
        buf.write_telemetry(_tm(k))
    buf.write_telemetry(_tm(100, t=0.0))  # back in time: skipped
    buf.write_telemetry(_tm(101, q=(0.0, 0.0, 0.0, 0.0)))  # not a rotation: skipped
    buf.write_telemetry(_tm(102, t=math.nan))  # no time: skipped
    assert len(buf) == 100
    tr = buf.track()
    assert tr is not None and len(tr) == 100 and tr.name == "live: v"
    assert (
        tr.source is not None and len(tr.source) == 100
    )  # an eagle_tuner.review flight: the what-if runs on it
    for k in range(103, 600):
        buf.write_telemetry(_tm(k))
    assert len(buf) <= buf.capacity == 238
    tr = buf.track()
    assert tr.t[-1] == pytest.approx(599 / 238) and np.all(np.diff(tr.t) > 0)
    assert buf.dropped > 0
    np.testing.assert_allclose(tr.rpy_deg, 0.0)
