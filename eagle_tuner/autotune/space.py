"""The search space: LQR weights in log10, per axis a weight on the attitude and on the rate.

LQR gains are invariant to scaling (Q, R) together, K(aQ, aR) = K(Q, R), so per axis only two of
(q_j, w_j, r_j) are free once the motor-speed weight n_j is small (the preset's, eagle-2018: 1e-7):
R and the n-weights stay the preset's and the search moves

    x = (log10 q_j, log10 w_j)  for j in (roll/pitch tied, yaw)   -> 4 dimensions, or
    x = (log10 q_j, log10 w_j)  for j in (roll, pitch, yaw)       -> 6 dimensions (untied),

inside the box q in [1e-1, 1e6], w in [1e-4, 1e4] (Q = diag(q1, q2, q3, w1, w2, w3, n1, n2, n3)).
Roll and pitch are tied by default: the airframe is nearly symmetric (I_xx 0.0321, I_yy 0.034).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.design import Weights

__all__ = ["WeightSpace"]

_Q_BOX = (-1.0, 6.0)
_W_BOX = (-4.0, 4.0)


@dataclass(frozen=True, eq=False)
class WeightSpace:
    """Maps x (log10, see module doc) to per-axis weights and back; `base` supplies R and n-weights."""

    base: Weights
    tie_roll_pitch: bool = True

    @property
    def names(self) -> tuple[str, ...]:
        groups = ("roll_pitch", "yaw") if self.tie_roll_pitch else ("roll", "pitch", "yaw")
        return tuple(f"log10_{k}_{g}" for g in groups for k in ("q", "w"))

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.dim // 2
        lo = np.tile([_Q_BOX[0], _W_BOX[0]], n)
        hi = np.tile([_Q_BOX[1], _W_BOX[1]], n)
        return lo, hi

    def _groups(self) -> np.ndarray:
        # axis j -> group index
        return np.array([0, 0, 1]) if self.tie_roll_pitch else np.array([0, 1, 2])

    def x0(self) -> np.ndarray:
        """The base weights' point (roll and pitch tied: their geometric mean), clipped into the box."""
        Q = np.asarray(self.base.Q, dtype=float)
        q, w = np.log10(np.maximum(Q[0:3], 1e-300)), np.log10(np.maximum(Q[3:6], 1e-300))
        if self.tie_roll_pitch:
            q, w = np.array([q[:2].mean(), q[2]]), np.array([w[:2].mean(), w[2]])
        x = np.stack([q, w], axis=1).reshape(-1)
        lo, hi = self.bounds
        return np.clip(x, lo, hi)

    def axis_weights(self, X: np.ndarray) -> np.ndarray:
        """(P, d) points -> (P, 3 axes, 3) weights on (q_j, w_j, n_j)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        qw = 10.0 ** X.reshape(X.shape[0], -1, 2)[:, self._groups(), :]  # (P, 3, 2)
        n = np.broadcast_to(np.asarray(self.base.Q, dtype=float)[6:9], (X.shape[0], 3))
        return np.concatenate([qw, n[:, :, None]], axis=2)

    def weights(self, x: np.ndarray) -> Weights:
        """One point -> core Weights (Q (9,), R (3,) the base's)."""
        W = self.axis_weights(x)[0]
        return Weights(Q=np.concatenate([W[:, 0], W[:, 1], W[:, 2]]), R=np.array(self.base.R, dtype=float))
