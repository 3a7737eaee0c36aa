"""What an auto-tune run has to achieve: a step-response specification per axis, and robustness ranges.

Each axis is stepped from upright by its ``step_deg`` degrees in every *case* of the spec
(``cases``, default all four): "roll", "pitch", "yaw" step that axis alone (`sim.axis_step`, what
the Vehicle tab's "Step on the vehicle" does), "together" steps the three at once (`sim.tune_step`,
the Tune page's scenario), all in the vehicle's loop (u_max, then the motors; the observer;
sim/named.py). The closed loop (nonlinear plant (2.8a), (2.9), (2.6a) under the sampled LQR +
observer) must satisfy per axis, in every case that steps the axis, with the metrics of
`sim.metrics` (the one definition; docs/simulator.md):

    rise time (10 % -> 90 % of the step)          rise_s          <= rise      [s]
    overshoot  max_t (y - r) / step               overshoot_pct   <= overshoot [%]
    settling time (last exit from the 2 % band)   settling_s      <= settling  [s]
    peak input  max_t |u_j| / u_max_j             peak_u / u_max  <= peak_u    [fraction of u_max]

A limit set to None is not constrained. `Robustness` asks the spec to hold for the worst case over
`samples` plants drawn over parameter ranges (default: the seed's I_xx, I_yy in 0.032-0.034 kg m^2,
Table 1; `core.params.INERTIA_RANGE_XY`).

Spec files are TOML::

    margin = 0.05            # aim 5 % inside every limit
    cases = ["roll", "pitch", "yaw", "together"]   # the default: each axis alone and the three together
    [all]                    # defaults for every axis
    rise = 0.25              # s
    overshoot = 5.0          # %
    settling = 0.5           # s
    peak_u = 1.0             # fraction of u_max
    step_deg = 10.0          # deg
    [yaw]                    # per-axis overrides: [roll], [pitch], [yaw]
    rise = 0.5
    [robust]
    samples = 8
    ranges = { "airframe.Ixx" = [0.032, 0.034], "airframe.Iyy" = [0.032, 0.034] }
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.errors import FieldError
from ..core.params import INERTIA_RANGE_XY, ParameterError, Parameters
from ..sim.named import TUNE_DURATION_S

__all__ = [
    "CASES",
    "AutotuneError",
    "AxisSpec",
    "Spec",
    "Robustness",
    "AXES",
    "METRICS",
    "load_spec",
    "spec_from_dict",
]

AXES = ("roll", "pitch", "yaw")
#: The step cases (module doc): each axis alone, then the three together.
CASES = ("roll", "pitch", "yaw", "together")
#: Constrained metrics, their units and what they mean (one place for tables and the app).
METRICS = {
    "rise": ("s", "rise time 10-90 % (sim.metrics rise_s)"),
    "overshoot": ("%", "overshoot (sim.metrics overshoot_pct)"),
    "settling": ("s", "settling time, 2 % band (sim.metrics settling_s)"),
    "peak_u": ("x u_max", "peak input / u_max (sim.metrics peak_u / u_max)"),
}


class AutotuneError(FieldError, ValueError):
    """Bad auto-tune input: carries the field, the value and what was expected."""


def _limit(name: str, value: Any, lo: float, hi: float, unit: str, *, optional: bool = True) -> float | None:
    if value is None and optional:
        return None
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or not lo < value <= hi
    ):
        raise AutotuneError(
            name, value, f"a number in ({lo:g}, {hi:g}] {unit}" + (" or none" if optional else "")
        )
    return float(value)


@dataclass(frozen=True)
class AxisSpec:
    """Limits for one axis' step response (module doc); None = not constrained."""

    rise: float | None = None
    overshoot: float | None = None
    settling: float | None = None
    peak_u: float | None = None
    step_deg: float = 10.0
    axis: str = "axis"  #: only names the axis in error messages

    def __post_init__(self) -> None:
        a = self.axis
        object.__setattr__(self, "rise", _limit(f"{a}.rise", self.rise, 0.0, 10.0, "s"))
        object.__setattr__(self, "overshoot", _limit(f"{a}.overshoot", self.overshoot, 0.0, 100.0, "%"))
        object.__setattr__(self, "settling", _limit(f"{a}.settling", self.settling, 0.0, 20.0, "s"))
        object.__setattr__(
            self, "peak_u", _limit(f"{a}.peak_u", self.peak_u, 0.0, 5.0, "(fraction of u_max)")
        )
        object.__setattr__(
            self, "step_deg", _limit(f"{a}.step_deg", self.step_deg, 0.0, 45.0, "deg", optional=False)
        )

    def limits(self) -> dict[str, float | None]:
        return {k: getattr(self, k) for k in METRICS}


@dataclass(frozen=True)
class Spec:
    """Per-axis specification; `margin` makes the search aim that fraction inside every limit."""

    roll: AxisSpec = field(default_factory=lambda: AxisSpec(axis="roll"))
    pitch: AxisSpec = field(default_factory=lambda: AxisSpec(axis="pitch"))
    yaw: AxisSpec = field(default_factory=lambda: AxisSpec(axis="yaw"))
    margin: float = 0.05
    #: simulated seconds of the step run; None: see sim_duration
    duration: float | None = None
    #: the step cases a limit must hold in (module doc), in the order of CASES
    cases: tuple[str, ...] = CASES

    def __post_init__(self) -> None:
        for name in AXES:
            if not isinstance(getattr(self, name), AxisSpec):
                raise AutotuneError(f"spec.{name}", getattr(self, name), "an AxisSpec")
        cases = self.cases
        if (
            isinstance(cases, str)
            or not isinstance(cases, (tuple, list))
            or not cases
            or any(c not in CASES for c in cases)
            or len(set(cases)) != len(cases)
        ):
            raise AutotuneError("spec.cases", cases, f"a non-empty list of distinct names from {list(CASES)}")
        object.__setattr__(self, "cases", tuple(c for c in CASES if c in cases))
        for axis, a in zip(AXES, self.axes):
            if any(v is not None for v in a.limits().values()) and not self.steps(axis):
                raise AutotuneError(
                    "spec.cases",
                    list(self.cases),
                    f'a case that steps {axis} ("{axis}" or "together"): {axis} has limits',
                )
        m = self.margin
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not 0.0 <= m < 0.5:
            raise AutotuneError("spec.margin", m, "a fraction in [0, 0.5)")
        object.__setattr__(self, "margin", float(m))
        if self.duration is not None:
            object.__setattr__(self, "duration", _limit("spec.duration", self.duration, 0.2, 30.0, "s"))
        if not any(v is not None for a in self.axes for v in a.limits().values()):
            raise AutotuneError(
                "spec", "no limits", "at least one limit (rise, overshoot, settling or peak_u)"
            )

    @property
    def axes(self) -> tuple[AxisSpec, AxisSpec, AxisSpec]:
        return (self.roll, self.pitch, self.yaw)

    def steps(self, axis: str) -> tuple[str, ...]:
        """The cases that step `axis` (its own and "together", as far as they are in `cases`)."""
        return tuple(c for c in self.cases if c in (axis, "together"))

    def sim_duration(self, axis: int | None = None) -> float:
        """Simulated seconds of every case's run (`axis` is accepted and ignored):
        `duration`, else the Tune scenario's 1.5 s or 1.6 x the largest settling limit if longer -
        long enough to see every response stay in its band. The Tune table's 1.5 s run is then the
        same run or its beginning, so its metrics equal these whenever the settling limits hold
        within 1.5 s."""
        if self.duration is not None:
            return self.duration
        s = [a.settling for a in self.axes if a.settling is not None]
        return max([TUNE_DURATION_S] + [1.6 * v for v in s])

    @classmethod
    def uniform(
        cls,
        *,
        rise: float | None = None,
        overshoot: float | None = None,
        settling: float | None = None,
        peak_u: float | None = None,
        step_deg: float = 10.0,
        margin: float = 0.05,
    ) -> Spec:
        """The same limits on every axis (what the CLI's --rise/--overshoot/... options build)."""
        roll, pitch, yaw = (
            AxisSpec(
                axis=a, rise=rise, overshoot=overshoot, settling=settling, peak_u=peak_u, step_deg=step_deg
            )
            for a in AXES
        )
        return cls(roll, pitch, yaw, margin=margin)

    def as_dict(self) -> dict:
        return {
            "margin": self.margin,
            "duration": self.duration,
            "cases": list(self.cases),
            **{
                name: {k: v for k, v in dataclasses.asdict(a).items() if k != "axis"}
                for name, a in zip(AXES, self.axes)
            },
        }


_AXIS_KEYS = ("rise", "overshoot", "settling", "peak_u", "step_deg")


@dataclass(frozen=True)
class Robustness:
    """Worst case over `samples` plants: the nominal one plus samples - 1 Latin-hypercube draws."""

    samples: int = 8
    ranges: Mapping[str, tuple[float, float]] = field(
        default_factory=lambda: {"airframe.Ixx": INERTIA_RANGE_XY, "airframe.Iyy": INERTIA_RANGE_XY}
    )

    def __post_init__(self) -> None:
        n = self.samples
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 256:
            raise AutotuneError("robust.samples", n, "an integer in [1, 256]")
        if not isinstance(self.ranges, Mapping) or not self.ranges:
            raise AutotuneError("robust.ranges", self.ranges, 'a table of "section.field" = [lo, hi]')
        clean = {}
        for key, rng in self.ranges.items():
            try:
                lo, hi = (float(v) for v in rng)
            except (TypeError, ValueError):
                raise AutotuneError(f"robust.ranges.{key}", rng, "[lo, hi], two numbers") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise AutotuneError(f"robust.ranges.{key}", list(rng), "[lo, hi] finite with lo <= hi")
            try:  # the key syntax is core.keypath's, the field names core.params'
                Parameters.section_field(key, list(rng))
            except ParameterError:
                raise AutotuneError(
                    f"robust.ranges.{key}",
                    list(rng),
                    'a parameter "section.field", e.g. "airframe.Ixx" or "motor.tau"',
                ) from None
            if not lo > 0.0:
                raise AutotuneError(f"robust.ranges.{key}", list(rng), "a positive range")
            clean[key] = (lo, hi)
        object.__setattr__(self, "ranges", dict(clean))


def spec_from_dict(data: Mapping[str, Any], *, where: str = "") -> tuple[Spec, Robustness | None]:
    """Parse the TOML structure of the module doc; unknown keys are errors (never dropped)."""
    allowed = {"margin", "duration", "cases", "all", "robust", *AXES}
    for key in data:
        if key not in allowed:
            raise AutotuneError(f"{where}{key}", data[key], f"one of {sorted(allowed)} (unknown key)")
    common = dict(data.get("all", {}))
    axes = []
    for name in AXES:
        own = dict(data.get(name, {}))
        for src, table in (("all", common), (name, own)):
            if not isinstance(table, dict):
                raise AutotuneError(f"{where}{src}", table, "a [table]")
            for key in table:
                if key not in _AXIS_KEYS:
                    raise AutotuneError(f"{where}{src}.{key}", table[key], f"one of {list(_AXIS_KEYS)}")
        merged = {**common, **own}
        try:
            axes.append(AxisSpec(axis=name, **merged))
        except AutotuneError as e:
            raise AutotuneError(where + e.field, e.value, e.expected) from None
    try:
        roll, pitch, yaw = axes  # one per name of AXES, in that order
        spec = Spec(
            roll,
            pitch,
            yaw,
            margin=data.get("margin", 0.05),
            duration=data.get("duration"),
            cases=data.get("cases", CASES),
        )
    except AutotuneError as e:
        raise AutotuneError(where + e.field, e.value, e.expected) from None
    robust = None
    if "robust" in data:
        r = data["robust"]
        if not isinstance(r, dict) or any(k not in ("samples", "ranges") for k in r):
            raise AutotuneError(f"{where}robust", r, "a [robust] table with samples and ranges")
        try:
            robust = Robustness(**r)
        except AutotuneError as e:
            raise AutotuneError(where + e.field, e.value, e.expected) from None
    return spec, robust


def load_spec(path: str | Path) -> tuple[Spec, Robustness | None]:
    """Read a spec TOML file (module doc); errors name the file and the field."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise AutotuneError("spec", str(path), f"a readable file ({e.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise AutotuneError("spec", str(path), f"valid TOML ({e})") from None
    return spec_from_dict(data, where=f"{path}: ")
