"""Quaternion helpers against (1.1a), (1.1b), (1.2)."""

import numpy as np
import pytest

from eagle_tuner.core import quaternion as qt

rng = np.random.default_rng(7)


def _random_unit(n):
    return qt.normalise(rng.normal(size=(n, 4)))


def test_hamilton_product_forms_agree():
    for p, q in zip(_random_unit(50), _random_unit(50)):
        a = qt.Q_left(p) @ q  # (1.1a)
        b = qt.Q_right(q) @ p  # (1.1b)
        c = qt.multiply(p, q)  # (1.2)
        np.testing.assert_allclose(a, b, atol=1e-15)
        np.testing.assert_allclose(a, c, atol=1e-15)
        assert np.linalg.norm(c) == pytest.approx(1.0)


def test_product_composes_rotations_like_matrices():
    def rot(q):
        w, x, y, z = q
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )

    p, q = _random_unit(2)
    np.testing.assert_allclose(rot(qt.multiply(p, q)), rot(p) @ rot(q), atol=1e-14)


def test_conjugate_inverts_and_error_is_identity_at_reference():
    q = _random_unit(1)[0]
    np.testing.assert_allclose(qt.multiply(q, qt.conjugate(q)), qt.IDENTITY, atol=1e-15)
    np.testing.assert_allclose(qt.error(q, q), qt.IDENTITY, atol=1e-15)
    np.testing.assert_allclose(qt.error(q, -q), qt.IDENTITY, atol=1e-15)  # double cover
    # error vector of a small roll about the reference is half the angle on x
    e = qt.error(qt.IDENTITY, qt.from_rpy(0.01, 0, 0))
    assert e[1] == pytest.approx(np.sin(0.005)) and abs(e[2]) < 1e-15


def test_rpy_round_trip_and_axes():
    for r, p, y in rng.uniform([-3, -1.5, -3], [3, 1.5, 3], size=(100, 3)):
        np.testing.assert_allclose(qt.to_rpy(qt.from_rpy(r, p, y)), [r, p, y], atol=1e-12)
    np.testing.assert_allclose(qt.from_rpy(0.3, 0, 0), qt.from_axis_angle([1, 0, 0], 0.3), atol=1e-15)
    np.testing.assert_allclose(qt.from_rpy(0, 0.3, 0), qt.from_axis_angle([0, 1, 0], 0.3), atol=1e-15)
    np.testing.assert_allclose(qt.from_rpy(0, 0, 0.3), qt.from_axis_angle([0, 0, 1], 0.3), atol=1e-15)
    # Z-Y-X order: yaw applied first in the world frame
    q = qt.multiply(qt.multiply(qt.from_rpy(0, 0, 0.4), qt.from_rpy(0, 0.2, 0)), qt.from_rpy(0.1, 0, 0))
    np.testing.assert_allclose(q, qt.from_rpy(0.1, 0.2, 0.4), atol=1e-15)
