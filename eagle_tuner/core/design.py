"""Discrete LQR and Kalman observer design for the linearised attitude model (2.15), (2.16).

Pipeline (one call of `design`, fast enough to run on every slider event):

1. ZOH discretisation at fs: ``[Ad Bd; 0 I] = expm([A B; 0 0] Ts)``, Ts = 1/fs, written out in closed
   form per axis chain (`discretise_axes`; `discretise` is the matrix exponential itself).
2. Controllability of (Ad, Bd) and observability of (Cd, Ad), which the seed claims below (2.15)
   and (2.16).
3. LQR: X = Ad' X Ad - Ad' X Bd (R + Bd' X Bd)^-1 Bd' X Ad + Q,  K = (R + Bd' X Bd)^-1 Bd' X Ad,
   so that u = -K (x - x_ref) minimises sum x'Qx + u'Ru.
4. Kalman observer, process noise through the input (G = Bd, covariance W = diag(process)) and
   sensor noise V = diag(sensor) on y = (q1, q2, q3, wx, wy, wz):
   S = Ad S Ad' - Ad S Cd' (Cd S Cd' + V)^-1 Cd S Ad' + Bd W Bd'  (a-priori covariance), and
   - ``predictor`` gain  L = Ad S Cd' (Cd S Cd' + V)^-1  (python-control's `dlqe` returns this one),
     error dynamics Ad - L Cd;
   - ``current`` (filter) gain  L = S Cd' (Cd S Cd' + V)^-1, error dynamics (I - L Cd) Ad.
   The forms are those of docs/protocol.md.

With diagonal weights the model is three independent axes, so both Riccati equations split into six
3x3 problems, solved together by one batched symplectic eigendecomposition (`solve_dare_stack`):
about 0.1 ms where two calls of `scipy.linalg.solve_discrete_are` take 1.4 ms, agreeing with them
to ~1e-12 (tests/test_design.py). The gains, the checks of step 2 and the poles are computed on
the three 3-state chains too (`_design_axes`) and scattered into the 9-state matrices at the end. A pair that is not stabilisable, or weights that are not positive
(semi)definite, raise `DesignError` rather than return a NaN gain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .errors import FieldError
from .gainset import Controller
from .model import _AXES, _AXIS_ROWS, C_D, _scatter_axes, discretise_axes, linearise
from .params import Derived, Parameters
from .vehicle_loop import LOOP_HZ

__all__ = [
    "DesignError",
    "Weights",
    "ObserverSpec",
    "ControlSpec",
    "Design",
    "design",
    "solve_dare_stack",
    "is_controllable",
    "is_observable",
    "splits_per_axis",
]

ObserverForm = Literal["predictor", "current"]
OBSERVER_FORMS: tuple[str, ...] = ("predictor", "current")


class DesignError(FieldError, ValueError):
    """The design cannot be made: carries the field, the value and what was expected."""


def _vector(name: str, value: object, n: int, *, positive: bool, allow_zero: bool = False) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise DesignError(name, value, f"{n} numbers") from None
    if arr.shape != (n,):
        raise DesignError(name, value, f"{n} numbers (got {arr.size})")
    what = "finite numbers >= 0" if allow_zero else "finite numbers > 0"
    for i, v in enumerate(arr):
        if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
            raise DesignError(f"{name}[{i}]", float(v), what)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Weights:
    """Diagonal LQR weights: Q (9,) on (q1..q3, wx..wz, nx..nz), positive semidefinite; R (3,), positive."""

    Q: np.ndarray
    R: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "Q", _vector("control.Q", self.Q, 9, positive=True, allow_zero=True))
        object.__setattr__(self, "R", _vector("control.R", self.R, 3, positive=True))
        if not np.any(self.Q[:3] > 0.0):
            raise DesignError(
                "control.Q", self.Q.tolist(), "a positive weight on at least one attitude state q1..q3"
            )


@dataclass(frozen=True)
class ControlSpec:
    """Sampling rate fs (Hz), LQR weights and the symmetric input limits u_max (3,) the vehicle saturates to."""

    fs: float = LOOP_HZ
    weights: Weights = field(default_factory=lambda: Weights(np.ones(9), np.ones(3)))
    u_max: np.ndarray = field(default_factory=lambda: np.array([0.2, 0.2, 0.1]))

    def __post_init__(self) -> None:
        fs = self.fs
        if (
            isinstance(fs, bool)
            or not isinstance(fs, (int, float, np.floating))
            or not math.isfinite(fs)
            or not 1.0 <= fs <= 10000.0
        ):
            raise DesignError("control.fs", fs, "a sample rate in [1, 10000] Hz")
        object.__setattr__(self, "fs", float(fs))
        u_max = _vector("control.u_max", self.u_max, 3, positive=True)
        if np.any(u_max > 1.0):
            raise DesignError(
                "control.u_max", u_max.tolist(), "limits in (0, 1] (fractions of full throttle)"
            )
        object.__setattr__(self, "u_max", u_max)


@dataclass(frozen=True)
class ObserverSpec:
    """Kalman variances: process (3,) on the inputs (through G = Bd), sensor (6,) on q1..q3, wx..wz."""

    process: np.ndarray = field(default_factory=lambda: np.array([1e-4, 1e-4, 1e-6]))
    sensor: np.ndarray = field(default_factory=lambda: np.array([7.6e-5] * 3 + [0.005] * 3))
    form: ObserverForm = "predictor"

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "process", _vector("observer.process", self.process, 3, positive=True, allow_zero=True)
        )
        object.__setattr__(self, "sensor", _vector("observer.sensor", self.sensor, 6, positive=True))
        if self.form not in OBSERVER_FORMS:
            raise DesignError("observer.form", self.form, f"one of {OBSERVER_FORMS}")


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def _rank(M: np.ndarray) -> int:
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > s[0] * max(M.shape) * 1e-12))


def is_controllable(A: np.ndarray, B: np.ndarray) -> bool:
    """Kalman rank test on [B, AB, ..., A^(n-1) B], columns scaled per block for conditioning.

    Parameters
    ----------
    A : ndarray (n, n)
        State matrix (continuous or discrete; the test is the same).
    B : ndarray (n, m)
        Input matrix.

    Returns
    -------
    bool
        True if the controllability matrix has full rank n (singular values above 1e-12 of the largest).
    """
    n = A.shape[0]
    blocks, blk = [], B
    for _ in range(n):
        blocks.append(blk / max(np.linalg.norm(blk), 1e-300))
        blk = A @ blk
    return _rank(np.hstack(blocks)) == n


def is_observable(C: np.ndarray, A: np.ndarray) -> bool:
    """Kalman rank test for observability: (C, A) is observable iff (A', C') is controllable.

    Parameters
    ----------
    C : ndarray (p, n)
        Output matrix, e.g. Cd of (2.16).
    A : ndarray (n, n)
        State matrix.

    Returns
    -------
    bool
        True if the observability matrix has full rank n.
    """
    return is_controllable(A.T, C.T)


def solve_dare_stack(A: np.ndarray, G: np.ndarray, H: np.ndarray) -> np.ndarray:
    """Stabilising solutions of stacked DAREs  X = A' X (I + G X)^-1 A + H.

    ``A, G, H`` have shape (k, n, n), with G = B R^-1 B' and H = Q symmetric positive semidefinite
    and A invertible (always so for a ZOH ``Ad = expm(A Ts)``). Uses the symplectic matrix

        Z = [[A + G A^-T H, -G A^-T], [-A^-T H, A^-T]],

    whose eigenvalues come in pairs (lambda, 1/lambda); the eigenvectors [U1; U2] of the n stable
    ones give X = U2 U1^-1 (Pappas, Laub and Sandell 1980). One batched eigendecomposition for all
    k problems costs about as much as a single small numpy call chain, which is what makes the
    design fast enough for every slider event.

    Parameters
    ----------
    A : ndarray (k, n, n)
        Discrete state matrices (invertible).
    G : ndarray (k, n, n)
        B R^-1 B' for each problem (symmetric positive semidefinite).
    H : ndarray (k, n, n)
        State weights Q for each problem (symmetric positive semidefinite).

    Returns
    -------
    ndarray (k, n, n)
        The stabilising solutions X, symmetrised.

    Raises
    ------
    RuntimeError
        If an eigenvalue lies on the unit circle (the pair is not stabilisable or detectable) or the
        result is not finite.
    """
    k, n, _ = A.shape
    Ait = np.swapaxes(np.linalg.inv(A), 1, 2)
    GAit = G @ Ait
    Z = np.empty((k, 2 * n, 2 * n))
    Z[:, :n, :n] = A + GAit @ H
    Z[:, :n, n:] = -GAit
    Z[:, n:, :n] = -Ait @ H
    Z[:, n:, n:] = Ait
    lam, U = np.linalg.eig(Z)
    mag = np.abs(lam)
    order = np.argsort(mag, axis=1)
    inner = np.take_along_axis(mag, order[:, n - 1 : n + 1], axis=1)
    if not np.all((inner[:, 0] < 1.0 - 1e-10) & (inner[:, 1] > 1.0 + 1e-10)):
        raise RuntimeError("a closed-loop eigenvalue lies on the unit circle")
    Us = np.take_along_axis(U, order[:, None, :n], axis=2)
    U1, U2 = Us[:, :n, :], Us[:, n:, :]
    # X = U2 U1^-1  <=>  U1' X' = U2'
    X = np.swapaxes(np.linalg.solve(np.swapaxes(U1, 1, 2), np.swapaxes(U2, 1, 2)), 1, 2).real
    if not np.isfinite(X).all():
        raise RuntimeError("the Riccati solution is not finite")
    return 0.5 * (X + np.swapaxes(X, 1, 2))


@dataclass(frozen=True, eq=False)
class Design:
    """One immutable design: the discrete model, the gains and what a user reads off them."""

    params: Parameters
    control: ControlSpec
    observer_spec: ObserverSpec
    A: np.ndarray  #: continuous (2.15), 9x9
    B: np.ndarray  #: continuous (2.15), 9x3
    Ad: np.ndarray  #: ZOH at fs, 9x9
    Bd: np.ndarray  #: ZOH at fs, 9x3
    Cd: np.ndarray  #: (2.16), 6x9
    K: np.ndarray  #: LQR gain 3x9, u = -K (xhat - x_ref)
    L: np.ndarray  #: observer gain 9x6 in the form `observer`
    L_predictor: np.ndarray
    L_current: np.ndarray
    P: np.ndarray  #: control Riccati solution
    S: np.ndarray  #: estimator a-priori covariance
    poles: np.ndarray  #: eigenvalues of Ad - Bd K
    observer_poles: np.ndarray  #: eigenvalues of the estimator error dynamics
    controllable: bool
    observable: bool

    @property
    def derived(self) -> Derived:
        """The plant's model constants (2.2), (2.4), (2.7)."""
        return self.params.derived

    @property
    def fs(self) -> float:
        """Sample rate of the discrete model and the loop (Hz)."""
        return self.control.fs

    @property
    def Ts(self) -> float:
        """Sample period 1/fs (s)."""
        return 1.0 / self.control.fs

    @property
    def observer(self) -> ObserverForm:
        """The observer form, "predictor" or "current"."""
        return self.observer_spec.form

    @property
    def u_max(self) -> np.ndarray:
        """Per-axis input limits (3,), fractions of full throttle."""
        return self.control.u_max

    @property
    def spectral_radius(self) -> float:
        """Largest |pole| of the state-feedback closed loop Ad - Bd K (< 1: stable)."""
        return float(np.max(np.abs(self.poles)))

    @property
    def observer_spectral_radius(self) -> float:
        """Largest |pole| of the estimator error dynamics (< 1: stable)."""
        return float(np.max(np.abs(self.observer_poles)))

    def controller(self) -> Controller:
        """The numbers a vehicle runs (`gainset.Controller`).

        Returns
        -------
        Controller
            fs (Hz), Ad, Bd, Cd, K, L, the observer form and u_max (fractions of full throttle).
        """
        return Controller(
            fs=self.fs,
            Ad=self.Ad,
            Bd=self.Bd,
            Cd=self.Cd,
            K=self.K,
            L=self.L,
            observer=self.observer,
            u_max=self.u_max,
        )


def _axis_blocks(Ad: np.ndarray, Bd: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Per-axis blocks (3, 3, 3) and (3, 3, 1) of (Ad, Bd) in the order (q_j, w_j, n_j), or None.

    With diagonal inertia, Gamma_n, Gamma_u (2.7) and diagonal weights, (2.15) is three independent
    3-state chains q_j <- w_j <- n_j <- u_j, and so are both Riccati equations. Solving them as six
    stacked 3x3 problems is exact and several times faster than the coupled 9x9 pair. The matrix
    exponential keeps the off-block entries exactly zero, which is what is checked here.
    """
    a = Ad[_AXES[:, :, None], _AXES[:, None, :]]  # (3 axes, 3, 3)
    b = Bd[_AXES[:, :, None], np.arange(3)[None, None, :]]  # (3 axes, 3, 3 inputs)
    mask = np.zeros((3, 3, 3), dtype=bool)
    mask[np.arange(3), :, np.arange(3)] = True
    if np.count_nonzero(Ad) != np.count_nonzero(a) or np.count_nonzero(b[~mask]) != 0:
        return None
    return a, b[np.arange(3), :, np.arange(3)][:, :, None]


def splits_per_axis(Ad: np.ndarray, Bd: np.ndarray) -> bool:
    """Whether `design` solves the Riccati equations of (Ad, Bd) as three per-axis 3-state problems.

    Parameters
    ----------
    Ad : numpy.ndarray
        (9, 9) discrete state matrix of (2.15) on x = (q1..q3, wx..wz, nx..nz).
    Bd : numpy.ndarray
        (9, 3) discrete input matrix of (2.15) on u = (ux, uy, uz), fractions of full throttle.

    Returns
    -------
    bool
        True if every entry coupling two axes is exactly zero (diagonal inertia, Gamma_n, Gamma_u),
        so the per-axis solution is exact (with the measurement matrix of (2.16)); False for any
        coupling, however small: then the coupled 9x9 pair is solved.
    """
    return _axis_blocks(Ad, Bd) is not None


_Y_AXES = np.array([[0, 3], [1, 4], [2, 5]])  # axis j's measurements (q_j, w_j) in y
_C_AXIS = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # y_j = (q_j, w_j) of one axis, from (2.16)


def _design_axes(
    a: np.ndarray, b: np.ndarray, Q: np.ndarray, R: np.ndarray, W: np.ndarray, V: np.ndarray, form: str
) -> tuple[Any, ...]:
    """Both Riccati equations, the gains and the poles of the three per-axis chains, batched.

    Returns (controllable, observable, P, S, K, L_predictor, L_current, poles, observer_poles) with
    per-axis arrays: P, S (3, 3, 3), K (3, 3), L (3, 3, 2) on y_j = (q_j, w_j), poles (9,) each;
    P and the rest None when the pair is not controllable or not observable, the poles None when a
    gain is not finite.
    """
    bc = b[:, :, None]
    ab = a @ bc
    ctrb = np.concatenate([bc, ab, a @ ab], axis=2)
    c = _C_AXIS
    obsv = np.concatenate([np.broadcast_to(c, (3, 2, 3)), c @ a, c @ a @ a], axis=1)
    s_c = np.linalg.svd(ctrb / np.linalg.norm(ctrb, axis=1, keepdims=True), compute_uv=False)
    s_o = np.linalg.svd(obsv, compute_uv=False)
    controllable = bool(np.all(s_c[:, -1] > s_c[:, 0] * 1e-11))
    observable = bool(np.all(s_o[:, -1] > s_o[:, 0] * 1e-11))
    if not (controllable and observable):
        return controllable, observable, None, None, None, None, None, None, None
    at = np.swapaxes(a, 1, 2)
    bb = bc * b[:, None, :]  # b b' per axis
    qa = Q.reshape(3, 3).T  # per axis: (q_j, w_j, n_j) weights
    va = V.reshape(2, 3).T  # per axis: (q_j, w_j) sensor variances
    G = np.zeros((6, 3, 3))
    G[:3] = bb / R[:, None, None]
    G[3:, 0, 0], G[3:, 1, 1] = 1.0 / va[:, 0], 1.0 / va[:, 1]  # C' V^-1 C
    H = np.zeros((6, 3, 3))
    H[:3, _I3, _I3] = qa
    H[3:] = bb * W[:, None, None]
    X = solve_dare_stack(np.concatenate([a, at]), G, H)
    P, S = X[:3], X[3:]
    Pb = P @ bc  # (3, 3, 1)
    K = (np.swapaxes(Pb, 1, 2) @ a)[:, 0, :] / (R + (b[:, None, :] @ Pb)[:, 0, 0])[:, None]
    innov = S[:, :2, :2] + va[:, :, None] * _I2  # Cd S Cd' + V per axis
    L_current = np.swapaxes(np.linalg.solve(innov, np.swapaxes(S[:, :, :2], 1, 2)), 1, 2)
    L_predictor = a @ L_current
    if not (np.isfinite(K).all() and np.isfinite(L_current).all()):
        return True, True, P, S, K, L_predictor, L_current, None, None
    closed = np.empty((6, 3, 3))
    closed[:3] = a - bc * K[:, None, :]
    if form == "predictor":
        closed[3:] = a
        closed[3:, :, :2] -= L_predictor  # Ad - L Cd
    else:
        closed[3:] = a - L_current @ a[:, :2, :]  # (I - L Cd) Ad
    ev = np.linalg.eigvals(closed)
    return True, True, P, S, K, L_predictor, L_current, ev[:3].reshape(-1), ev[3:].reshape(-1)


_I2 = np.eye(2)
_I3 = np.arange(3)


def design(params: Parameters, control: ControlSpec, observer: ObserverSpec | None = None) -> Design:
    """Discretise (2.15) at ``control.fs`` and design the LQR gain and the Kalman observer gain.

    Parameters
    ----------
    params : Parameters
        The physical plant (SI units); its derived constants (2.2), (2.4), (2.7) give (2.15).
    control : ControlSpec
        Sample rate fs (Hz), LQR weights Q (9,) on (q, w, n) and R (3,) on u, and u_max (3,)
        (fractions of full throttle).
    observer : ObserverSpec, optional
        Kalman variances (process (3,) on u, sensor (6,) on q1..q3 and wx..wz in rad^2 and
        (rad/s)^2) and the observer form; the defaults of ObserverSpec if None.

    Returns
    -------
    Design
        Ad, Bd, Cd of (2.15), (2.16) at Ts = 1/fs, the gain K (3, 9), the observer gain L (9, 6) in
        the chosen form, the Riccati solutions and the closed-loop and estimator poles.

    Raises
    ------
    DesignError
        (field, value, expected) if a DARE has no stabilising solution, the pair is not
        controllable or observable, a gain is not finite, or the closed loop or the observer is
        not stable.
    """
    observer = observer if observer is not None else ObserverSpec()
    d = params.derived
    A, B = linearise(d)
    a, b = discretise_axes(d, 1.0 / control.fs)
    Q, R = control.weights.Q, control.weights.R
    V = observer.sensor
    try:
        with np.errstate(over="ignore", invalid="ignore"):  # extreme weights: an error below, no warning
            controllable, observable, P, S, Ka, Lp, Lc, poles, observer_poles = _design_axes(
                a, b, Q, R, observer.process, V, observer.form
            )
    except (RuntimeError, np.linalg.LinAlgError, FloatingPointError, ValueError) as e:
        # LinAlgError: weights like Q = 1e308 overflow the Hamiltonian to inf; a refusal, not a crash
        raise DesignError(
            "control.Q",
            Q.tolist(),
            f"weights for which the Riccati equations have a stabilising solution ({e})",
        ) from None
    if not controllable:
        raise DesignError(
            "params", "(Ad, Bd)", "a controllable pair (2.15): check inertias and motor constants"
        )
    if not observable:
        raise DesignError("params", "(Cd, Ad)", "an observable pair (2.16)")
    if poles is None:
        raise DesignError("control.Q", Q.tolist(), "weights that give finite gains")
    if np.max(np.abs(poles)) >= 1.0:
        raise DesignError("control.Q", Q.tolist(), "weights that give a stable closed loop")
    if np.max(np.abs(observer_poles)) >= 1.0:
        raise DesignError("observer.sensor", V.tolist(), "variances that give a stable observer")
    K = np.zeros((3, 9))
    K[_AXIS_ROWS, _AXES] = Ka
    L_predictor, L_current = np.zeros((9, 6)), np.zeros((9, 6))
    L_predictor[_AXES[:, :, None], _Y_AXES[:, None, :]] = Lp
    L_current[_AXES[:, :, None], _Y_AXES[:, None, :]] = Lc
    L = L_predictor if observer.form == "predictor" else L_current
    Bd = np.zeros((9, 3))
    Bd[_AXES, _AXIS_ROWS] = b
    Cd = np.array(C_D)
    return Design(
        params=params,
        control=control,
        observer_spec=observer,
        A=_frozen(A),
        B=_frozen(B),
        Ad=_frozen(_scatter_axes(a)),
        Bd=_frozen(Bd),
        Cd=_frozen(Cd),
        K=_frozen(K),
        L=_frozen(L),
        L_predictor=_frozen(L_predictor),
        L_current=_frozen(L_current),
        P=_frozen(_scatter_axes(P)),
        S=_frozen(_scatter_axes(S)),
        poles=_frozen(poles),
        observer_poles=_frozen(observer_poles),
        controllable=controllable,
        observable=observable,
    )
