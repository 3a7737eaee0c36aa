"""Physical parameters of the EAGLE quadcopter and the constants derived from them.

Every quantity of the seed's Tables 1-3 is a field here, in SI units, plus the ones the seed leaves
open (battery voltages, propeller and rotor inertia models). The derived constants follow the seed:

    k1   = (V_max - V_min) / 60 * K_v                                 (2.2a)  [rps per unit u]
    k2   = 1 / tau_m                                                   (2.2b)  [1/s]
    k3_x = dT/dn|n_h * N_m L / (sqrt(2) I_xx),  dT/dn = 2 C_T rho n_h D^4     (2.2c, 2.3)
    k3_y = dT/dn|n_h * N_m L / (sqrt(2) I_yy)                          (2.2d)
    k3_z = d/dn (C_P rho n^2 D^5 / (2 pi))|n_h * N_m / I_zz            (2.2e)
    k4_x = k4_y = 0,  k4_z = 2 pi N_m (I_prop + I_m) / I_zz            (2.2f, 2.2g)
    n_h  = sqrt(m g / (N_m C_T rho D^4))                               (2.4)
    Gamma_n = diag(k3 - k4 k2),  Gamma_u = diag(k4 k2 k1)              (2.7)

Sign choice: (2.1b) prints ``s = (k4 k2 - k3) n + ...`` but (2.6b), (2.7) and Figure 1 give
``Gamma_n = diag(k3 - k4 k2)``; Figure 1's signals add up to the latter, which is also the physical
one (rotor drag and rotor acceleration both push the body the same way), so it is used here.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ParameterError
from .keypath import parse_key

__all__ = [
    "ParameterError",
    "AirframeParams",
    "Propeller",
    "Motor",
    "Parameters",
    "Derived",
    "derive",
    "MOTOR_MIX",
    "MOTOR_SPIN",
    "INERTIA_RANGE_XY",
]

#: The seed's range for I_xx and I_yy (Table 1), kg m^2: used by robustness sweeps.
INERTIA_RANGE_XY = (0.032, 0.034)

# X configuration, body x forward, y left, z up. Motors: 0 front-left, 1 rear-left, 2 rear-right,
# 3 front-right. Column j gives the sign with which u_j (and n_j) reaches each motor: roll torque
# comes from the left motors (+y), pitch torque (+y axis, nose down) from the rear motors, yaw torque
# (+z) from the clockwise motors, whose drag reaction turns the body counter-clockwise.
MOTOR_MIX = np.array(
    [
        [+1.0, -1.0, +1.0],  # front-left, clockwise
        [+1.0, +1.0, -1.0],  # rear-left, counter-clockwise
        [-1.0, +1.0, +1.0],  # rear-right, clockwise
        [-1.0, -1.0, -1.0],  # front-right, counter-clockwise
    ]
)
MOTOR_MIX.setflags(write=False)
#: +1 = spins counter-clockwise seen from above (angular momentum along +z).
MOTOR_SPIN = -MOTOR_MIX[:, 2].copy()
MOTOR_SPIN.setflags(write=False)


def _meta(
    unit: str,
    lo: float,
    hi: float,
    doc: str,
    *,
    lo_open: bool = True,
    label: str | None = None,
    tune: tuple[float, float, float] | None = None,
) -> dict:
    """A field's unit, the range it must be in, its description; for a field a user tunes, its
    short ``label`` and ``tune`` = (lo, hi, step), the range a UI offers (inside the valid range;
    core/tunables.py, the page's fields)."""
    meta: dict[str, Any] = {"unit": unit, "range": (lo, hi), "lo_open": lo_open, "doc": doc}
    if label is not None:
        meta["label"] = label
    if tune is not None:
        meta["tune"] = tune
    return meta


def _check_ranges(obj: Any, prefix: str) -> None:
    for f in dataclasses.fields(obj):
        meta = f.metadata
        if "range" not in meta:
            continue
        name = f"{prefix}.{f.name}"
        value = getattr(obj, f.name)
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise ParameterError(name, value, f"a number in {meta['unit']}")
        lo, hi = meta["range"]
        bracket = "(" if meta["lo_open"] else "["
        expected = f"a finite number in {bracket}{lo:g}, {hi:g}] {meta['unit']}"
        v = float(value)
        if not math.isfinite(v) or v > hi or v < lo or (meta["lo_open"] and v == lo):
            raise ParameterError(name, value, expected)
        object.__setattr__(obj, f.name, v)


#: The range a UI offers for each principal inertia (kg m^2; lo, hi, step).
_INERTIA_TUNE = (0.001, 0.5, 0.0001)


@dataclass(frozen=True)
class AirframeParams:
    """Table 1: general properties of the EAGLE quadcopter."""

    mass: float = field(
        default=1.85, metadata=_meta("kg", 0.0, 100.0, "total mass m", label="mass", tune=(0.1, 10.0, 0.01))
    )
    arm_length: float = field(
        default=0.27,
        metadata=_meta(
            "m", 0.0, 5.0, "arm length L, centre to motor axis", label="arm L", tune=(0.05, 1.0, 0.001)
        ),
    )
    Ixx: float = field(
        default=0.0321,
        metadata=_meta(
            "kg m^2", 0.0, 100.0, "moment of inertia about body x", label="Ixx", tune=_INERTIA_TUNE
        ),
    )
    Iyy: float = field(
        default=0.0340,
        metadata=_meta(
            "kg m^2", 0.0, 100.0, "moment of inertia about body y", label="Iyy", tune=_INERTIA_TUNE
        ),
    )
    Izz: float = field(
        default=0.0575,
        metadata=_meta(
            "kg m^2", 0.0, 100.0, "moment of inertia about body z", label="Izz", tune=_INERTIA_TUNE
        ),
    )
    motors: int = 4
    rho: float = field(default=1.225, metadata=_meta("kg/m^3", 0.0, 5.0, "air density"))
    g: float = field(default=9.81, metadata=_meta("m/s^2", 0.0, 30.0, "gravitational acceleration"))

    def __post_init__(self) -> None:
        if self.motors != 4 or isinstance(self.motors, bool):
            raise ParameterError("airframe.motors", self.motors, "4 (the X configuration of the seed)")
        object.__setattr__(self, "motors", 4)
        _check_ranges(self, "airframe")
        i = (self.Ixx, self.Iyy, self.Izz)
        for k, name in enumerate(("Ixx", "Iyy", "Izz")):
            others = i[(k + 1) % 3] + i[(k + 2) % 3]
            if i[k] > others:
                raise ParameterError(
                    f"airframe.{name}",
                    i[k],
                    f"at most the sum of the other two principal inertias ({others:g} kg m^2; triangle inequality)",
                )


@dataclass(frozen=True)
class Propeller:
    """Table 2: propeller (12x4.5 thin electric, like an APC 12x4.5MR)."""

    CT: float = field(
        default=0.1,
        metadata=_meta("-", 0.0, 1.0, "thrust coefficient C_T", label="C_T", tune=(0.001, 1.0, 0.001)),
    )
    CP: float = field(
        default=0.04,
        metadata=_meta("-", 0.0, 1.0, "power coefficient C_P", label="C_P", tune=(0.001, 1.0, 0.001)),
    )
    mass: float = field(
        default=0.020,
        metadata=_meta("kg", 0.0, 1.0, "propeller mass m_p", label="mass m_p", tune=(0.001, 0.5, 0.001)),
    )
    diameter: float = field(
        default=0.3048,
        metadata=_meta(
            "m", 0.0, 2.0, "propeller diameter D (12 in)", label="diameter D", tune=(0.05, 1.0, 0.0001)
        ),
    )
    #: None: modelled as a thin rod, m_p D^2 / 12.
    inertia: float | None = field(
        default=None, metadata=_meta("kg m^2", 0.0, 1.0, "propeller inertia I_prop")
    )

    def __post_init__(self) -> None:
        _check_ranges(self, "propeller")

    @property
    def inertia_value(self) -> float:
        """I_prop in kg m^2: the given value, or the thin-rod model m_p D^2 / 12."""
        return self.inertia if self.inertia is not None else self.mass * self.diameter**2 / 12.0


@dataclass(frozen=True)
class Motor:
    """Table 3: motor (3508-700KV Turnigy Multistar) and the battery voltage range the seed leaves open."""

    Kv: float = field(
        default=700.0,
        metadata=_meta("rpm/V", 0.0, 1e5, "motor speed constant K_v", label="Kv", tune=(100.0, 5000.0, 1.0)),
    )
    tau: float = field(
        default=0.035,
        metadata=_meta("s", 0.0, 10.0, "motor time constant tau_m", label="tau", tune=(0.001, 0.5, 0.001)),
    )
    rotor_mass: float = field(default=0.042, metadata=_meta("kg", 0.0, 10.0, "rotor mass m_r"))
    rotor_radius: float = field(default=0.019, metadata=_meta("m", 0.0, 1.0, "rotor radius R_r"))
    mass: float = field(default=0.102, metadata=_meta("kg", 0.0, 10.0, "total motor mass m_m"))
    V_max: float = field(
        default=11.1,
        metadata=_meta(
            "V", 0.0, 1000.0, "voltage at full throttle (3S)", label="V_max", tune=(1.0, 60.0, 0.01)
        ),
    )
    V_min: float = field(
        default=1.11,
        metadata=_meta(
            "V", 0.0, 1000.0, "voltage at zero throttle", lo_open=False, label="V_min", tune=(0.0, 30.0, 0.01)
        ),
    )
    #: None: modelled as a thin ring, m_r R_r^2.
    rotor_inertia: float | None = field(default=None, metadata=_meta("kg m^2", 0.0, 1.0, "rotor inertia I_m"))

    def __post_init__(self) -> None:
        _check_ranges(self, "motor")
        if self.V_min >= self.V_max:
            raise ParameterError("motor.V_min", self.V_min, f"less than motor.V_max = {self.V_max:g} V")
        if self.rotor_mass > self.mass:
            raise ParameterError(
                "motor.rotor_mass", self.rotor_mass, f"at most motor.mass = {self.mass:g} kg"
            )

    @property
    def rotor_inertia_value(self) -> float:
        """I_m in kg m^2: the given value, or the thin-ring model m_r R_r^2."""
        return (
            self.rotor_inertia if self.rotor_inertia is not None else self.rotor_mass * self.rotor_radius**2
        )


@dataclass(frozen=True)
class Derived:
    """Constants of the seed's model, derived from Parameters by `derive` (equations in the module doc)."""

    k1: float  #: rps per unit input, (2.2a)
    k2: float  #: 1/s, (2.2b)
    k3: np.ndarray  #: (3,) 1/s^2 per rps, (2.2c-e)
    k4: np.ndarray  #: (3,) rad per rev, (2.2f-g)
    n_h: float  #: hover speed of each motor, rps, (2.4)
    Gamma_n: np.ndarray  #: (3,) diagonal of Gamma_n, rad/s^2 per rps, (2.7)
    Gamma_u: np.ndarray  #: (3,) diagonal of Gamma_u, rad/s^2 per unit input, (2.7)
    inertia: np.ndarray  #: (3,) principal inertias I_xx, I_yy, I_zz, kg m^2

    @property
    def u_hover(self) -> float:
        """Hover throttle u_h = n_h / k1 of each motor (fraction of full throttle)."""
        return self.n_h / self.k1


def derive(p: Parameters) -> Derived:
    """Derived constants (2.2), (2.4), (2.7) of the seed from the physical parameters.

    Parameters
    ----------
    p : Parameters
        Airframe (mass kg, arm m, inertia kg m^2), propeller (diameter m, thrust and power
        coefficients) and motor (voltages V, Kv rpm/V, time constant s), SI units.

    Returns
    -------
    Derived
        k1 (rev/s per unit input) (2.2a), k2 (1/s) (2.2b), k3 (1/s^2 per rev/s) (2.2c-e), k4 (rad
        per rev) (2.2f-g), the hover speed n_h (rev/s) (2.4), Gamma_n (rad/s^2 per rev/s) and
        Gamma_u (rad/s^2 per unit input) (2.7), inertia (kg m^2).
    """
    a, pr, m = p.airframe, p.propeller, p.motor
    N, D = float(a.motors), pr.diameter
    k1 = (m.V_max - m.V_min) / 60.0 * m.Kv
    k2 = 1.0 / m.tau
    n_h = math.sqrt(a.mass * a.g / (N * pr.CT * a.rho * D**4))
    dthrust = 2.0 * pr.CT * a.rho * n_h * D**4  # d/dn C_T rho n^2 D^4 at n_h, N per rps
    ddrag = 2.0 * pr.CP * a.rho * n_h * D**5 / (2.0 * math.pi)  # d/dn C_P rho n^2 D^5 / 2pi, N m per rps
    k3 = np.array(
        [
            dthrust * N * a.arm_length / (math.sqrt(2.0) * a.Ixx),
            dthrust * N * a.arm_length / (math.sqrt(2.0) * a.Iyy),
            ddrag * N / a.Izz,
        ]
    )
    k4 = np.array([0.0, 0.0, 2.0 * math.pi * N * (pr.inertia_value + m.rotor_inertia_value) / a.Izz])
    gamma_n = k3 - k4 * k2
    gamma_u = k4 * k2 * k1
    arrays = [k3, k4, gamma_n, gamma_u]
    inertia = np.array([a.Ixx, a.Iyy, a.Izz])
    for arr in arrays + [inertia]:
        arr.setflags(write=False)
    return Derived(k1=k1, k2=k2, k3=k3, k4=k4, n_h=n_h, Gamma_n=gamma_n, Gamma_u=gamma_u, inertia=inertia)


_SECTIONS = ("airframe", "propeller", "motor")
_KINDS = {"airframe": AirframeParams, "propeller": Propeller, "motor": Motor}


@dataclass(frozen=True)
class Parameters:
    """All physical parameters: airframe (Table 1), propeller (Table 2), motor (Table 3)."""

    airframe: AirframeParams = field(default_factory=AirframeParams)
    propeller: Propeller = field(default_factory=Propeller)
    motor: Motor = field(default_factory=Motor)

    def __post_init__(self) -> None:
        d = derive(self)
        if d.u_hover >= 1.0:
            raise ParameterError(
                "airframe.mass",
                self.airframe.mass,
                f"light enough to hover below full throttle (hover needs u_h = n_h / k1 = {d.u_hover:.3g} >= 1)",
            )
        # Parameters are immutable, so the derived constants are computed once, here.
        object.__setattr__(self, "_derived", d)

    @property
    def derived(self) -> Derived:
        """The model constants (2.2), (2.4), (2.7) of this plant, computed once at construction."""
        return self.__dict__["_derived"]

    def replace(self, key: str, value: Any) -> Parameters:
        """A copy with one field changed, by dotted name (``"motor.tau"``); validates the result.

        Parameters
        ----------
        key : str
            "section.field" with section airframe, propeller or motor (core.keypath's syntax,
            surrounding blanks ignored).
        value : object
            The new value, in the field's unit (kg, m, kg m^2, s, V, rpm/V, ...).

        Returns
        -------
        Parameters
            The copy (this one is unchanged).

        Raises
        ------
        ParameterError
            (field, value, expected) on an unknown key or a value out of the field's range.
        """
        section, name = self.section_field(key, value)
        sub = getattr(self, section)
        return dataclasses.replace(self, **{section: dataclasses.replace(sub, **{name: value})})

    def get(self, key: str) -> Any:
        """The value of one field, by dotted name (``"motor.tau"``), as `replace` takes it.

        Parameters
        ----------
        key : str
            "section.field" with section airframe, propeller or motor (core.keypath's syntax).

        Returns
        -------
        object
            The field's value in its unit (kg, m, kg m^2, s, V, ...); None for a modelled inertia.

        Raises
        ------
        ParameterError
            (key, None, expected) when the key is not of that syntax or names no field.
        """
        section, name = self.section_field(key)
        return getattr(getattr(self, section), name)

    @staticmethod
    def section_field(key: str, value: Any = None) -> tuple[str, str]:
        """The (section, field) a key names, by core.keypath's syntax (surrounding blanks ignored).

        Parameters
        ----------
        key : str
            "section.field" with section airframe, propeller or motor, e.g. "motor.tau".
        value : object, optional
            The value meant for it, shown in the error.

        Returns
        -------
        tuple of str
            (section, field), e.g. ("motor", "tau").

        Raises
        ------
        ParameterError
            (key, value, expected) when the key is not of that syntax or names no field.
        """
        section, name, _ = parse_key(key, value)
        if section not in _SECTIONS:
            raise ParameterError(key, value, f"a key of the form section.field with section in {_SECTIONS}")
        names = {f.name for f in dataclasses.fields(_KINDS[section])}
        if name not in names:
            raise ParameterError(key, value, f"one of {section}.{{{', '.join(sorted(names))}}}")
        return section, name

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """Sections as plain dicts (None for the modelled inertias); inverse of `from_dict`.

        Returns
        -------
        dict of str to dict
            {"airframe": {...}, "propeller": {...}, "motor": {...}}, SI units.
        """
        return {s: dataclasses.asdict(getattr(self, s)) for s in _SECTIONS}

    @classmethod
    def from_dict(cls, data: dict[str, dict[str, Any]], *, where: str = "") -> Parameters:
        """Build from sections of plain values; unknown keys raise ParameterError (never dropped).

        Parameters
        ----------
        data : dict of str to dict
            Sections airframe, propeller, motor (each optional: defaults fill in), SI units.
        where : str
            Prefix for the field names in errors (e.g. a preset file's section).

        Returns
        -------
        Parameters
            The validated plant.

        Raises
        ------
        ParameterError
            (field, value, expected) on an unknown key or a value out of range.
        """
        parts = {}
        for s, kind in _KINDS.items():
            values = dict(data.get(s, {}))
            names = {f.name for f in dataclasses.fields(kind)}
            for key in values:
                if key not in names:
                    raise ParameterError(
                        f"{where}{s}.{key}", values[key], f"one of {s}.{{{', '.join(sorted(names))}}}"
                    )
            try:
                parts[s] = kind(**values)
            except ParameterError as e:
                raise ParameterError(where + e.field, e.value, e.expected) from None
        return cls(**parts)


def field_info(section: str, name: str) -> dict:
    """Unit, range and description of a parameter field (for UIs and CLI help)."""
    kind = {"airframe": AirframeParams, "propeller": Propeller, "motor": Motor}[section]
    for f in dataclasses.fields(kind):
        if f.name == name:
            return dict(f.metadata)
    raise KeyError(f"{section}.{name}")
