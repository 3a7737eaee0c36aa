"""Unit quaternions, (w, x, y, z) order everywhere: the one place that converts.

Hamilton product (seed 1.1a, 1.1b, 1.2):

    p (x) q = Q(p) q = Qbar(q) p = [p0 q0 - p.q ;  p0 q + q0 p + p x q]

Roll-pitch-yaw are intrinsic Z-Y-X angles (yaw about z, then pitch about y, then roll about x), in
radians: ``q = qz(yaw) (x) qy(pitch) (x) qx(roll)``. viser's ``wxyz`` uses the same order as here.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "Q_left",
    "Q_right",
    "multiply",
    "conjugate",
    "error",
    "normalise",
    "from_rpy",
    "to_rpy",
    "from_axis_angle",
    "rotation_vector",
    "IDENTITY",
]

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
IDENTITY.setflags(write=False)


def Q_left(p: np.ndarray) -> np.ndarray:
    """Q(p) of (1.1a): p (x) q = Q(p) q.

    Parameters
    ----------
    p : array_like (4,)
        Quaternion (w, x, y, z).

    Returns
    -------
    ndarray (4, 4)
        The left-multiplication matrix of p.
    """
    p0, p1, p2, p3 = p
    return np.array(
        [
            [p0, -p1, -p2, -p3],
            [p1, p0, -p3, p2],
            [p2, p3, p0, -p1],
            [p3, -p2, p1, p0],
        ]
    )


def Q_right(q: np.ndarray) -> np.ndarray:
    """Qbar(q) of (1.1b): p (x) q = Qbar(q) p.

    Parameters
    ----------
    q : array_like (4,)
        Quaternion (w, x, y, z).

    Returns
    -------
    ndarray (4, 4)
        The right-multiplication matrix of q.
    """
    q0, q1, q2, q3 = q
    return np.array(
        [
            [q0, -q1, -q2, -q3],
            [q1, q0, q3, -q2],
            [q2, -q3, q0, q1],
            [q3, q2, -q1, q0],
        ]
    )


def multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p (x) q by (1.2); works on (..., 4) arrays.

    Parameters
    ----------
    p, q : array_like (..., 4)
        Quaternions (w, x, y, z); broadcast against each other.

    Returns
    -------
    ndarray (..., 4)
        p (x) q, (w, x, y, z).
    """
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    p0, pv = p[..., :1], p[..., 1:]
    q0, qv = q[..., :1], q[..., 1:]
    w = p0 * q0 - np.sum(pv * qv, axis=-1, keepdims=True)
    v = p0 * qv + q0 * pv + np.cross(pv, qv)
    return np.concatenate([w, v], axis=-1)


def conjugate(q: np.ndarray) -> np.ndarray:
    """q* = (q0, -q); the inverse of a unit quaternion.

    Parameters
    ----------
    q : array_like (..., 4)
        Quaternions (w, x, y, z).

    Returns
    -------
    ndarray (..., 4)
        (q0, -q1, -q2, -q3).
    """
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def normalise(q: np.ndarray) -> np.ndarray:
    """Scale quaternions to unit norm.

    Parameters
    ----------
    q : array_like (..., 4)
        Non-zero quaternions (w, x, y, z).

    Returns
    -------
    ndarray (..., 4)
        q / |q| along the last axis.
    """
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def error(q_ref: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Error quaternion q_e = q_ref* (x) q: the rotation from the reference to the attitude.

    Its vector part is the attitude error the controller feeds back (u = -K (x - x_ref) with the
    q-block of x - x_ref replaced by vec(q_e)); the sign is chosen so q_e0 >= 0 (shortest way round).

    Parameters
    ----------
    q_ref : array_like (..., 4)
        Reference attitudes (w, x, y, z), unit.
    q : array_like (..., 4)
        Attitudes (w, x, y, z), unit.

    Returns
    -------
    ndarray (..., 4)
        q_e with q_e0 >= 0.
    """
    qe = multiply(conjugate(q_ref), q)
    return np.where(qe[..., :1] < 0.0, -qe, qe)


def rotation_vector(q: np.ndarray) -> np.ndarray:
    """The rotation vector (axis times angle, rad) of unit quaternions, the short way round.

    Parameters
    ----------
    q : array_like (..., 4)
        Unit quaternions (w, x, y, z); q and -q give the same vector.

    Returns
    -------
    ndarray (..., 3)
        angle * axis with angle in [0, pi], rad (e.g. of `error`: the attitude error per body axis).
    """
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., :1] < 0.0, -q, q)
    v = q[..., 1:]
    s = np.sqrt(np.sum(v * v, axis=-1, keepdims=True))
    angle = 2.0 * np.arctan2(s, q[..., :1])
    small = s < 1e-12
    return v * np.where(small, 2.0, angle / np.where(small, 1.0, s))


def from_axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """The rotation by `angle` about `axis`.

    Parameters
    ----------
    axis : array_like (3,)
        Rotation axis (any non-zero length; normalised here).
    angle : float
        Rotation angle (rad), right-handed about `axis`.

    Returns
    -------
    ndarray (4,)
        (cos(angle / 2), sin(angle / 2) axis / |axis|), (w, x, y, z).
    """
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2.0)], np.sin(angle / 2.0) * axis])


def from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Quaternion of intrinsic Z-Y-X angles (radians).

    Parameters
    ----------
    roll, pitch, yaw : float
        Angles about x, y, z (rad), applied yaw first (intrinsic Z-Y-X).

    Returns
    -------
    ndarray (4,)
        Unit quaternion (w, x, y, z).
    """
    cr, sr = np.cos(roll / 2.0), np.sin(roll / 2.0)
    cp, sp = np.cos(pitch / 2.0), np.sin(pitch / 2.0)
    cy, sy = np.cos(yaw / 2.0), np.sin(yaw / 2.0)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def to_rpy(q: np.ndarray) -> np.ndarray:
    """Intrinsic Z-Y-X angles (roll, pitch, yaw) in radians of (..., 4) quaternions.

    Parameters
    ----------
    q : array_like (..., 4)
        Non-zero quaternions (w, x, y, z), normalised here.

    Returns
    -------
    ndarray (..., 3)
        (roll, pitch, yaw) in rad; roll and yaw in [-pi, pi], pitch in [-pi/2, pi/2].
    """
    q = normalise(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)
