"""Trim and bias of a recorded flight, and the constant disturbance torque that belongs to a plant.

Every log of the original EAGLE carries a constant tracking error (roll +1.0 to +1.9 deg, pitch
-1.1 to -1.4 deg on the shared logs): the airframe's imbalance, which an LQR without integral
action leaves as a steady error. Its RMS hides it; here it is told apart:

- `bias(flight)`: over the airborne part (review.flight: the ground spin-up left out), per body
  axis (roll, pitch, yaw) the mean tracking error in deg with a 95 % interval from one-second block
  means (neighbouring records are correlated), and the RMS of what remains (the error minus its
  mean), beside the RMS of the whole error;
- `trim(flight, params)`: in hover (airborne, the reference's roll and pitch within `HOVER_TILT_DEG`
  of their medians over the airborne part, rates below `HOVER_RATE`; not "within 5 deg of level": on
  the shared logs the pilot's reference sits 6-9 deg off level throughout, the stick trim, which is
  reported too), the mean of the vehicle observer's n_hat per axis (rps): the motor-speed
  offsets it needs to hold attitude, as a motor imbalance in % of the preset's hover speed n_h, per
  axis and per motor (core.params.MOTOR_MIX); and, where the log has them, the mean motor commands
  per motor in % of their mean (the same imbalance seen directly);
- `closed_loop_gain(params, design)`: G (3, 3), the steady tracking error (deg) of `design` flown on
  the plant `params` (the simulator, no noise) per N m of constant body torque; and
  `disturbance_torque(recorded, simulated, G)`: the torque d = G^-1 (recorded bias - what-if bias)
  that, added to that plant, makes the what-if's bias the recorded one. The disturbance is thus
  estimated together with the plant it is added to: the decimated fit's own d belongs to its
  (unidentified) Gamma_n and, added to the preset's plant, made the yaw what-if 15x worse.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..core import quaternion as quat
from ..core.design import Design
from ..core.gainset import Controller
from ..core.params import MOTOR_MIX, Parameters
from ..fit.numeric import t_ppf
from ..sim import SimOptions, replay
from ..sim.native import run_prepared
from ..sim.runner import prepare
from .flight import FlightLog
from .whatif import AXES, tracking_error_deg

__all__ = [
    "Bias",
    "Trim",
    "bias",
    "bias_of_errors",
    "trim",
    "closed_loop_gain",
    "disturbance_torque",
    "airborne",
    "HOVER_TILT_DEG",
    "HOVER_RATE",
    "MOTORS",
]

#: Hover: the reference's roll and pitch within this of their medians (deg) ...
HOVER_TILT_DEG = 5.0
#: ... and every body rate below this (rad/s).
HOVER_RATE = 0.5
#: Motor names in core.params.MOTOR_MIX order.
MOTORS = ("front-left", "rear-left", "rear-right", "front-right")
#: Torque of the closed-loop gain's test runs, N m (small: the loop stays linear).
_TEST_TORQUE = 0.01


def airborne(flight: FlightLog) -> tuple[int, int]:
    """[first, stop) sample indices of the flight's airborne part (its first FlightSpan; the whole
    log when it has no flight)."""
    if not flight.flights:
        return 0, len(flight)
    f = flight.flights[0]
    return f.air_start, f.air_stop


@dataclass(frozen=True)
class Bias:
    """Per axis (roll, pitch, yaw), deg: mean (the constant bias), lo/hi its 95 % interval, rms_rest
    the RMS of the error minus its mean, rms the RMS of the whole error; over `samples` records
    spanning `duration_s` from `start_s` (s, the log's clock)."""

    mean: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    rms_rest: np.ndarray
    rms: np.ndarray
    samples: int
    duration_s: float
    start_s: float

    def as_dict(self) -> dict:
        """JSON-ready, deg."""
        f = lambda x: float(x) if math.isfinite(float(x)) else None  # noqa: E731
        out: dict = {
            a: {
                "mean_deg": f(self.mean[j]),
                "ci95_deg": [f(self.lo[j]), f(self.hi[j])],
                "rms_rest_deg": f(self.rms_rest[j]),
                "rms_deg": f(self.rms[j]),
            }
            for j, a in enumerate(AXES)
        }
        out.update(samples=self.samples, duration_s=self.duration_s, start_s=self.start_s)
        return out


def bias_of_errors(t: np.ndarray, e: np.ndarray, block_s: float = 1.0) -> Bias:
    """`Bias` of tracking errors e (N, 3) deg at times t (N,) s (module doc).

    Parameters
    ----------
    t : ndarray (N,)
        Sample times, s.
    e : ndarray (N, 3)
        Tracking errors per body axis, deg.
    block_s : float
        Block length of the interval's block means, s.

    Returns
    -------
    Bias
        Mean, its 95 % interval, the RMS of the rest and of the whole, deg.
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(e, dtype=float)
    n = e.shape[0]
    if n == 0:
        nan = np.full(3, math.nan)
        return Bias(nan, nan, nan, nan, nan, 0, 0.0, math.nan)
    mean = e.mean(axis=0)
    rest = np.sqrt(np.mean((e - mean) ** 2, axis=0))
    rms = np.sqrt(np.mean(e**2, axis=0))
    block = np.floor((t - t[0]) / block_s).astype(np.int64)
    counts = np.bincount(block)
    keep = counts > 0
    sums = np.column_stack([np.bincount(block, weights=e[:, j]) for j in range(3)])[keep]
    means = sums / counts[keep, None]
    b = means.shape[0]
    if b >= 3:
        half = t_ppf(0.975, b - 1) * means.std(axis=0, ddof=1) / math.sqrt(b)
    else:
        half = np.full(3, math.inf)
    return Bias(mean, mean - half, mean + half, rest, rms, n, float(t[-1] - t[0]), float(t[0]))


def bias(flight: FlightLog) -> Bias:
    """The recorded tracking bias of `flight` over its airborne part (module doc).

    Parameters
    ----------
    flight : FlightLog
        One flight (`log.flight(i)`).

    Returns
    -------
    Bias
        deg per body axis.
    """
    a, b = airborne(flight)
    e = tracking_error_deg(flight.q_ref[a:b], flight.q[a:b])
    return bias_of_errors(flight.t[a:b], e)


@dataclass(frozen=True)
class Trim:
    """The hover trim of a flight (module doc): n_hat (3,) rps mean per axis and n_hat_pct (3,) in %
    of n_h; per_motor_pct (4,) MOTOR_MIX @ n_hat in % of n_h; motors_pct (4,) the mean motor
    commands in % of their mean, or None; n_h the preset's hover speed, rps; samples / duration_s
    of hover records; ref_deg (2,) the reference's median roll and pitch over the airborne part (the
    pilot's stick trim), deg; `refused` why there is no trim (too little hover), else None."""

    n_hat: np.ndarray
    n_hat_pct: np.ndarray
    per_motor_pct: np.ndarray
    motors_pct: np.ndarray | None
    motors_mean: np.ndarray | None
    n_h: float
    samples: int
    duration_s: float
    ref_deg: np.ndarray | None = None
    refused: str | None = None

    def as_dict(self) -> dict:
        """JSON-ready."""
        f = lambda v: None if v is None else [float(x) for x in v]  # noqa: E731
        return {
            "n_hat_rps": f(self.n_hat),
            "n_hat_pct_of_hover": f(self.n_hat_pct),
            "per_motor_pct_of_hover": None
            if self.refused
            else dict(zip(MOTORS, f(self.per_motor_pct) or [])),
            "motor_commands_pct_of_mean": None
            if self.motors_pct is None
            else dict(zip(MOTORS, f(self.motors_pct) or [])),
            "motor_commands_mean": None
            if self.motors_mean is None
            else dict(zip(MOTORS, f(self.motors_mean) or [])),
            "reference_roll_pitch_deg": f(self.ref_deg),
            "hover_speed_rps": self.n_h,
            "samples": self.samples,
            "duration_s": self.duration_s,
            "refused": self.refused,
        }


def trim(flight: FlightLog, params: Parameters, *, min_s: float = 2.0) -> Trim:
    """The hover trim of `flight` (module doc).

    Parameters
    ----------
    flight : FlightLog
        One flight.
    params : Parameters
        The preset (its hover speed n_h).
    min_s : float
        Least hover time for a trim, s.

    Returns
    -------
    Trim
        n_hat offsets and the motor imbalance they imply; `refused` says why when there is no hover.
    """
    a, b = airborne(flight)
    n_h = float(params.derived.n_h)
    ref = np.asarray(flight.q_ref[a:b], dtype=float)
    rp = np.degrees(quat.to_rpy(ref / np.linalg.norm(ref, axis=1, keepdims=True)))[:, :2]
    ref_deg = np.median(rp, axis=0) if rp.shape[0] else np.full(2, math.nan)
    level = np.all(np.abs(rp - ref_deg) <= HOVER_TILT_DEG, axis=1)
    calm = np.all(np.abs(flight.w[a:b]) < HOVER_RATE, axis=1)
    sel = np.flatnonzero(level & calm) + a
    nan3, nan4 = np.full(3, math.nan), np.full(4, math.nan)
    dt = np.diff(flight.t)
    dur = float(np.sum(dt[sel[sel < len(flight) - 1]])) if sel.size else 0.0
    if dur < min_s:
        return Trim(
            nan3,
            nan3,
            nan4,
            None,
            None,
            n_h,
            int(sel.size),
            dur,
            refused=f"{dur:.1f} s of hover (reference within {HOVER_TILT_DEG:g} deg of level, rates below "
            f"{HOVER_RATE:g} rad/s): at least {min_s:g} s needed",
        )
    n = flight.n_hat[sel].mean(axis=0)
    motors_pct = motors_mean = None
    if flight.motors is not None:
        motors_mean = flight.motors[sel].mean(axis=0)
        motors_pct = 100.0 * (motors_mean / motors_mean.mean() - 1.0)
    return Trim(
        n_hat=n,
        n_hat_pct=100.0 * n / n_h,
        per_motor_pct=100.0 * (MOTOR_MIX @ n) / n_h,
        motors_pct=motors_pct,
        motors_mean=motors_mean,
        n_h=n_h,
        samples=int(sel.size),
        duration_s=dur,
        ref_deg=ref_deg,
    )


def closed_loop_gain(
    params: Parameters, design: Design | Controller, options: SimOptions | None = None
) -> np.ndarray:
    """G (3, 3): steady tracking error (deg, roll/pitch/yaw) per N m of constant body torque.

    Parameters
    ----------
    params : Parameters
        The plant the torque is added to.
    design : Design or Controller
        The gains flown.
    options : SimOptions, optional
        The what-if's options (default: the named scenario sim.replay's, as review.whatif; noise is
        switched off here).

    Returns
    -------
    ndarray (3, 3)
        Column k: the error of a unit torque about body axis k, from the second half of 4 s of
        hover with 0.01 N m (the loop stays linear).
    """
    # the what-if's own loop (sim.replay: the vehicle's limits and observer) unless told otherwise
    named = replay(4.0)
    opts = dataclasses.replace(options or named.options, noise=False, process_noise=False)
    G = np.zeros((3, 3))
    pr = prepare(params, design, named.scenario, opts)
    for k in range(3):
        tq = np.zeros(3)
        tq[k] = _TEST_TORQUE
        res = run_prepared(dataclasses.replace(pr, torque=pr.torque + tq))
        e = tracking_error_deg(res.q_ref, res.q)
        G[:, k] = e[e.shape[0] // 2 :].mean(axis=0) / _TEST_TORQUE
    return G


def disturbance_torque(recorded: np.ndarray, simulated: np.ndarray, G: np.ndarray) -> np.ndarray:
    """d (3,) N m with G d = recorded - simulated bias (deg per axis; module doc).

    Parameters
    ----------
    recorded : ndarray (3,)
        The recorded bias, deg.
    simulated : ndarray (3,)
        The what-if's bias without a disturbance, deg.
    G : ndarray (3, 3)
        `closed_loop_gain`, deg per N m.

    Returns
    -------
    ndarray (3,)
        Body torque, N m.
    """
    return np.linalg.solve(
        np.asarray(G, dtype=float), np.asarray(recorded, float) - np.asarray(simulated, float)
    )
