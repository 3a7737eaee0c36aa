"""Chart helpers of the page (eagle_tuner/app/plots.py): decimation and axis ranges."""

import numpy as np
import pytest

from eagle_tuner.app.plots import decimate, fit_range


@pytest.mark.parametrize(
    "n,limit", [(0, 10), (1, 10), (10, 10), (11, 10), (358, 180), (1428, 240), (1429, 240)]
)
def test_decimation_keeps_the_newest_sample_at_even_spacing_within_the_limit(n, limit):
    idx = np.arange(n)[decimate(n, limit)]
    assert len(idx) <= limit
    if n:
        assert idx[-1] == n - 1  # the newest sample (x = 0 of a rolling chart, a preview's end)
        assert len(set(np.diff(idx))) <= 1  # one stride
        assert len(idx) >= min(n, limit // 2)  # and not thinned further than needed


def test_fit_range_keeps_a_range_that_fits_and_refits_one_that_does_not():
    first = fit_range(None, [np.array([0.0, 10.0])], 1.0)
    assert first[0] <= 0.0 and first[1] >= 10.0
    assert fit_range(first, [np.array([1.0, 9.0])], 1.0) is None  # still fits and fills it: no flicker
    wider = fit_range(first, [np.array([0.0, 30.0])], 1.0)
    assert wider is not None and wider[1] >= 30.0
    tiny = fit_range(wider, [np.array([0.0, 0.1])], 1.0)  # data shrank to a sliver: zoom back in
    assert tiny is not None and tiny[1] - tiny[0] < 5.0
    assert fit_range(None, [np.array([np.nan, np.inf])], 1.0) is None  # nothing finite to show
