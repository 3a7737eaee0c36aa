"""Batched evaluation of LQR weight candidates: gains for a whole population, then one batch simulation.

Gains. With diagonal weights the linearised model (2.15) splits into three chains
q_j <- w_j <- n_j <- u_j (see `core.design`), and with the nominal plant fixed only K depends on the
weights: Ad, Bd and the Kalman gain L (which depends on the noise variances only) are the preset's.
For P candidates the 3P per-axis control Riccati equations

    X = a' X a - a' X b (r + b' X b)^-1 b' X a + diag(q, w, n),   k = (r + b' X b)^-1 b' X a

are solved by one call of `core.design.solve_dare_stack`; tests/test_autotune.py holds the result to
`core.design.design(...).K` to 1e-9.

Responses. Each axis' step (spec.AxisSpec.step_deg) is one call of the simulator's batch mode
`sim.simulate_batch` (compiled, parallel over the cores) over every (candidate, plant) pair: the nonlinear plant (2.8a), (2.9),
(2.6a) with RK4, the sampled LQR, the observer in the preset's form, saturation as on the vehicle.
No noise, so a candidate's cost is a deterministic function of its weights; `delay` simulates the
vehicle's one-sample computation delay (what `fit` reports as delay_samples = 1).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..core.design import solve_dare_stack
from ..core.gainset import Controller
from ..core.params import ParameterError, Parameters
from ..core.presets import Preset
from ..core.quaternion import to_rpy
from ..sim import Scenario, SimOptions, sample_params, simulate, simulate_batch
from .spec import AXES, AutotuneError, Robustness, Spec

__all__ = ["Evaluator", "sample_plants", "axis_weights"]

_AX = np.array([[0, 3, 6], [1, 4, 7], [2, 5, 8]])  # per axis: indices of (q_j, w_j, n_j) in x
#: metric columns of sim.kernel.axis_metrics
_SERIAL_MAX = 4  # at most this many runs per axis go through sim.simulate instead of the batch
M_RISE, M_OVERSHOOT, M_SETTLING, M_SSE, M_PEAK_ERR, M_PEAK_U, M_SATURATED = range(7)


def axis_weights(Q: np.ndarray) -> np.ndarray:
    """(..., 9) diagonal Q -> (..., 3 axes, 3) weights on (q_j, w_j, n_j)."""
    Q = np.asarray(Q, dtype=float)
    return Q[..., _AX]


def sample_plants(base: Parameters, robust: Robustness | None, *, seed: int = 0) -> list[Parameters]:
    """The nominal plant, then robust.samples - 1 Latin-hypercube draws over robust.ranges.

    The draws are sim.sample_params's (method="latin"): one sampler for the page's band, batches
    and auto-tune. A key or bound the parameters refuse is an AutotuneError on robust.ranges.<key>.
    """
    if robust is None or robust.samples == 1:
        return [base]
    try:
        return sample_params(base, robust.ranges, robust.samples, seed=seed, method="latin")
    except ParameterError as e:
        raise AutotuneError(
            f"robust.ranges.{e.field}", list(robust.ranges.get(e.field, ())), e.expected
        ) from None


@dataclass(frozen=True)
class Evaluation:
    """Metrics (P, M plants, 3 axes, 7) of the kernel's axis_metrics, and which runs diverged (P, M, 3)."""

    metrics: np.ndarray
    diverged: np.ndarray
    seconds: float


class Evaluator:
    """Gains and step-response metrics for many weight candidates of one preset (module doc)."""

    def __init__(
        self,
        preset: Preset,
        spec: Spec,
        *,
        robust: Robustness | None = None,
        seed: int = 0,
        substeps: int = 4,
        observer: bool = True,
        delay: bool = False,
    ):
        self.preset = preset
        self.spec = spec
        d = preset.design()
        self.design = d
        self.fs = d.fs
        self.Ts = d.Ts
        self.R = np.array(d.control.weights.R, dtype=float)
        self.u_max = np.array(d.u_max, dtype=float)
        self._a = d.Ad[_AX[:, :, None], _AX[:, None, :]]  # (3, 3, 3)
        self._b = d.Bd[_AX, np.arange(3)[:, None]][:, :, None]  # (3, 3, 1): Bd[(q_j, w_j, n_j), j]
        self.plants = sample_plants(preset.params, robust, seed=seed)
        peak = [a.peak_u for a in spec.axes if a.peak_u is not None]
        # Within u_max the vehicle's "both" and the motors-only "physical" saturation coincide; above
        # it, measure the motors-only peak so that peak_u can exceed 1 and be penalised by its size.
        sat = "physical" if (not peak or max(peak) <= 1.0) else "both"
        self.options = SimOptions(
            substeps=substeps, observer=observer, noise=False, saturation=sat, delay=bool(delay)
        )
        self.scenarios = tuple(
            Scenario.step(name, a.step_deg, at=0.0, duration=spec.sim_duration(j))
            for j, (name, a) in enumerate(zip(AXES, spec.axes))
        )
        self.sims = 0

    # -- gains ---------------------------------------------------------------------------------
    def gains(self, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """K (P, 3, 9) for per-axis weights W (P, 3, 3) on (q_j, w_j, n_j) and the preset's R.

        Returns (K, ok): ok[p] is False where the Riccati solve failed (then K[p] is zero).
        """
        W = np.asarray(W, dtype=float)
        P = W.shape[0]
        a = np.broadcast_to(self._a, (P, 3, 3, 3)).reshape(-1, 3, 3)
        b = np.broadcast_to(self._b, (P, 3, 3, 1)).reshape(-1, 3, 1)
        r = np.broadcast_to(self.R, (P, 3)).reshape(-1)
        G = b @ np.swapaxes(b, 1, 2) / r[:, None, None]
        H = W.reshape(-1, 3)[:, :, None] * np.eye(3)
        ok = np.ones(P, dtype=bool)
        try:
            X = solve_dare_stack(a, G, H)
        except RuntimeError:
            X = np.zeros((P * 3, 3, 3))
            for p in range(P):
                sl = slice(3 * p, 3 * p + 3)
                try:
                    X[sl] = solve_dare_stack(a[sl], G[sl], H[sl])
                except RuntimeError:
                    ok[p] = False
        bt = np.swapaxes(b, 1, 2)
        k = (bt @ X @ a) / (r + (bt @ X @ b)[:, 0, 0])[:, None, None]  # (3P, 1, 3)
        k = k.reshape(P, 3, 3)
        K = np.zeros((P, 3, 9))
        for j in range(3):
            K[:, j, _AX[j]] = k[:, j, :]
        K[~ok] = 0.0
        return K, ok

    # -- responses -----------------------------------------------------------------------------
    def controller(self, K: np.ndarray) -> Controller:
        """The preset's controller (Ad, Bd, Cd, L, u_max) with the gain K (3, 9)."""
        d = self.design
        return Controller(
            fs=d.fs,
            Ad=d.Ad,
            Bd=d.Bd,
            Cd=d.Cd,
            K=np.asarray(K, dtype=float),
            L=d.L,
            observer=d.observer,
            u_max=d.u_max,
        )

    def evaluate(self, K: np.ndarray) -> Evaluation:
        """Step-response metrics of every gain K (P, 3, 9) on every plant: one `sim.simulate_batch`
        call per axis over all P x M (candidate, plant) pairs."""
        t0 = time.perf_counter()
        K = np.asarray(K, dtype=float)
        P, M = K.shape[0], len(self.plants)
        ctrls = [self.controller(k) for k in K for _ in range(M)]
        plants = self.plants * P
        out = np.full((P * M, 3, 7), np.nan)
        div = np.zeros((P * M, 3), dtype=bool)
        for j in range(3):
            if P * M <= _SERIAL_MAX:
                # A parallel launch costs ~1-3 ms here; a few single runs are cheaper one by one.
                for i, (pl, c) in enumerate(zip(plants, ctrls)):
                    r = simulate(pl, c, self.scenarios[j], self.options)
                    a = r.metrics.axes[j]
                    out[i, j, :] = [
                        np.nan if v is None else float(v)
                        for v in (
                            a.rise_s,
                            a.overshoot_pct,
                            a.settling_s,
                            a.sse_deg,
                            a.peak_err_deg,
                            a.peak_u,
                            a.saturated,
                        )
                    ]
                    div[i, j] = r.verdict == "diverged"
                continue
            res = simulate_batch(plants, ctrls, self.scenarios[j], self.options)
            out[:, j, :] = res.metrics[:, j, :]
            div[:, j] = [v == "diverged" for v in res.verdict]
        self.sims += 3 * P * M
        return Evaluation(
            metrics=out.reshape(P, M, 3, 7), diverged=div.reshape(P, M, 3), seconds=time.perf_counter() - t0
        )

    def response(self, K: np.ndarray, axis: int, *, plant: int = 0) -> dict[str, np.ndarray]:
        """One axis' step response as time series (previews): t, angle_deg, ref_deg, u, u_max."""
        r = simulate(self.plants[plant], self.controller(K), self.scenarios[axis], self.options)
        ang = np.degrees(to_rpy(r.q))
        return {
            "t": r.t,
            "angle_deg": ang[:, axis],
            "ref_deg": np.degrees(to_rpy(r.q_ref))[:, axis],
            "u": r.u[:, axis],
            "u_max": float(self.u_max[axis]),
        }


AXIS_NAMES = AXES
