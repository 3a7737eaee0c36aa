"""fit.numeric: the fit's own filter, minimiser and distributions against the scipy routines they
replace (the fit imports no scipy, so that `eagle-tuner fit` and `review` start fast)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.optimize
import scipy.signal
import scipy.stats

from eagle_tuner.fit.numeric import chi2_sf, first_order, fminbound, t_cdf, t_ppf


@pytest.mark.parametrize("a", [0.0, 0.0025, 0.3, 0.887, 0.94, 0.9999])
def test_first_order_is_lfilter(a):
    rng = np.random.default_rng(1)
    x = rng.standard_normal((12000, 3))
    y0 = rng.standard_normal(3)
    b = (1.0 - a) * 116.55
    ref = scipy.signal.lfilter([0.0, b], [1.0, -a], x, axis=0, zi=y0[None, :])[0]
    np.testing.assert_allclose(first_order(x, a, b, y0), ref, rtol=0, atol=1e-13 * np.max(np.abs(ref)))
    one = first_order(x[:, 0], a, b, y0[0])  # 1-D as well
    np.testing.assert_allclose(one, ref[:, 0], rtol=0, atol=1e-13 * np.max(np.abs(ref)))
    assert first_order(x[:1], a, b, y0).tolist() == [y0.tolist()]


@pytest.mark.parametrize("df", [1, 2, 3, 4, 9, 10, 29, 99])
def test_t_quantiles_and_cdf(df):
    for p in (0.975, 0.9, 0.5, 0.1, 0.025):
        assert t_ppf(p, df) == pytest.approx(scipy.stats.t.ppf(p, df), abs=1e-11)
    for t in (-3.0, -0.2, 0.0, 1.5, 40.0):
        assert t_cdf(t, df) == pytest.approx(scipy.stats.t.cdf(t, df), abs=1e-13)
    with pytest.raises(ValueError, match="probability"):
        t_ppf(1.0, df)


@pytest.mark.parametrize("df", [1, 2, 3, 9, 10, 11])
def test_chi2_survival(df):
    for x in (0.0, 0.1, 3.0, 10.0, 30.0, 80.0):
        ref = float(scipy.stats.chi2.sf(x, df))
        assert chi2_sf(x, df) == pytest.approx(ref, rel=1e-12, abs=1e-300)


def test_fminbound_is_scipys_bounded_brent():
    for f, lo, hi in (
        (lambda x: (x - 0.3) ** 2 + 0.1 * math.sin(5 * x), -2.0, 2.0),
        (lambda x: math.exp(x) - 3 * x, 0.0, 3.0),
        (lambda x: abs(x - 1.7), 0.0, 1.0),  # minimum at the bracket's end
    ):
        ref = scipy.optimize.minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-5}).x
        assert fminbound(f, lo, hi, xatol=1e-5) == pytest.approx(ref, abs=3e-5)
