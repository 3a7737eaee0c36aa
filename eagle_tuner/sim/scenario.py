"""Scenarios: initial attitude, timed reference setpoints (steps, sequences) and torque kicks.

A scenario is sampled onto the control grid t_k = k Ts, k = 0..N (N = round(duration fs)): the
reference q_ref[k] is the last setpoint with t <= t_k (upright before the first), and a kick adds
its torque on the whole samples from ceil(t fs) for ceil(duration fs) samples (at least one), the
same rounding as LoopStepper.kick. Steps are absolute per axis: "roll to 10 deg at 1 s" keeps the
pitch and yaw set so far, and the setpoint is the Z-Y-X quaternion of the three angles.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, cast

import numpy as np

from ..core.quaternion import from_rpy
from .plant import SimError

if TYPE_CHECKING:
    import numpy.typing as npt

__all__ = ["Scenario", "Setpoint", "Kick", "Axis", "AXES", "sample_scenario", "unit_quaternion"]

MAX_SAMPLES = 2_000_001  # about 2.3 h at 238 Hz; a SimResult row is ~40 floats
Axis = Literal["roll", "pitch", "yaw"]
AXES: tuple[str, ...] = ("roll", "pitch", "yaw")


def _time(field_name: str, v: object, *, positive: bool = False) -> float:
    if (
        isinstance(v, bool)
        or not isinstance(v, (int, float, np.floating, np.integer))
        or not math.isfinite(v)
        or v < 0
        or (positive and v == 0)
    ):
        raise SimError(field_name, v, "a finite time " + ("> 0 s" if positive else ">= 0 s"))
    return float(v)


def unit_quaternion(field_name: str, q: npt.ArrayLike) -> np.ndarray:
    """The one rule for a quaternion given to the simulator (scenarios, setpoints, the live stepper).

    Parameters
    ----------
    field_name : str
        What a SimError calls the value (``q0``, ``setpoint.q``, ``q_ref``).
    q : array_like (4,) or (3,)
        (w, x, y, z), any finite non-zero length; or a vector part (x, y, z) with |q| <= 1, whose
        q0 = +sqrt(1 - |q|^2) as in (2.12).

    Returns
    -------
    ndarray (4,), read-only
        The unit quaternion (w, x, y, z).

    Raises
    ------
    SimError
        Naming the field, the value and what was expected.
    """
    if type(q) is np.ndarray and q.shape == (4,) and q.dtype == np.float64:
        # the live stepper's 238 Hz case: a float array, checked without building arrays first
        nrm = math.sqrt(float(q @ q))
        if math.isfinite(nrm) and nrm >= _MIN_NORM:
            a = q / nrm
            a.setflags(write=False)
            return a
    try:
        a = np.array(q, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise SimError(field_name, q, "4 numbers (w, x, y, z) or a vector part (x, y, z)") from None
    if a.shape == (3,):
        s = float(a @ a)
        if not math.isfinite(s) or s > 1.0:
            raise SimError(field_name, a.tolist(), "a quaternion vector part with |q| <= 1")
        a = np.concatenate([[math.sqrt(1.0 - s)], a])
    if a.shape != (4,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < _MIN_NORM:
        raise SimError(field_name, a.tolist(), "a finite non-zero quaternion (w, x, y, z)")
    a = a / np.linalg.norm(a)
    a.setflags(write=False)
    return a


_MIN_NORM = 1e-6  # below this a quaternion has no direction to normalise to


@dataclass(frozen=True, eq=False)
class Setpoint:
    """From time t (s) on, the reference attitude is q (w, x, y, z; a (3,) vector part is accepted)."""

    t: float
    q: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "t", _time("setpoint.t", self.t))
        object.__setattr__(self, "q", unit_quaternion("setpoint.q", self.q))


@dataclass(frozen=True, eq=False)
class Kick:
    """A body torque (3,) N m held from t for duration s (a push, a gust, a knock)."""

    t: float
    duration: float
    torque: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "t", _time("kick.t", self.t))
        object.__setattr__(self, "duration", _time("kick.duration", self.duration, positive=True))
        tq = np.array(self.torque, dtype=float).reshape(-1) if np.ndim(self.torque) else np.zeros(0)
        if tq.shape != (3,) or not np.all(np.isfinite(tq)):
            raise SimError("kick.torque", self.torque, "3 finite numbers (N m about body x, y, z)")
        tq.setflags(write=False)
        object.__setattr__(self, "torque", tq)


@dataclass(frozen=True, eq=False)
class Scenario:
    """duration (s), initial attitude q0 and rate omega0 (rad/s), reference setpoints, kicks."""

    duration: float = 5.0
    q0: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    omega0: np.ndarray = field(default_factory=lambda: np.zeros(3))
    setpoints: tuple = ()
    kicks: tuple = ()
    name: str = ""

    def __post_init__(self) -> None:
        d = _time("duration", self.duration, positive=True)
        if d > 3600.0:
            raise SimError("duration", d, "at most 3600 s")
        object.__setattr__(self, "duration", d)
        object.__setattr__(self, "q0", unit_quaternion("q0", self.q0))
        w = np.array(self.omega0, dtype=float).reshape(-1)
        if w.shape != (3,) or not np.all(np.isfinite(w)):
            raise SimError("omega0", self.omega0, "3 finite numbers in rad/s")
        w.setflags(write=False)
        object.__setattr__(self, "omega0", w)
        sps = tuple(self.setpoints)
        for s in sps:
            if not isinstance(s, Setpoint):
                raise SimError("setpoints", s, "Setpoint(t, q) items")
        object.__setattr__(self, "setpoints", tuple(sorted(sps, key=lambda s: s.t)))
        ks = tuple(self.kicks)
        for k in ks:
            if not isinstance(k, Kick):
                raise SimError("kicks", k, "Kick(t, duration, torque) items")
        object.__setattr__(self, "kicks", ks)

    # -- constructors for the common cases ------------------------------------------------------------
    @classmethod
    def tilt(cls, q_vec: npt.ArrayLike, *, duration: float = 5.0) -> Scenario:
        """Release from the attitude with vector part q_vec (q0 = +sqrt(1 - |q|^2)) towards upright.

        Parameters
        ----------
        q_vec : array_like (3,)
            Quaternion vector part (x, y, z) of the initial attitude, |q_vec| <= 1 (2.12).
        duration : float
            Simulated time (s).

        Returns
        -------
        Scenario
            Named "tilt", reference upright throughout.
        """
        # __post_init__ turns the array-like into the validated (4,) ndarray the q0 field holds.
        return cls(duration=duration, q0=cast(np.ndarray, q_vec), name="tilt")

    @classmethod
    def steps(
        cls,
        steps: Iterable[tuple[str, float, float]],
        *,
        duration: float = 5.0,
        q0: npt.ArrayLike | None = None,
    ) -> Scenario:
        """Reference steps (axis, degrees, at_s): the axis's reference angle becomes `degrees` at `at_s`.

        Parameters
        ----------
        steps : iterable of (str, float, float)
            (axis in AXES, angle in deg within [-180, 180], time in s); angles hold until changed.
        duration : float
            Simulated time (s).
        q0 : array_like, optional
            Initial attitude (w, x, y, z) or its vector part; upright if None.

        Returns
        -------
        Scenario
            Named "steps", one setpoint per step (Z-Y-X angles to a quaternion).

        Raises
        ------
        SimError
            (field, value, expected) on an unknown axis, a bad angle or time.
        """
        angles = {a: 0.0 for a in AXES}
        setpoints = []
        for i, item in enumerate(sorted(steps, key=lambda s: _time("step.t", s[2]))):
            axis, deg, at = item
            if axis not in AXES:
                raise SimError(f"steps[{i}].axis", axis, f"one of {AXES}")
            if (
                isinstance(deg, bool)
                or not isinstance(deg, (int, float))
                or not math.isfinite(deg)
                or abs(deg) > 180
            ):
                raise SimError(f"steps[{i}].degrees", deg, "an angle in [-180, 180] deg")
            angles[axis] = float(deg)
            setpoints.append(Setpoint(at, from_rpy(*(math.radians(angles[a]) for a in AXES))))
        if q0 is None:
            return cls(duration=duration, setpoints=tuple(setpoints), name="steps")
        # As in `tilt`: __post_init__ validates the array-like q0 into the (4,) ndarray.
        return cls(duration=duration, q0=cast(np.ndarray, q0), setpoints=tuple(setpoints), name="steps")

    @classmethod
    def step(cls, axis: Axis, degrees: float, *, at: float = 0.5, duration: float = 5.0) -> Scenario:
        """One reference step on one axis.

        Parameters
        ----------
        axis : {"roll", "pitch", "yaw"}
            The axis stepped.
        degrees : float
            The new reference angle (deg).
        at : float
            When the step happens (s).
        duration : float
            Simulated time (s).

        Returns
        -------
        Scenario
            As `steps` with one step.
        """
        return cls.steps([(axis, degrees, at)], duration=duration)

    @classmethod
    def sequence(cls, setpoints: Iterable[tuple[float, object]], *, duration: float = 5.0) -> Scenario:
        """Timed setpoints [(t_s, q wxyz), ...].

        Parameters
        ----------
        setpoints : iterable of (float, array_like)
            (time in s, attitude (w, x, y, z) or its vector part).
        duration : float
            Simulated time (s).

        Returns
        -------
        Scenario
            Named "sequence".

        Raises
        ------
        SimError
            On a bad time or quaternion.
        """
        # Setpoint.__post_init__ turns any array-like q into the validated (4,) ndarray its field holds.
        points = tuple(Setpoint(t, cast(np.ndarray, q)) for t, q in setpoints)
        return cls(duration=duration, setpoints=points, name="sequence")

    def with_kick(self, t: float, duration: float, torque: npt.ArrayLike) -> Scenario:
        """This scenario with one more torque disturbance.

        Parameters
        ----------
        t : float
            When the kick starts (s).
        duration : float
            How long it acts (s).
        torque : array_like (3,)
            Torque about body x, y, z (N m).

        Returns
        -------
        Scenario
            A copy with the kick added (named "kick" if it had no name).
        """
        return Scenario(
            duration=self.duration,
            q0=self.q0,
            omega0=self.omega0,
            setpoints=self.setpoints,
            # Kick.__post_init__ turns the array-like torque into the validated (3,) ndarray.
            kicks=self.kicks + (Kick(t, duration, cast(np.ndarray, torque)),),
            name=self.name or "kick",
        )


def sample_scenario(sc: Scenario, fs: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t (N+1,), q_ref (N+1, 4), torque (N+1, 3)) on the control grid (module doc).

    Parameters
    ----------
    sc : Scenario
        Setpoints (from t in s, attitude (w, x, y, z)), kicks (N m over s) and duration (s).
    fs : float
        Control sample rate (Hz); N = round(duration fs).

    Returns
    -------
    t : ndarray (N+1,)
        Sample times k / fs (s).
    q_ref : ndarray (N+1, 4)
        The reference attitude (w, x, y, z) at each sample.
    torque : ndarray (N+1, 3)
        The body disturbance torque (N m) held over each sample.

    Raises
    ------
    SimError
        If the run would exceed MAX_SAMPLES samples.
    """
    n = int(round(sc.duration * fs))
    if n + 1 > MAX_SAMPLES:
        raise SimError(
            "duration",
            sc.duration,
            f"at most {MAX_SAMPLES - 1} samples at {fs:g} Hz "
            f"({(MAX_SAMPLES - 1) / fs:g} s): the arrays would not fit comfortably in memory",
        )
    t = np.arange(n + 1) / fs
    qref = np.zeros((n + 1, 4))
    qref[:, 0] = 1.0
    for s in sc.setpoints:
        k0 = int(math.ceil(s.t * fs - 1e-9))
        if k0 <= n:
            qref[k0:] = s.q
    torque = np.zeros((n + 1, 3))
    for kick in sc.kicks:
        k0 = int(math.ceil(kick.t * fs - 1e-9))
        k1 = k0 + max(1, int(math.ceil(kick.duration * fs - 1e-9)))
        if k0 <= n:
            torque[k0 : min(k1, n + 1)] += kick.torque
    return t, qref, torque
