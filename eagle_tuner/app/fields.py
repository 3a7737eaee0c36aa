"""The tunable fields of a session: key, label with unit, group and how the UI edits them.

Keys are core/keypath.py's key paths (``motor.tau``, ``control.Q[0]``), the syntax the CLI's
``--set`` takes too, so a value read off the page can be typed on the command line unchanged. This
module knows nothing about viser.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from ..core.params import ParameterError

__all__ = ["Field", "FIELDS", "BY_KEY", "GROUPS", "LINKED", "format_value"]


def format_value(v: float) -> str:
    """How a typed field shows a value it was not typed as: 6 significant digits (139.625, 1e-07)."""
    return f"{v:.6g}"


@dataclass(frozen=True)
class Field:
    key: str
    label: str  #: shown on the page, unit included
    group: Literal["weights", "observer", "airframe", "motor", "propeller", "sampling"]
    scale: Literal["log", "linear"]
    #: The slider's range (log: of the log10 value), which is also the range a typed value must be
    #: in: outside it the slider could not show the value. The core checks its own limits after.
    lo: float
    hi: float
    step: float
    zero_ok: bool = False  #: a log field that also takes 0 (a state with no weight, a noiseless input)

    @property
    def name(self) -> str:
        """The typed field's label: without the log slider's "(log10)"; a linear field's keeps its
        unit ("tau (s)")."""
        return self.label.removesuffix(" (log10)")

    @property
    def slider_label(self) -> str:
        """The label of the slider under the typed field: "Q q1 roll (log10)", "tau (drag)"."""
        return self.label if self.scale == "log" else self.label.rsplit(" (", 1)[0] + " (drag)"

    @property
    def unit(self) -> str:
        """A linear field's unit, from its label ("kg m^2"; "" for a dimensionless "(-)")."""
        if self.scale == "log" or not self.label.endswith(")"):
            return ""
        unit = self.label.rsplit(" (", 1)[1].removesuffix(")")
        return "" if unit == "-" else unit

    def bounds(self) -> tuple[float, float]:
        """The range a typed value must be in, in the field's unit (the slider's range)."""
        return (10.0**self.lo, 10.0**self.hi) if self.scale == "log" else (self.lo, self.hi)

    def expected(self) -> str:
        """What a typed value must be: a number in the slider's range (outside it the design's
        numbers stop meaning anything a user can see, and the slider could not show it)."""
        lo, hi = self.bounds()
        rng = f"a number in [{lo:g}, {hi:g}]" + (f" {self.unit}" if self.unit else "")
        return rng + (" or 0" if self.zero_ok else "")

    def parse(self, text) -> float:
        """A typed value of this field as a float, exactly as typed (``1e2``, `` 1000 ``, ``12``);
        ParameterError naming the key, the text and the accepted range otherwise. Never clamps.
        Within the range the core may still refuse it (tau > 0, the triangle inequality of the
        inertias, V_min < V_max): TuningSession.set reports that refusal the same way."""
        try:
            v = float(str(text).strip())
        except ValueError:
            raise ParameterError(self.key, text, self.expected() + _decimal_hint(text)) from None
        lo, hi = self.bounds()
        if not (math.isfinite(v) and ((v == 0.0 and self.zero_ok) or lo <= v <= hi)):
            raise ParameterError(self.key, text, self.expected())
        return v


def _decimal_hint(text) -> str:
    """What to say about a comma typed as the decimal mark ("3,5"): the page reads a point."""
    t = str(text).strip()
    if "," not in t:
        return ""
    try:
        float(t.replace(",", "."))
    except ValueError:
        return "; the decimal mark is a point, and no commas (e.g. 1500, not 1,500)"
    return f"; the decimal mark is a point: {t.replace(',', '.')}, not {t}"


_STATES = ("q1 roll", "q2 pitch", "q3 yaw", "wx", "wy", "wz", "nx", "ny", "nz")


def _weights() -> list[Field]:
    out = []
    for i, s in enumerate(_STATES):
        lo, hi = (-12.0, 6.0) if i >= 6 else (-6.0, 6.0)
        out.append(Field(f"control.Q[{i}]", f"Q {s} (log10)", "weights", "log", lo, hi, 0.01, zero_ok=True))
    for i, s in enumerate(("ux", "uy", "uz")):
        out.append(Field(f"control.R[{i}]", f"R {s} (log10)", "weights", "log", -4.0, 6.0, 0.01))
    return out


def _observer() -> list[Field]:
    out = [
        Field(
            f"observer.process[{i}]",
            f"process var {s} (log10)",
            "observer",
            "log",
            -12.0,
            2.0,
            0.01,
            zero_ok=True,
        )
        for i, s in enumerate(("ux", "uy", "uz"))
    ]
    out += [
        Field(f"observer.sensor[{i}]", f"sensor var {s} (log10)", "observer", "log", -12.0, 2.0, 0.01)
        for i, s in enumerate(("q1", "q2", "q3", "wx rad^2/s^2", "wy rad^2/s^2", "wz rad^2/s^2"))
    ]
    return out


FIELDS: tuple[Field, ...] = tuple(
    _weights()
    + _observer()
    + [
        Field("airframe.mass", "mass (kg)", "airframe", "linear", 0.1, 10.0, 0.01),
        Field("airframe.arm_length", "arm L (m)", "airframe", "linear", 0.05, 1.0, 0.001),
        Field("airframe.Ixx", "Ixx (kg m^2)", "airframe", "linear", 0.001, 0.5, 0.0001),
        Field("airframe.Iyy", "Iyy (kg m^2)", "airframe", "linear", 0.001, 0.5, 0.0001),
        Field("airframe.Izz", "Izz (kg m^2)", "airframe", "linear", 0.001, 0.5, 0.0001),
        Field("motor.Kv", "Kv (rpm/V)", "motor", "linear", 100.0, 5000.0, 1.0),
        Field("motor.tau", "tau (s)", "motor", "linear", 0.001, 0.5, 0.001),
        Field("motor.V_max", "V_max (V)", "motor", "linear", 1.0, 60.0, 0.01),
        Field("motor.V_min", "V_min (V)", "motor", "linear", 0.0, 30.0, 0.01),
        Field("propeller.CT", "C_T (-)", "propeller", "linear", 0.001, 1.0, 0.001),
        Field("propeller.CP", "C_P (-)", "propeller", "linear", 0.001, 1.0, 0.001),
        Field("propeller.diameter", "diameter D (m)", "propeller", "linear", 0.05, 1.0, 0.0001),
        Field("propeller.mass", "mass m_p (kg)", "propeller", "linear", 0.001, 0.5, 0.001),
        Field("control.fs", "fs (Hz)", "sampling", "linear", 10.0, 2000.0, 1.0),
        Field("control.u_max[0]", "u_max ux (-)", "sampling", "linear", 0.01, 1.0, 0.01),
        Field("control.u_max[1]", "u_max uy (-)", "sampling", "linear", 0.01, 1.0, 0.01),
        Field("control.u_max[2]", "u_max uz (-)", "sampling", "linear", 0.01, 1.0, 0.01),
    ]
)

BY_KEY = {f.key: f for f in FIELDS}
GROUPS = ("weights", "observer", "airframe", "motor", "propeller", "sampling")

#: Roll and pitch are the same physics on a near-symmetric frame: by default a change to one weight
#: moves its twin, so a user tunes "tilt" with one slider and the two axes never drift apart unnoticed.
LINKED = {
    "control.Q[0]": "control.Q[1]",
    "control.Q[1]": "control.Q[0]",
    "control.Q[3]": "control.Q[4]",
    "control.Q[4]": "control.Q[3]",
    "control.Q[6]": "control.Q[7]",
    "control.Q[7]": "control.Q[6]",
    "control.R[0]": "control.R[1]",
    "control.R[1]": "control.R[0]",
}
