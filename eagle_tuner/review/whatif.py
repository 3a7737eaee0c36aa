"""What if: a design flown by the nonlinear simulator on a recorded flight's own references.

`what_if(flight, params, controller)` simulates (eagle_tuner.sim, docs/simulator.md) from the
flight's first attitude and rates, with the reference the flight recorded held between records
(q_ref[k] on the 238 Hz grid is the last record's at or before t_k), for the flight's duration;
measurement noise, observer and saturation as `SimOptions` (default: the named scenario
`sim.replay`'s, the vehicle's loop as every tool flies it: noise on, the design's observer, u_max
then the motor limits), plus an optional constant disturbance torque (N m; a fitted one says
what the airframe's imbalance does to the design).

The scenario is `sim.replay(duration, q0, omega0)`'s; the reference sequence is put on
its prepared grid directly (`sim.runner.prepare` then the reference array) because a
`Scenario.sequence` of ~10^4 setpoints costs O(setpoints x samples) to sample. It is flown by
`sim.native` (the simulator's loop built from C; numba where no C compiler is found): a command that
reviews one log then does not pay numba's start, ~1.2 s of CPU for 0.1 s of work.

Tracking metrics (`Tracking`, per body axis roll/pitch/yaw), for the recording and the simulation:

- tracking error: the rotation vector of q_e = q_ref* (x) q (the sign giving q_e0 >= 0: the error the
  controller sees), deg per body axis; no Euler-angle wrap-around;
- rms_err_deg, peak_err_deg: RMS and largest |error| over the samples;
- rms_u: RMS of the axis's input (fraction of full throttle);
- saturated_share: fraction of samples where the axis's input was limited. Simulated: the
  simulator's flags. Recorded: |u_j| >= 0.999 u_max_j (the controller's) or a motor command
  outside (0.001, 0.999) (the physical limit; it takes every axis).

The recording's metrics are over its records (~34 Hz for a firmware log), the simulation's over its
238 Hz samples; both are time averages of the same quantity.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..core.design import Design
from ..core.gainset import Controller
from ..core.params import Parameters
from ..sim import SimOptions, replay
from ..sim.native import run_prepared
from ..sim.result import SimResult
from ..sim.runner import as_controller, prepare
from .flight import FlightError, FlightLog

__all__ = [
    "Tracking",
    "WhatIf",
    "what_if",
    "tracking",
    "tracking_error_deg",
    "recorded_saturation",
    "AXES",
    "MAX_SPAN_S",
]

AXES = ("roll", "pitch", "yaw")
#: The longest flight the what-if simulates: the simulator's longest scenario (sim.Scenario's
#: duration limit; tests/test_review_time_bounds.py checks that the two agree). A longer one is
#: refused in one line (FlightError) naming its span, not a SimError traceback.
MAX_SPAN_S = 3600.0


@dataclass(frozen=True)
class Tracking:
    """Per-axis (roll, pitch, yaw) tracking metrics (module doc); arrays of 3."""

    rms_err_deg: np.ndarray
    peak_err_deg: np.ndarray
    rms_u: np.ndarray
    saturated_share: np.ndarray
    samples: int
    duration_s: float

    def as_dict(self) -> dict:
        """{"roll": {...}, "pitch": ..., "yaw": ..., "samples", "duration_s"}; finite numbers or None."""
        out: dict = {}
        for j, a in enumerate(AXES):
            out[a] = {
                "rms_err_deg": _num(self.rms_err_deg[j]),
                "peak_err_deg": _num(self.peak_err_deg[j]),
                "rms_u": _num(self.rms_u[j]),
                "saturated_share": _num(self.saturated_share[j]),
            }
        out["samples"] = self.samples
        out["duration_s"] = _num(self.duration_s)
        return out


def _num(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def tracking_error_deg(q_ref: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(N, 3) rotation vector of q_ref* (x) q in body axes, deg (module doc); quaternions (w, x, y, z).

    Column arithmetic (no np.cross / norm temporaries): 81,000 rows in ~10 ms."""
    r = np.asarray(q_ref, dtype=float)
    q = np.asarray(q, dtype=float)
    rw, rx, ry, rz = r[:, 0], r[:, 1], r[:, 2], r[:, 3]
    qw, qx, qy, qz = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    inv = 1.0 / np.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
    # conj(r) (x) q = (rw qw + rv.qv, rw qv - qw rv - rv x qv)
    ew = (rw * qw + rx * qx + ry * qy + rz * qz) * inv
    ex = (rw * qx - qw * rx - (ry * qz - rz * qy)) * inv
    ey = (rw * qy - qw * ry - (rz * qx - rx * qz)) * inv
    ez = (rw * qz - qw * rz - (rx * qy - ry * qx)) * inv
    sign = np.where(ew < 0, -1.0, 1.0)
    ew = ew * sign
    s = np.sqrt(ex * ex + ey * ey + ez * ez)
    angle = 2.0 * np.arctan2(s, ew)
    small = s < 1e-12
    scale = sign * np.degrees(np.where(small, 2.0, angle / np.where(small, 1.0, s)))
    return np.column_stack([ex * scale, ey * scale, ez * scale])


def tracking(
    q_ref: np.ndarray,
    q: np.ndarray,
    u: np.ndarray,
    saturated: np.ndarray,
    t: np.ndarray | None = None,
) -> Tracking:
    """Tracking metrics of the module doc from (N, 4) q_ref, q, (N, 3) u and saturated flags."""
    e = tracking_error_deg(q_ref, q)
    n = e.shape[0]
    if n == 0:
        nan = np.full(3, math.nan)
        return Tracking(nan, nan, nan, nan, 0, 0.0)
    u = np.asarray(u, dtype=float)
    dur = float(t[-1] - t[0]) if t is not None and len(t) else 0.0
    return Tracking(
        rms_err_deg=np.sqrt(np.mean(e**2, axis=0)),
        peak_err_deg=np.max(np.abs(e), axis=0),
        rms_u=np.sqrt(np.mean(u**2, axis=0)),
        saturated_share=np.mean(np.asarray(saturated, dtype=bool), axis=0),
        samples=n,
        duration_s=dur,
    )


def recorded_saturation(flight: FlightLog, u_max: np.ndarray) -> np.ndarray:
    """(N, 3) bool: the recorded input limited on each axis (module doc)."""
    u = np.asarray(flight.u)
    sat = np.abs(u) >= 0.999 * np.asarray(u_max, dtype=float)
    if flight.motors is not None:
        m = np.asarray(flight.motors)
        physical = np.any((m <= 0.001) | (m >= 0.999), axis=1)
        sat |= physical[:, None]
    return sat


@dataclass(frozen=True, eq=False)
class WhatIf:
    """The simulated flight (arrays on the 238 Hz grid, t on the recording's clock) and the metrics.

    t (M,) s; q (M, 4) wxyz; omega (M, 3) rad/s; u (M, 3); q_ref (M, 4) the reference flown;
    saturated (M, 3); recorded / simulated: Tracking; verdict "stable" | "diverged", diverged_at_s
    on the recording's clock; disturbance_Nm (3,) the constant torque added; sim: the SimResult.
    """

    t: np.ndarray
    q: np.ndarray
    omega: np.ndarray
    u: np.ndarray
    q_ref: np.ndarray
    saturated: np.ndarray
    recorded: Tracking
    simulated: Tracking
    verdict: str
    diverged_at_s: float | None
    disturbance_Nm: np.ndarray
    sim: SimResult

    def as_dict(self) -> dict:
        """JSON-ready summary (no arrays): the two Tracking tables, verdict, disturbance."""
        return {
            "recorded": self.recorded.as_dict(),
            "simulated": self.simulated.as_dict(),
            "verdict": self.verdict,
            "diverged_at_s": None if self.diverged_at_s is None else _num(self.diverged_at_s),
            "disturbance_Nm": [_num(x) for x in self.disturbance_Nm],
        }


def reference_on_grid(flight: FlightLog, t_grid: np.ndarray) -> np.ndarray:
    """q_ref (M, 4) at times t_grid (s, the flight's clock): the last record's at or before each."""
    q = np.asarray(flight.q_ref)
    q = q / np.sqrt(np.einsum("ij,ij->i", q, q))[:, None]  # on the records: ~7x fewer rows than the grid
    i = np.searchsorted(flight.t, t_grid, side="right") - 1
    np.clip(i, 0, len(flight) - 1, out=i)
    return q[i]


def what_if(
    flight: FlightLog,
    params: Parameters,
    controller: Design | Controller,
    *,
    options: SimOptions | None = None,
    disturbance_Nm: npt.ArrayLike | None = None,
) -> WhatIf:
    """Fly `controller` on `params` with the flight's references (module doc).

    flight: the samples to replay (usually `log.flight(i)`); params: the plant simulated;
    controller: a Design (its observer variances for the noise) or a Controller; disturbance_Nm:
    (3,) constant body torque, N m (default none).
    """
    if not isinstance(flight, FlightLog):
        raise FlightError("flight", type(flight).__name__, "a review.FlightLog")
    if len(flight) < 2 or flight.span_s <= 0:
        raise FlightError("flight", f"{len(flight)} samples", "at least two samples spanning time")
    if flight.span_s > MAX_SPAN_S:
        raise FlightError(
            "flight span (s)",
            float(f"{flight.span_s:.6g}"),
            f"at most {MAX_SPAN_S:g} s to simulate (the simulator's limit; this one from t = "
            f"{float(flight.t[0]):.6g} to {float(flight.t[-1]):.6g} s): review one flight or a shorter part",
        )
    if np.linalg.norm(flight.q_ref, axis=1).min() < 1e-6:
        k = int(np.argmin(np.linalg.norm(flight.q_ref, axis=1)))
        raise FlightError(f"q_ref[{k}]", flight.q_ref[k].tolist(), "a non-zero reference quaternion")
    tau = np.zeros(3) if disturbance_Nm is None else np.asarray(disturbance_Nm, dtype=float).reshape(-1)
    if tau.shape != (3,) or not np.all(np.isfinite(tau)):
        raise FlightError("disturbance_Nm", disturbance_Nm, "3 finite torques in N m")
    t0 = float(flight.t[0])
    # The named replay scenario: the vehicle's loop (u_max then the motors, its observer) with
    # noise on, as every tool flies it unless `options` says otherwise.
    named = replay(flight.span_s, flight.q[0], flight.w[0], noise=True)
    pr = prepare(params, controller, named.scenario, named.options if options is None else options)
    qref = reference_on_grid(flight, t0 + pr.t)
    torque = pr.torque + tau[None, :] if np.any(tau) else pr.torque
    res = run_prepared(dataclasses.replace(pr, qref=qref, torque=torque))
    c, _ = as_controller(controller)
    rec_sat = recorded_saturation(flight, np.asarray(c.u_max))
    t = t0 + res.t
    return WhatIf(
        t=t,
        q=res.q,
        omega=res.omega,
        u=res.u,
        q_ref=res.q_ref,
        saturated=res.saturated,
        recorded=tracking(flight.q_ref, flight.q, flight.u, rec_sat, flight.t),
        simulated=tracking(res.q_ref, res.q, res.u, res.saturated, t),
        verdict=res.verdict,
        diverged_at_s=None if res.diverged_at_s is None else t0 + res.diverged_at_s,
        disturbance_Nm=tau,
        sim=res,
    )
