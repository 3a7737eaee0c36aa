"""Step-response preview of a design: fast enough to run on every slider event (a few ms).

Two previewers with one result type:

- `linear_step`: the sampled closed loop of the design's own discrete model (Ad, Bd) with state
  feedback u = sat(-K (x - x_ref)) clipped to u_max, in numpy (~3 ms). Without noise or model
  mismatch the Kalman estimate equals the state, so the observer does not enter it. Used while
  the simulator is still compiling: curves only, no metrics and no verdict (those are the
  simulator's, and the page says they follow once it is warm).
- `NonlinearPreview`: the Tune scenario `sim.tune_step()` flown by `NamedScenario.run` (nonlinear
  plant, observer in the loop, no noise, ~0.3 ms): its metrics are `sim.simulate()`'s own and its
  verdict `sim.judge()`'s, never recomputed here; plus a robustness band: the same gains on
  `BAND_SETS` plants drawn (fixed seed, so the band does not flicker) from `BAND_RANGES` around
  the current parameters, min-max per sample (`sim.simulate_attitudes`, ~2 ms for the set).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from ..core import quaternion as quat
from ..core.params import MOTOR_MIX
from ..core.vehicle_loop import TUNE_DURATION_S, TUNE_STEP_DEG

if TYPE_CHECKING:  # types only: importing sim loads numba (0.4-0.7 s), which the page must not wait for
    from ..core.design import Design
    from ..core.params import Parameters
    from ..sim.metrics import Metrics
    from ..sim.verdict import Verdict

__all__ = [
    "Preview",
    "linear_step",
    "NonlinearPreview",
    "STEP_DEG",
    "DURATION",
    "BAND_RANGES",
    "BAND_SETS",
]

# The Tune scenario's steps and length, from core.vehicle_loop (which sim.tune_step reads too):
# the page draws the linear preview before the simulator, which compiles, has loaded.
STEP_DEG = TUNE_STEP_DEG  # roll, pitch, yaw step of the preview (deg)
DURATION = TUNE_DURATION_S  # s
BAND_SETS = 12
#: Relative ranges of the robustness band: the seed's I_xx/I_yy spread (0.032-0.034 is +-3 %),
#: and what a lab group typically does not know better than this (tau, C_T, battery sag).
BAND_RANGES = {
    "airframe.Ixx": (0.97, 1.03),
    "airframe.Iyy": (0.97, 1.03),
    "airframe.Izz": (0.9, 1.1),
    "motor.tau": (0.8, 1.2),
    "propeller.CT": (0.9, 1.1),
    "motor.V_max": (0.94, 1.0),
}


@dataclass(frozen=True, eq=False)
class Preview:
    t: np.ndarray  #: (n,) s
    angles_deg: np.ndarray  #: (n, 3) roll, pitch, yaw
    ref_deg: np.ndarray  #: (3,)
    omega: np.ndarray  #: (n, 3) rad/s
    motor_rps: np.ndarray  #: (n, 4) absolute motor speeds, rps
    u: np.ndarray  #: (n, 3)
    u_max: np.ndarray  #: (3,)
    metrics: Metrics | None  #: sim.simulate()'s metrics of the run; None for the linear preview
    verdict: Verdict | None  #: sim.judge() of the run; None for the linear preview
    scenario: str  #: what the curves and the metrics are of (NamedScenario.describe())
    source: str  #: "linear" or "nonlinear"
    band: tuple[np.ndarray, np.ndarray] | None = None  #: (min (n, 3), max (n, 3)) attitude over the plant set


def linear_step(
    design: Design, *, step_deg: Iterable[float] = STEP_DEG, duration: float = DURATION
) -> Preview:
    """Closed loop of (Ad, Bd, K) with input saturation, from hover to a step in roll/pitch/yaw."""
    Ad, Bd, K, u_max = design.Ad, design.Bd, design.K, np.asarray(design.u_max)
    n = int(round(duration * design.fs)) + 1
    ref = np.radians(np.asarray(step_deg, dtype=float))
    # The reduced state carries q = sin(angle / 2) per axis; each axis alone, so exact per axis.
    x_ref = np.zeros(9)
    x_ref[:3] = np.sin(ref / 2.0)
    X = np.empty((n, 9))
    U = np.empty((n, 3))
    x = np.zeros(9)
    for k in range(n):
        u = np.clip(-K @ (x - x_ref), -u_max, u_max)
        X[k], U[k] = x, u
        x = Ad @ x + Bd @ u
    t = np.arange(n) / design.fs
    angles = np.degrees(2.0 * np.arcsin(np.clip(X[:, :3], -1.0, 1.0)))
    ref_deg = np.degrees(ref)
    motors = design.params.derived.n_h + X[:, 6:9] @ MOTOR_MIX.T
    return Preview(
        t=t,
        angles_deg=angles,
        ref_deg=ref_deg,
        omega=X[:, 3:6],
        motor_rps=motors,
        u=U,
        u_max=u_max,
        metrics=None,
        verdict=None,
        scenario=(
            f"linear model: step to roll {ref_deg[0]:g}, pitch {ref_deg[1]:g}, yaw {ref_deg[2]:g} deg at 0 s; "
            f"{duration:g} s; u_max limits (metrics and the verdict follow when the simulator is warm)"
        ),
        source="linear",
    )


class NonlinearPreview:
    """Callable previewer on the simulator (module doc); `band_sets=0` turns the band off."""

    # sim: the eagle_tuner.sim module once warm (Shared.sim; importing it here would load numba)
    def __init__(
        self,
        sim: ModuleType,
        *,
        step_deg: Iterable[float] = STEP_DEG,
        duration: float = DURATION,
        band_sets: int = BAND_SETS,
    ) -> None:
        self.sim = sim
        self.step_deg = tuple(float(v) for v in step_deg)
        self.named = sim.tune_step(self.step_deg, duration=duration)
        self.scenario = self.named.scenario
        self.options = self.named.options
        self.band_sets = band_sets
        self._cache: tuple | None = None  # (params, plants) of the last band

    def plants(self, params: Parameters) -> list[Parameters]:
        """The plant set (Parameters) the band flies for `params`: kept while the airframe is unchanged."""
        # Drawing the set builds BAND_SETS validated Parameters (~2 ms); a weight edit keeps the
        # airframe, so the set of the last parameters is kept (Parameters is frozen and compares by value).
        cached = self._cache
        if cached is not None and cached[0] == params:
            return cached[1]
        plants = self._draw_plants(params)
        self._cache = (params, plants)
        return plants

    def _draw_plants(self, params: Parameters) -> list[Parameters]:
        ranges = {}
        for key, (lo, hi) in BAND_RANGES.items():
            v = params.get(key)  # core.keypath's syntax, through Parameters
            ranges[key] = (v * lo, v * hi)
        try:
            return self.sim.sample_params(params, ranges, self.band_sets, seed=1, include_nominal=False)
        except ValueError:  # a range leaves the valid region (e.g. V_max near V_min): no band
            return []

    def __call__(self, design: Design) -> Preview:
        sim = self.sim
        out = self.named.run(design.params, design)
        r = out.result
        angles = np.degrees(quat.to_rpy(r.q))
        ref_deg = np.asarray(self.step_deg)
        u_max = np.asarray(design.u_max)
        band = None
        plants = self.plants(design.params) if self.band_sets else []
        if plants:
            Q, diverged = sim.simulate_attitudes(plants, design, self.scenario, self.options)
            runs = np.degrees(quat.to_rpy(Q[~diverged]))
            if len(runs) and runs.shape[1] == len(r.t):
                stack = np.concatenate([runs, angles[None]])
                band = (stack.min(axis=0), stack.max(axis=0))
        return Preview(
            t=r.t,
            angles_deg=angles,
            ref_deg=ref_deg,
            omega=r.omega,
            motor_rps=r.motor_speeds,
            u=r.u,
            u_max=u_max,
            metrics=r.metrics,
            verdict=out.verdict,
            scenario=self.named.describe(design.observer),
            source="nonlinear",
            band=band,
        )
