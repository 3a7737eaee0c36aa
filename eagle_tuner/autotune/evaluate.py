"""Batched evaluation of LQR weight candidates: gains for a whole population, then one batch simulation.

Gains. With diagonal weights the linearised model (2.15) splits into three chains
q_j <- w_j <- n_j <- u_j (see `core.design`), and with the nominal plant fixed only K depends on the
weights: Ad, Bd and the Kalman gain L (which depends on the noise variances only) are the preset's.
For P candidates the 3P per-axis control Riccati equations

    X = a' X a - a' X b (r + b' X b)^-1 b' X a + diag(q, w, n),   k = (r + b' X b)^-1 b' X a

are solved by one call of `core.design.solve_dare_stack`; tests/test_autotune.py holds the result to
`core.design.design(...).K` to 1e-9.

Responses. The scenario is the Tune page's, `sim.tune_step()`: roll, pitch and yaw stepped together
(each by its spec.AxisSpec.step_deg) at t = 0, so a design "met" here is "met" in the Tune table
after Apply (sim/named.py). One call of the simulator's batch mode `sim.simulate_batch` (compiled,
parallel over the cores) flies it for every (candidate, plant) pair: the nonlinear plant (2.8a),
(2.9), (2.6a) with RK4, the sampled LQR, the observer in the preset's form. No noise, so a
candidate's cost is a deterministic function of its weights; `delay` simulates the vehicle's
one-sample computation delay (what `fit` reports as delay_samples = 1).

Limits: the vehicle's ("both": u_max, then the motors), as on the Tune page. When every axis has a
peak_u limit <= 1 the motors-only limit ("physical") is flown instead, so that a demand above
u_max shows in peak_u and is penalised by its size; a candidate that meets those limits never
reaches u_max, so both modes fly it the same and the Tune table shows the same numbers.
"""

from __future__ import annotations

import time
from dataclasses import astuple, dataclass

import numpy as np

from ..core.design import solve_dare_stack
from ..core.gainset import Controller
from ..core.params import ParameterError, Parameters
from ..core.presets import Preset
from ..core.quaternion import to_rpy
from ..sim import METRIC_FIELDS, sample_params, simulate, simulate_batch, tune_step
from .spec import AXES, AutotuneError, Robustness, Spec

__all__ = ["Evaluator", "sample_plants", "axis_weights"]

_AX = np.array([[0, 3, 6], [1, 4, 7], [2, 5, 8]])  # per axis: indices of (q_j, w_j, n_j) in x
_SERIAL_MAX = 4  # at most this many runs go through sim.simulate instead of the batch
#: columns of the metric arrays: sim's (sim/kernel.py states their order once; sim.metrics.M_* index them)
N_M = len(METRIC_FIELDS)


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
    """Metrics (P, M plants, 3 axes, METRIC_FIELDS), and which runs diverged (P, M, 3; the same for
    the three axes, which share one run)."""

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
        # The limits of the module doc: "physical" only where meeting the spec keeps |u| <= u_max.
        capped = all(a.peak_u is not None and a.peak_u <= 1.0 for a in spec.axes)
        self.named = tune_step(
            tuple(a.step_deg for a in spec.axes),
            duration=spec.sim_duration(),
            saturation="physical" if capped else "both",
            observer=observer,
            delay=delay,
            substeps=substeps,
        )
        self.scenario = self.named.scenario
        self.options = self.named.options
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
        call over all P x M (candidate, plant) pairs, all three axes from the one run."""
        t0 = time.perf_counter()
        K = np.asarray(K, dtype=float)
        P, M = K.shape[0], len(self.plants)
        ctrls = [self.controller(k) for k in K for _ in range(M)]
        plants = self.plants * P
        if P * M <= _SERIAL_MAX:
            # A parallel launch costs ~1-3 ms here; a few single runs are cheaper one by one.
            out = np.full((P * M, 3, N_M), np.nan)
            div = np.zeros(P * M, dtype=bool)
            for i, (pl, c) in enumerate(zip(plants, ctrls)):
                r = simulate(pl, c, self.scenario, self.options)
                out[i] = [[np.nan if v is None else float(v) for v in astuple(a)] for a in r.metrics.axes]
                div[i] = r.verdict == "diverged"
        else:
            res = simulate_batch(plants, ctrls, self.scenario, self.options)
            out = res.metrics
            div = np.array([v == "diverged" for v in res.verdict])
        self.sims += P * M
        return Evaluation(
            metrics=out.reshape(P, M, 3, N_M),
            diverged=np.repeat(div.reshape(P, M, 1), 3, axis=2),
            seconds=time.perf_counter() - t0,
        )

    def describe(self) -> str:
        """The line naming the scenario of this evaluator's metrics (sim.NamedScenario.describe)."""
        return self.named.describe(self.design.observer)

    def response(self, K: np.ndarray, axis: int, *, plant: int = 0) -> dict[str, np.ndarray]:
        """One axis' step response as time series (previews): t, angle_deg, ref_deg, u, u_max."""
        r = simulate(self.plants[plant], self.controller(K), self.scenario, self.options)
        ang = np.degrees(to_rpy(r.q))
        return {
            "t": r.t,
            "angle_deg": ang[:, axis],
            "ref_deg": np.degrees(to_rpy(r.q_ref))[:, axis],
            "u": r.u[:, axis],
            "u_max": float(self.u_max[axis]),
        }


AXIS_NAMES = AXES
