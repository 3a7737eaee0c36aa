"""Named scenarios: what a metrics table was measured on, said next to the table.

A table of rise times means nothing without its scenario: which axes were stepped and by how much,
for how long, with noise or not, the observer in the loop or full-state feedback, which input
limits. `NamedScenario` carries all of it and `describe()` says it in one line; the Tune page, the
CLI and auto-tune print that line beside their tables.

One scenario definition, one default. Every tool that flies a design takes its options from here,
and `vehicle_options()` gives them the vehicle's loop (core.vehicle_loop: u_max then the motors,
the design's observer in the loop), so the same design gives the same numbers in each:

- `tune_step()`: roll, pitch and yaw stepped together (each by its own angle, 10 deg by default)
  at t = 0 from hover, 1.5 s, no noise: the Tune page's table and verdict (and so the push
  dialog's), auto-tune's combined case, `eagle-tuner simulate` with the same steps. Together
  rather than one at a time: the four motors are shared, so three simultaneous steps are the
  harder and the realistic case, and one run yields all three axes' metrics.
- `axis_step(axis)`: one axis stepped alone, the other two held: auto-tune's per-axis cases and
  what the Vehicle tab's "Step on the vehicle" does.
- `replay(duration, q0, omega0)`: a recorded reference flown from a recorded start: the Vehicle
  tab's predictions (noise off) and the review's what-if (noise on). `NamedScenario.stepper()` flies
  a scenario's options one sample at a time (sim.LoopStepper) through such a reference.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np

from ..core.quaternion import to_rpy
from ..core.vehicle_loop import (
    TUNE_DURATION_S,
    TUNE_STEP_DEG,
    VEHICLE_OBSERVER,
    VEHICLE_SATURATION,
    describe_limits,
)
from .options import SUBSTEPS, SimOptions
from .plant import SaturationMode, SimError
from .result import SimResult
from .runner import simulate
from .scenario import AXES, Scenario
from .stepper import LoopStepper
from .verdict import Verdict, judge

if TYPE_CHECKING:
    import numpy.typing as npt

    from ..core.design import Design
    from ..core.gainset import Controller
    from ..core.params import Parameters
    from .metrics import Metrics

__all__ = [
    "NamedScenario",
    "Outcome",
    "tune_step",
    "axis_step",
    "replay",
    "vehicle_options",
    "TUNE_STEP_DEG",
    "TUNE_DURATION_S",
    "describe_options",
]


@dataclass(frozen=True)
class Outcome:
    """One NamedScenario flown: the result (metrics on it, sim/metrics.py) and its verdict."""

    scenario: NamedScenario
    result: SimResult
    verdict: Verdict

    @property
    def metrics(self) -> Metrics:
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

    def run(self, params: Parameters, controller: Controller | Design) -> Outcome:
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

    def stepper(self, params: Parameters, controller: Controller | Design) -> LoopStepper:
        """A LoopStepper with this scenario's options, at rest at the scenario's start.

        Parameters
        ----------
        params : Parameters
            The plant (SI units).
        controller : Controller or Design
            The gains flown.

        Returns
        -------
        LoopStepper
            Substeps, observer, noise, limits, delay, seed and omega limit of `options`; stepped
            with the same references it flies what `run` flies (tests/test_sim_named.py).
        """
        o = self.options
        st = LoopStepper(
            params,
            controller,
            substeps=o.substeps,
            observer=o.observer,
            noise=o.noise,
            process_noise=o.process_noise,
            saturation=o.saturation,
            delay=o.delay,
            seed=o.seed,
            sensor_var=o.sensor_var,
            process_var=o.process_var,
            omega_limit=o.omega_limit,
        )
        st.reset(self.scenario.q0, self.scenario.omega0)
        return st


def _deg(v: float) -> str:
    return f"{v:g}" if abs(v - round(v)) > 1e-9 else f"{round(v):d}"


def describe_scenario(sc: Scenario) -> str:
    """'step to roll 10, pitch 10, yaw 10 deg at 0 s; 1.5 s' and the like (Z-Y-X angles per setpoint)."""
    if sc.name == "replay":
        return f"the recorded reference from the recorded start; {sc.duration:g} s"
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
    return "; ".join([noise, fb, describe_limits(o.saturation), *extra])


def vehicle_options(
    *,
    noise: bool = False,
    delay: bool = False,
    substeps: int = SUBSTEPS,
    seed: int = 0,
    saturation: SaturationMode = VEHICLE_SATURATION,
    observer: bool = VEHICLE_OBSERVER,
) -> SimOptions:
    """The options of every named scenario: the vehicle's loop unless told otherwise (module doc).

    Parameters
    ----------
    noise : bool
        Measurement noise (the metrics are then the noise-free twin's, sim/metrics.py).
    delay : bool
        Apply u one sample late (the computation delay `fit` measures).
    substeps : int
        Integration steps per control sample (default `SUBSTEPS`, sim/options.py).
    seed : int
        The noise generator's seed.
    saturation : {"both", "u_max", "physical", "none"}
        Where the input is limited; default the vehicle's (u_max, then the motors).
    observer : bool
        Fly on the observer's estimate (default, as the vehicle does) or on the true state.

    Returns
    -------
    SimOptions
        Noise off by default, process noise off.
    """
    return SimOptions(
        substeps=substeps,
        observer=observer,
        noise=noise,
        saturation=saturation,
        delay=bool(delay),
        seed=seed,
    )


def _angles(step_deg: Iterable[float]) -> tuple[float, float, float]:
    try:
        steps = tuple(float(v) for v in step_deg)
    except (TypeError, ValueError):
        steps = ()
    if len(steps) != 3 or not all(math.isfinite(v) for v in steps):
        raise SimError("step_deg", step_deg, "three finite angles (roll, pitch, yaw) in deg")
    return steps


def tune_step(
    step_deg: Iterable[float] = TUNE_STEP_DEG,
    *,
    duration: float = TUNE_DURATION_S,
    saturation: SaturationMode = VEHICLE_SATURATION,
    observer: bool = VEHICLE_OBSERVER,
    delay: bool = False,
    substeps: int = SUBSTEPS,
) -> NamedScenario:
    """The Tune page's scenario and auto-tune's combined case (module doc); steps in deg.

    Parameters
    ----------
    step_deg : (float, float, float)
        Step size per axis (roll, pitch, yaw) in deg, all at t = 0; 0 leaves an axis still.
    duration : float
        Simulated time (s).
    saturation : {"both", "u_max", "physical", "none"}
        Where the input is limited (sim/kernel.py, step 4); default the vehicle's.
    observer : bool
        Fly on the observer's estimate (True, the vehicle's) or on the true state.
    delay : bool
        Apply u one sample late (the computation delay).
    substeps : int
        Integration steps per control sample (default `SUBSTEPS`, sim/options.py).

    Returns
    -------
    NamedScenario
        "tune-step": the scenario and its noise-free options.

    Raises
    ------
    SimError
        If `step_deg` is not three finite angles.
    """
    steps = _angles(step_deg)
    sc = Scenario.steps([(a, v, 0.0) for a, v in zip(AXES, steps) if v != 0.0], duration=duration)
    opts = vehicle_options(substeps=substeps, observer=observer, saturation=saturation, delay=delay)
    return NamedScenario("tune-step", sc, opts)


def axis_step(
    axis: str,
    step_deg: float = 10.0,
    *,
    duration: float = TUNE_DURATION_S,
    saturation: SaturationMode = VEHICLE_SATURATION,
    observer: bool = VEHICLE_OBSERVER,
    delay: bool = False,
    substeps: int = SUBSTEPS,
) -> NamedScenario:
    """One axis stepped alone at t = 0 from hover, the others held (module doc).

    Parameters
    ----------
    axis : {"roll", "pitch", "yaw"}
        The axis stepped.
    step_deg : float
        Its step (deg).
    duration : float
        Simulated time (s).
    saturation : {"both", "u_max", "physical", "none"}
        Where the input is limited; default the vehicle's.
    observer : bool
        Fly on the observer's estimate (True, the vehicle's) or on the true state.
    delay : bool
        Apply u one sample late (the computation delay).
    substeps : int
        Integration steps per control sample (default `SUBSTEPS`, sim/options.py).

    Returns
    -------
    NamedScenario
        "<axis>-step" with noise-free options; `describe()` says "step to roll 10 deg at 0 s; ...".

    Raises
    ------
    SimError
        On an unknown axis or an angle that is not finite.
    """
    if axis not in AXES:
        raise SimError("axis", axis, f"one of {AXES}")
    angles = [0.0, 0.0, 0.0]
    angles[AXES.index(axis)] = float(step_deg)
    one = tune_step(
        angles, duration=duration, saturation=saturation, observer=observer, delay=delay, substeps=substeps
    )
    return NamedScenario(f"{axis}-step", one.scenario, one.options)


def replay(
    duration: float,
    q0: npt.ArrayLike | None = None,
    omega0: npt.ArrayLike | None = None,
    *,
    noise: bool = False,
    seed: int = 0,
) -> NamedScenario:
    """A recorded reference flown from a recorded start, in the vehicle's loop (module doc).

    The reference itself is the recording's: `stepper()` is given it sample by sample (the
    Vehicle tab's predictions), or review.whatif puts it on the prepared grid.

    Parameters
    ----------
    duration : float
        Simulated time (s).
    q0 : array_like (4,), optional
        Start attitude (w, x, y, z); upright if None.
    omega0 : array_like (3,), optional
        Start body rates (rad/s); at rest if None.
    noise : bool
        Measurement noise (the what-if: a flight has it; a prediction beside a measured curve not).
    seed : int
        The noise generator's seed.

    Returns
    -------
    NamedScenario
        "replay", no setpoints of its own.
    """
    # None keeps Scenario's default (upright, at rest); __post_init__ validates an array-like into
    # the ndarray its field holds.
    sc = Scenario(duration=duration, name="replay")
    if q0 is not None or omega0 is not None:
        sc = Scenario(
            duration=duration,
            q0=sc.q0 if q0 is None else cast(np.ndarray, q0),
            omega0=sc.omega0 if omega0 is None else cast(np.ndarray, omega0),
            name="replay",
        )
    return NamedScenario("replay", sc, vehicle_options(noise=noise, seed=seed))
