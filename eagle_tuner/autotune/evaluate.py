"""Batched evaluation of LQR weight candidates: gains for a whole population, then one batch simulation.

Gains. With diagonal weights the linearised model (2.15) splits into three chains
q_j <- w_j <- n_j <- u_j (see `core.design`), and with the nominal plant fixed only K depends on the
weights: Ad, Bd and the Kalman gain L (which depends on the noise variances only) are the preset's.
For P candidates the 3P per-axis control Riccati equations

    X = a' X a - a' X b (r + b' X b)^-1 b' X a + diag(q, w, n),   k = (r + b' X b)^-1 b' X a

are solved by one call of `core.design.solve_dare_stack`; tests/test_autotune.py holds the result to
`core.design.design(...).K` to 1e-9.

Responses. Each case of the spec (spec.py: each axis stepped alone, `sim.axis_step`, and the
three together, `sim.tune_step`, the Tune page's scenario) is flown by one call of the
simulator's batch mode `sim.simulate_batch` (compiled, parallel over the cores) for every
(candidate, plant) pair: the nonlinear plant (2.8a), (2.9), (2.6a) with RK4, the sampled LQR,
the observer in the preset's form. No noise, so a candidate's cost is a deterministic function
of its weights; `delay` simulates the vehicle's one-sample computation delay (what `fit` reports
as delay_samples = 1). A case measures the axes it steps: its own axis alone, all three together.

Limits: the vehicle's (u_max, then the motors; sim.named.vehicle_options), in every case, as the
Tune page, `eagle-tuner simulate` and the Vehicle tab's prediction fly them, so a design "met"
here is met there: peak_u is the input the vehicle sends, at most u_max. The cost (cost.py) also
sees the loop's demand at the step (`Evaluation.demand`, -K e(0) before the clamp), so a
candidate whose input sits at u_max is told by how much it asks for more.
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
from ..sim import (
    METRIC_FIELDS,
    SUBSTEPS,
    NamedScenario,
    axis_step,
    sample_params,
    simulate,
    simulate_batch,
    tune_step,
)
from .spec import AXES, CASES, AutotuneError, Robustness, Spec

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
    """Metrics (P, M plants, C cases, 3 axes, METRIC_FIELDS), NaN where a case does not step the
    axis (`measured` False); which runs diverged (P, M, C)."""

    metrics: np.ndarray
    diverged: np.ndarray
    seconds: float
    measured: np.ndarray  #: (C, 3) bool: case c steps axis j (its own axis alone, all three together)
    #: (P, C, 3) |u| the loop asks for at the step (t = 0, before any limit): -K e(0), e(0) the
    #: attitude error of the case's reference from hover (the estimate starts at the true state)
    demand: np.ndarray | None = None


class Evaluator:
    """Gains and step-response metrics for many weight candidates of one preset (module doc)."""

    def __init__(
        self,
        preset: Preset,
        spec: Spec,
        *,
        robust: Robustness | None = None,
        seed: int = 0,
        substeps: int = SUBSTEPS,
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
        steps = tuple(a.step_deg for a in spec.axes)
        dur = spec.sim_duration()
        self.case_names: tuple[str, ...] = spec.cases
        self.cases: tuple[NamedScenario, ...] = tuple(
            tune_step(steps, duration=dur, observer=observer, delay=delay, substeps=substeps)
            if c == "together"
            else axis_step(
                c, steps[AXES.index(c)], duration=dur, observer=observer, delay=delay, substeps=substeps
            )
            for c in spec.cases
        )
        self.measured = np.array([[c in (a, "together") for a in AXES] for c in spec.cases])
        # Each case's reference vector part (its one setpoint, at t = 0): the error at the step is
        # q_ref* (x) identity, vector part -q_ref[1:], so the loop's first demand is K[:, :3] @ q_ref[1:].
        self._ref_vec = np.array([np.asarray(c.scenario.setpoints[-1].q)[1:] for c in self.cases])  # (C, 3)
        # The run the previews and response() show: the three together when it is a case.
        self.named = self.cases[-1] if spec.cases[-1] == "together" else self.cases[0]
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
        """Step-response metrics of every gain K (P, 3, 9) on every plant in every case: per case one
        `sim.simulate_batch` call over all P x M (candidate, plant) pairs."""
        t0 = time.perf_counter()
        K = np.asarray(K, dtype=float)
        P, M, C = K.shape[0], len(self.plants), len(self.cases)
        ctrls = [self.controller(k) for k in K for _ in range(M)]
        plants = self.plants * P
        out = np.full((C, P * M, 3, N_M), np.nan)
        div = np.zeros((C, P * M), dtype=bool)
        for c, named in enumerate(self.cases):
            if P * M <= _SERIAL_MAX:
                # A parallel launch costs ~1-3 ms here; a few single runs are cheaper one by one.
                for i, (pl, ct) in enumerate(zip(plants, ctrls)):
                    r = simulate(pl, ct, named.scenario, named.options)
                    out[c, i] = [
                        [np.nan if v is None else float(v) for v in astuple(a)] for a in r.metrics.axes
                    ]
                    div[c, i] = r.verdict == "diverged"
            else:
                res = simulate_batch(plants, ctrls, named.scenario, named.options)
                out[c] = res.metrics
                div[c] = [v == "diverged" for v in res.verdict]
        out[~np.broadcast_to(self.measured[:, None, :], out.shape[:3])] = np.nan
        self.sims += P * M * C
        return Evaluation(
            metrics=np.moveaxis(out.reshape(C, P, M, 3, N_M), 0, 2),
            diverged=np.moveaxis(div.reshape(C, P, M), 0, 2),
            seconds=time.perf_counter() - t0,
            measured=self.measured,
            demand=np.abs(np.einsum("pij,cj->pci", K[:, :, :3], self._ref_vec)),
        )

    def describe(self) -> str:
        """The line naming the cases of this evaluator's metrics (sim.NamedScenario.describe)."""
        obs = self.design.observer
        alone = [c for c in self.case_names if c != "together"]
        parts = []
        if alone:
            parts.append(f"{', '.join(alone)} each stepped alone ({', '.join(f'{a}-step' for a in alone)})")
        if "together" in self.case_names:
            parts.append("the three together (tune-step)")
        return f"cases: {' and '.join(parts)}; {self.named.describe(obs).split(': ', 1)[1]}"

    def run_cases(self, K: np.ndarray, *, plant: int = 0) -> dict:
        """Each case flown by its NamedScenario.run (simulate + judge: what the other tools do).

        Returns {case name: sim.Outcome} for the gain K (3, 9) on plant `plant`."""
        c = self.controller(K)
        return {name: named.run(self.plants[plant], c) for name, named in zip(self.case_names, self.cases)}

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
CASE_NAMES = CASES
