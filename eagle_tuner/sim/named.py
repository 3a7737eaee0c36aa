"""Named scenarios: what a metrics table was measured on, said next to the table.

A table of rise times means nothing without its scenario: which axes were stepped and by how much,
for how long, with noise or not, the observer in the loop or full-state feedback, which input
limits. `NamedScenario` carries all of it and `describe()` says it in one line; the Tune page, the
CLI and auto-tune print that line beside their tables.

`tune_step()` is the scenario of the Tune page's table and of auto-tune, so that a design auto-tune
calls "met" is "met" in the Tune table after Apply: roll, pitch and yaw stepped together (each by
its own angle, 10 deg by default) at t = 0 from hover, 1.5 s, no noise, the design's observer in
the loop, the vehicle's limits (u_max, then the motors). Together rather than one at a time: the
four motors are shared, so three simultaneous steps are the harder and the realistic case, and
one run yields all three axes' metrics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.quaternion import to_rpy
from .options import SimOptions
from .plant import SaturationMode, SimError
from .result import SimResult
from .runner import simulate
from .scenario import AXES, Scenario
from .verdict import Verdict, judge

__all__ = ["NamedScenario", "Outcome", "tune_step", "TUNE_STEP_DEG", "TUNE_DURATION_S", "describe_options"]

TUNE_STEP_DEG = (10.0, 10.0, 10.0)  #: roll, pitch, yaw steps of the Tune scenario (deg)
TUNE_DURATION_S = 1.5  #: simulated seconds of the Tune scenario

_SATURATION = {
    "both": "limits u_max then motors (the vehicle's)",
    "u_max": "limits u_max only",
    "physical": "limits motors only (throttle in [0, 1])",
    "none": "no input limits",
}


@dataclass(frozen=True)
class Outcome:
    """One NamedScenario flown: the result (metrics on it, sim/metrics.py) and its verdict."""

    scenario: NamedScenario
    result: SimResult
    verdict: Verdict

    @property
    def metrics(self):
        """The run's step metrics (sim/metrics.py)."""
        return self.result.metrics


@dataclass(frozen=True, eq=False)
class NamedScenario:
    """A name, the Scenario and the SimOptions a table's metrics come from (module doc)."""

    name: str
    scenario: Scenario
    options: SimOptions

    def describe(self, observer_form: str | None = None) -> str:
        """One line: name, references, duration, noise, feedback, limits (module doc).

        Parameters
        ----------
        observer_form : str, optional
            "predictor" or "current", named when the observer is in the loop.

        Returns
        -------
        str
            E.g. "tune-step: ...; 1.5 s; noise off; observer in the loop; ...".
        """
        return f"{self.name}: {describe_scenario(self.scenario)}; {describe_options(self.options, observer_form)}"

    def run(self, params, controller) -> Outcome:
        """simulate() this scenario and judge it (sim.verdict).

        Parameters
        ----------
        params : Parameters
            The plant (SI units).
        controller : Controller or Design
            The gains flown.

        Returns
        -------
        Outcome
            The scenario, the SimResult and its Verdict.
        """
        r = simulate(params, controller, self.scenario, self.options)
        return Outcome(self, r, judge(r))


def _deg(v: float) -> str:
    return f"{v:g}" if abs(v - round(v)) > 1e-9 else f"{round(v):d}"


def describe_scenario(sc: Scenario) -> str:
    """'step to roll 10, pitch 10, yaw 10 deg at 0 s; 1.5 s' and the like (Z-Y-X angles per setpoint)."""
    parts = []
    q0 = np.asarray(sc.q0)
    if np.any(np.abs(q0[1:]) > 0):
        r0 = np.degrees(to_rpy(q0))
        parts.append("from " + ", ".join(f"{a} {v:.3g}" for a, v in zip(AXES, r0)) + " deg")
    last: dict[float, np.ndarray] = {}
    for sp in sc.setpoints:  # sorted by time; several at one instant: the last one holds
        last[sp.t] = np.asarray(sp.q)
    prev = np.zeros(3)
    for t, q in last.items():
        ang = np.degrees(to_rpy(q))
        moved = [f"{a} {_deg(round(float(v), 6))}" for a, v, p in zip(AXES, ang, prev) if abs(v - p) > 1e-6]
        if moved:
            parts.append(f"step to {', '.join(moved)} deg at {_deg(t)} s")
        prev = ang
    for k in sc.kicks:
        tq = ", ".join(f"{v:g}" for v in k.torque)
        parts.append(f"kick ({tq}) N m at {_deg(k.t)} s for {k.duration:g} s")
    if not parts:
        parts.append("hover, no reference change")
    return "; ".join(parts) + f"; {sc.duration:g} s"


def describe_options(o: SimOptions, observer_form: str | None = None) -> str:
    """'noise off; predictor observer in the loop; limits u_max then motors (the vehicle's)'...

    Parameters
    ----------
    o : SimOptions
        The options to describe (noise kinds and seed, observer, saturation, delay).
    observer_form : str, optional
        "predictor" or "current", named in the text when the observer is in the loop.

    Returns
    -------
    str
        One line for a person, parts separated by "; ".
    """
    if o.noise or o.process_noise:
        kinds = " + ".join(k for k, on in (("measurement", o.noise), ("process", o.process_noise)) if on)
        noise = f"{kinds} noise on (seed {o.seed})" + (
            ", metrics on the noise-free twin" if o.metrics_on == "twin" else ", metrics on the noisy run"
        )
    else:
        noise = "noise off"
    fb = (
        f"{observer_form + ' ' if observer_form else ''}observer in the loop"
        if o.observer
        else "full-state feedback"
    )
    extra = ["one-sample delay"] if o.delay else []
    return "; ".join([noise, fb, _SATURATION[o.saturation], *extra])


def tune_step(
    step_deg=TUNE_STEP_DEG,
    *,
    duration: float = TUNE_DURATION_S,
    saturation: SaturationMode = "both",
    observer: bool = True,
    delay: bool = False,
    substeps: int = 4,
) -> NamedScenario:
    """The Tune page's and auto-tune's scenario (module doc); steps (roll, pitch, yaw) in deg.

    Parameters
    ----------
    step_deg : (float, float, float)
        Step size per axis (roll, pitch, yaw) in deg, all at t = 0; 0 leaves an axis still.
    duration : float
        Simulated time (s).
    saturation : {"both", "u_max", "physical", "none"}
        Where the input is limited (sim/kernel.py, step 4).
    observer : bool
        Fly on the observer's estimate (True) or on the true state.
    delay : bool
        Apply u one sample late (the computation delay).
    substeps : int
        RK4 steps per control sample.

    Returns
    -------
    NamedScenario
        "tune-step": the scenario and its noise-free options.

    Raises
    ------
    SimError
        If `step_deg` is not three finite angles.
    """
    steps = tuple(float(v) for v in step_deg)
    if len(steps) != 3 or not all(math.isfinite(v) for v in steps):
        raise SimError("step_deg", step_deg, "three finite angles (roll, pitch, yaw) in deg")
    sc = Scenario.steps([(a, v, 0.0) for a, v in zip(AXES, steps) if v != 0.0], duration=duration)
    opts = SimOptions(
        substeps=substeps, observer=observer, noise=False, saturation=saturation, delay=bool(delay)
    )
    return NamedScenario("tune-step", sc, opts)
