"""Stability margins a user can read."""

import math

import numpy as np
import pytest

from eagle_tuner.core.margins import margins
from eagle_tuner.core.presets import load


@pytest.fixture(scope="module")
def d():
    return load("eagle-2018").design()


def test_lqr_state_feedback_margins_are_generous(d):
    m = margins(d, loop="state")
    for c in m.channels:
        # a discrete LQR keeps a large phase margin (continuous LQR guarantees 60 degrees)
        assert c.phase_margin_deg > 45
        assert c.gain_margin_db > 6
    assert 0 < m.disk_alpha <= 1
    assert m.disk_gain_db[0] < 0 < m.disk_gain_db[1]


def test_margins_match_a_brute_force_loop_gain(d):
    # scale the input of channel x by the reported gain margin (plus a bit): the loop must go unstable
    m = margins(d, loop="observer")
    gm = m.channels[0].gain_margin_db
    assert math.isfinite(gm)

    def closed_loop_radius(scale):
        Ad, Bd, Cd, K, L = d.Ad, d.Bd, d.Cd, d.K, d.L_predictor
        S = np.diag([scale, 1.0, 1.0])
        # plant x, estimate xh: x+ = Ad x - Bd S K xh; xh+ = Ad xh - Bd K xh + L Cd (x - xh)
        top = np.hstack([Ad, -Bd @ S @ K])
        bot = np.hstack([L @ Cd, Ad - Bd @ K - L @ Cd])
        return np.max(np.abs(np.linalg.eigvals(np.vstack([top, bot]))))

    g = 10 ** (gm / 20)
    assert closed_loop_radius(g * 0.97) < 1
    assert closed_loop_radius(g * 1.03) > 1
