"""The tunable fields of a session as the page shows them: key, label with unit, group and how the
UI edits them, each built from core/tunables.py's table (the physical parameters' labels, units
and ranges are core/params.py's metadata; the states' names core/model.py's).

Keys are core/keypath.py's key paths (``motor.tau``, ``control.Q[0]``), the syntax the CLI's
``--set`` takes too, so a value read off the page can be typed on the command line unchanged. This
module knows nothing about viser.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..core.params import ParameterError
from ..core.tunables import GROUPS, TUNABLES, Group, Scale, Tunable

__all__ = ["Field", "FIELDS", "BY_KEY", "GROUPS", "LINKED", "format_value"]


def format_value(v: float) -> str:
    """How a typed field shows a value it was not typed as: 6 significant digits (139.625, 1e-07)."""
    return f"{v:.6g}"


@dataclass(frozen=True)
class Field:
    key: str
    label: str  #: shown on the page, unit included
    group: Group
    scale: Scale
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

    def parse(self, text: object) -> float:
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


def _decimal_hint(text: object) -> str:
    """What to say about a comma typed as the decimal mark ("3,5"): the page reads a point."""
    t = str(text).strip()
    if "," not in t:
        return ""
    try:
        float(t.replace(",", "."))
    except ValueError:
        return "; the decimal mark is a point, and no commas (e.g. 1500, not 1,500)"
    return f"; the decimal mark is a point: {t.replace(',', '.')}, not {t}"


def _field(t: Tunable) -> Field:
    """The page's field of a tunable: the unit after the label, "(-)" for a dimensionless linear
    one; a log field's label says "(log10)"."""
    if t.scale == "log":
        label = f"{t.label} {t.unit} (log10)" if t.unit else f"{t.label} (log10)"
    else:
        label = f"{t.label} ({t.unit or '-'})"
    return Field(t.key, label, t.group, t.scale, t.lo, t.hi, t.step, zero_ok=t.zero_ok)


FIELDS: tuple[Field, ...] = tuple(_field(t) for t in TUNABLES)

BY_KEY = {f.key: f for f in FIELDS}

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
