"""The GainSet of docs/protocol.md: what the tuner builds, the vehicle validates and export writes.

One definition serves all three. `build` makes the JSON-ready dict (``eagle.gains/1``) from a
`Design`; `gainset_id` is its integrity hash; `validate` applies every rule of the protocol in order,
before anything changes, and returns the `Controller` (the numbers a vehicle runs) or raises
`Rejected` with the protocol's reject code.

A vehicle judges a set on its OWN model (`VehicleModel`: its airframe's parameters or a model it
was configured with), never on the set's matrices: a set cannot vouch for itself. A set whose Ad,
Bd or Cd differ from the vehicle's model by more than `MODEL_TOL` (relative Frobenius norm, per
matrix) is refused with code ``model``; stability and observer stability are computed with the
vehicle's matrices, and the returned Controller carries them, so what flies is what was checked.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from .model import C_D, STATE_NAMES, discretise_params
from .params import ParameterError, Parameters
from .vehicle_loop import LOOP_HZ

__all__ = [
    "SCHEMA",
    "REJECT_CODES",
    "Controller",
    "Rejected",
    "VehicleModel",
    "VehicleRules",
    "MODEL_TOL",
    "U_LIMIT",
    "TEXT_MAX",
    "build",
    "gainset_id",
    "validate",
    "canonical_json",
    "design_params",
]

SCHEMA = "eagle.gains/1"
REJECT_CODES = (
    "schema",
    "shape",
    "non_finite",
    "integrity",
    "rate",
    "limit",
    "model",
    "unstable",
    "observer_unstable",
    "armed",
)
_SHAPES = {"Ad": (9, 9), "Bd": (9, 3), "Cd": (6, 9), "K": (3, 9), "L": (9, 6), "u_max": (3,)}
_REQUIRED = ("schema", "id", "fs", "state", "Ad", "Bd", "Cd", "K", "L", "observer", "u_max")
_ID_EXCLUDED = ("id", "created", "author")

#: Largest relative difference ||X_set - X_vehicle||_F / ||X_vehicle||_F accepted for X = Ad, Bd, Cd.
#: The same parameters discretised by another implementation agree to ~1e-12; 1e-6 of ||Ad||_F
#: (about 3e-6 absolute) is far below any physical change a fit would make (percent), so a set
#: designed on other parameters, or a forged model, is refused rather than judged on its own terms.
MODEL_TOL = 1e-6
#: The vehicle's physical input limit: u is a fraction of full throttle per axis (core.design), so
#: a u_max above 1 could never be honoured and is refused (code ``limit``).
U_LIMIT = 1.0
#: Longest author / preset / created string (characters); other strings (provenance) get TEXT_LONG.
TEXT_MAX = 200
TEXT_LONG = 2000
_TEXT_FIELDS = ("author", "preset", "created")
_MAX_DEPTH = 16  # nesting of provenance: ours is 3 deep


@dataclass(frozen=True, eq=False)
class Controller:
    """The numbers a vehicle's loop runs: u = -K (xhat - x_ref) with the observer `L` in form `observer`."""

    fs: float
    Ad: np.ndarray
    Bd: np.ndarray
    Cd: np.ndarray
    K: np.ndarray
    L: np.ndarray
    observer: Literal["predictor", "current"]
    u_max: np.ndarray
    id: str = ""
    allow_in_flight: bool = False


class Rejected(ValueError):
    """A GainSet failed a protocol rule; `code` is one of REJECT_CODES."""

    def __init__(self, code: str, reason: str, id: str = ""):
        assert code in REJECT_CODES, code
        self.code = code
        self.reason = reason
        self.id = id
        super().__init__(f"{code}: {reason}")


def _frobenius_rel(x: np.ndarray, ref: np.ndarray) -> float:
    scale = float(np.linalg.norm(ref))
    return float(np.linalg.norm(x - ref)) / (scale if scale > 0 else 1.0)


@dataclass(frozen=True, eq=False)
class VehicleModel:
    """The discrete model a vehicle believes in (Ad 9x9, Bd 9x3, Cd 6x9 at its loop rate fs, Hz).

    ``source`` says where it came from (shown in VehicleInfo and the log); ``id`` is a short hash
    of the numbers, so a tuner can tell that a vehicle's model changed.
    """

    Ad: np.ndarray
    Bd: np.ndarray
    Cd: np.ndarray
    fs: float
    source: str = ""

    def __post_init__(self) -> None:
        for key, shape in (("Ad", (9, 9)), ("Bd", (9, 3)), ("Cd", (6, 9))):
            a = np.array(getattr(self, key), dtype=float)
            if a.shape != shape or not np.isfinite(a).all():
                raise ValueError(f"model.{key} has shape {list(a.shape)}: expected finite {list(shape)}")
            a.setflags(write=False)
            object.__setattr__(self, key, a)
        if not (isinstance(self.fs, (int, float)) and math.isfinite(self.fs) and self.fs > 0):
            raise ValueError(f"model.fs = {self.fs!r}: expected a positive loop rate in Hz")

    @classmethod
    def from_params(
        cls, params: Parameters, fs: float, *, source: str = "airframe parameters"
    ) -> VehicleModel:
        """The linearised model (2.15), (2.16) of ``params`` (core.params.Parameters), ZOH at ``fs`` Hz.

        Parameters
        ----------
        params : Parameters
            The airframe's physical parameters (SI units).
        fs : float
            The vehicle's loop rate (Hz).
        source : str
            Where the model comes from, for the vehicle's log and rejects.

        Returns
        -------
        VehicleModel
            Ad (9, 9), Bd (9, 3), Cd (6, 9) at Ts = 1/fs.
        """
        # the design's own discretisation (core.model), so that a model id names the same numbers
        Ad, Bd = discretise_params(params.derived, 1.0 / float(fs))
        return cls(Ad=Ad, Bd=Bd, Cd=np.array(C_D), fs=float(fs), source=source)

    @classmethod
    def from_gainset(cls, gs: Mapping[str, Any], *, source: str = "configured GainSet") -> VehicleModel:
        """The matrices of a GainSet the vehicle was configured with locally (never one pushed to it).

        Parameters
        ----------
        gs : mapping
            A GainSet with Ad, Bd, Cd and fs (Hz).
        source : str
            Where the model comes from, for the vehicle's log and rejects.

        Returns
        -------
        VehicleModel
            Its Ad, Bd, Cd and fs.

        Raises
        ------
        ValueError
            If a matrix has the wrong shape or a non-finite entry, or fs is not positive.
        """
        return cls(Ad=gs["Ad"], Bd=gs["Bd"], Cd=gs["Cd"], fs=float(gs["fs"]), source=source)

    @property
    def id(self) -> str:
        """16 hex digits of SHA-256 over the canonical JSON of Ad, Bd, Cd and fs: names the model in logs."""
        body = {k: _rows(getattr(self, k)) for k in ("Ad", "Bd", "Cd")} | {"fs": self.fs}
        return hashlib.sha256(canonical_json(body).encode()).hexdigest()[:16]

    def mismatch(self, mats: Mapping[str, np.ndarray]) -> dict[str, float]:
        """Relative Frobenius difference of the set's Ad, Bd, Cd from this model (0 = identical).

        Parameters
        ----------
        mats : mapping of str to array_like
            The set's Ad (9, 9), Bd (9, 3), Cd (6, 9).

        Returns
        -------
        dict of str to float
            {"Ad": ..., "Bd": ..., "Cd": ...}, each ||set - model||_F / ||model||_F (dimensionless).
        """
        return {k: _frobenius_rel(np.asarray(mats[k]), getattr(self, k)) for k in ("Ad", "Bd", "Cd")}


@dataclass(frozen=True)
class VehicleRules:
    """What a vehicle checks a GainSet against: loop rate (Hz), gain bound, policy, armed state, its own
    model and tolerance, and its physical input limit (fraction of full throttle).

    ``model = None`` is only for a tuner's preview of a set (the page's pre-check): the set's own
    matrices are then used. A vehicle always passes its model.
    """

    fs: float = LOOP_HZ
    k_limit: float = 1000.0
    policy: Literal["disarmed_only", "in_flight"] = "disarmed_only"
    armed: bool = False
    model: VehicleModel | None = None
    model_tol: float = MODEL_TOL
    u_limit: float = U_LIMIT


def canonical_json(obj: Any) -> str:
    """Keys sorted, separators ',' and ':', floats as Python's json writes them.

    Parameters
    ----------
    obj : JSON-serialisable object
        Typically a GainSet dict.

    Returns
    -------
    str
        The canonical JSON text the GainSet id is computed over.
    """
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def gainset_id(gs: Mapping[str, Any]) -> str:
    """First 16 hex digits of SHA-256 over the canonical JSON without id, created and author.

    Parameters
    ----------
    gs : mapping
        A GainSet dict (docs/protocol.md); its id, created and author keys are ignored.

    Returns
    -------
    str
        16 lowercase hex digits.
    """
    body = {k: v for k, v in gs.items() if k not in _ID_EXCLUDED}
    return hashlib.sha256(canonical_json(body).encode("utf-8")).hexdigest()[:16]


def _rows(a: np.ndarray) -> list:
    return np.asarray(a, dtype=float).tolist()


def build(
    design: Any,  # a core.design.Design (not named: core.design imports this module)
    *,
    preset: str = "",
    author: str = "",
    allow_in_flight: bool = False,
    provenance: Mapping[str, Any] | None = None,
    created: str | None = None,
) -> dict:
    """A GainSet dict per docs/protocol.md from a `core.design.Design`, id included.

    Parameters
    ----------
    design : Design
        The designed controller: fs (Hz), Ad, Bd, Cd of (2.15), (2.16), K (3, 9), L (9, 6), the
        observer form and u_max (fractions of full throttle).
    preset : str
        Name of the preset the design came from (recorded, not checked).
    author : str
        Who made the set (recorded; not part of the id).
    allow_in_flight : bool
        Whether the vehicle may take this set while armed (its policy still decides).
    provenance : mapping, optional
        Free-form record of how the gains were made (weights, spec, tool version).
    created : str, optional
        ISO 8601 UTC time stamp; now if None (not part of the id).

    Returns
    -------
    dict
        The GainSet, JSON-ready, with its id (`gainset_id`).
    """
    if created is None:
        created = _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z")
    gs = {
        "schema": SCHEMA,
        "created": created,
        "author": author,
        "preset": preset,
        "fs": float(design.fs),
        "state": list(STATE_NAMES),
        "Ad": _rows(design.Ad),
        "Bd": _rows(design.Bd),
        "Cd": _rows(design.Cd),
        "K": _rows(design.K),
        "L": _rows(design.L),
        "observer": design.observer,
        "u_max": _rows(design.u_max),
        "allow_in_flight": bool(allow_in_flight),
        "provenance": dict(provenance) if provenance is not None else default_provenance(design),
    }
    gs["id"] = gainset_id(gs)
    return gs


def default_provenance(design: Any) -> dict:  # a core.design.Design, as in `build`
    """The parameters and weights a design came from (free form in the protocol)."""
    return {
        "params": design.params.as_dict(),
        "Q": _rows(design.control.weights.Q),
        "R": _rows(design.control.weights.R),
        "process": _rows(design.observer_spec.process),
        "sensor": _rows(design.observer_spec.sensor),
        "spectral_radius": design.spectral_radius,
    }


def design_params(gainset: Any) -> Parameters | None:
    """The parameters a GainSet was designed on, when its provenance carries them and they rebuild
    the set's own Ad, Bd, Cd at its fs (the same `VehicleModel` id); else None.

    A vehicle accepts only a set whose matrices are its own model, so for a set a vehicle ran these
    are the parameters of the vehicle's model at the time (the fit's k1 check, the revert dialog).

    Parameters
    ----------
    gainset : mapping
        An ``eagle.gains/1`` set with ``provenance.params`` (core.params sections, SI units).

    Returns
    -------
    Parameters or None
        The parameters, or None when absent, invalid, or not the set's own model.
    """
    try:
        params = Parameters.from_dict(dict(gainset["provenance"]["params"]))
        own = VehicleModel.from_gainset(gainset)
        rebuilt = VehicleModel.from_params(params, own.fs)
    except (KeyError, TypeError, ValueError, AttributeError, ParameterError):
        return None
    return params if rebuilt.id == own.id else None


def _matrix(gs: Mapping[str, Any], key: str, gid: str) -> np.ndarray:
    value = gs[key]
    shape = _SHAPES[key]
    what = f"a {'x'.join(map(str, shape))} matrix of numbers" if len(shape) == 2 else "3 numbers"
    try:
        arr = np.array(value, dtype=float)
    except OverflowError:  # a 400-digit integer: beyond the float range, like 1e400
        raise Rejected("non_finite", f"{key} has an entry beyond the float range", gid) from None
    except (TypeError, ValueError, RecursionError):
        # Ragged lists and non-numbers are shape errors; a string inside a matrix as well.
        raise Rejected("shape", f"{key} is not {what}", gid) from None
    if arr.shape != shape:
        raise Rejected("shape", f"{key} has shape {list(arr.shape)}, expected {list(shape)}", gid)
    if not _all_numbers(value):  # numpy turned "1" or true into 1.0: the shape was right, the type not
        raise Rejected("shape", f"{key} holds a string or boolean entry: expected {what}", gid)
    return arr


def _all_numbers(value: Any) -> bool:
    """A list (of lists) of JSON numbers only: numpy would quietly turn "1" or true into 1.0.

    Written as flat loops over exact types (JSON gives int and float, and bool is not int here)
    because this runs on every push inside the vehicle's reply path.
    """
    if not isinstance(value, list):
        return False
    for row in value:
        if type(row) is list:
            for v in row:
                t = type(v)
                if t is not float and t is not int:
                    return False
        else:
            t = type(row)
            if t is not float and t is not int:
                return False
    return True


#: What `_bad_text` refuses, as one character class (a lone surrogate, a control character): a
#: string it does not find is sane text at once, in C; one it finds gets its reason from the loop.
_BAD_LINE = re.compile("[\x00-\x1f\x7f-\x9f\ud800-\udfff]")
_BAD_MULTILINE = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\ud800-\udfff]")


def _bad_text(value: str, limit: int, *, multiline: bool) -> str | None:
    """Why ``value`` is not sane text (None if it is): UTF-8 encodable, no control characters, short."""
    if len(value) <= limit and (_BAD_MULTILINE if multiline else _BAD_LINE).search(value) is None:
        return None
    if len(value) > limit:
        return f"{len(value)} characters (at most {limit})"
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        # JSON's "\ud800" escape decodes to a lone surrogate: not text, and it breaks encoders downstream.
        return "not valid UTF-8 text (a lone surrogate)"
    allowed = "\t\n" if multiline else ""
    for c in value:
        if (c < " " and c not in allowed) or "\x7f" <= c <= "\x9f":
            return f"a control character U+{ord(c):04X}"
    return None


def _is_id(v: Any) -> bool:
    return isinstance(v, str) and len(v) == 16 and all(c in "0123456789abcdef" for c in v)


def _short(v: Any) -> str:
    """repr of a received value, ASCII only and at most ~60 characters (reasons stay one short line)."""
    r = ascii(v) if not isinstance(v, (list, dict)) else f"<{type(v).__name__}>"
    return r if len(r) <= 60 else r[:57] + "..."


def _quoted(value: str) -> str:
    """A short, safe rendering of a bad string for a reason sentence."""
    r = value[:40].encode("utf-8", "backslashreplace").decode("ascii", "backslashreplace")
    return repr(r) + ("..." if len(value) > 40 else "")


_NUMBERS = frozenset((float, int))
_SCALARS = frozenset((float, int, bool, type(None)))


def _texts_sane(gs: Any) -> bool:
    """True when `_check_text` would find nothing, told by one quick walk: the strings are gathered
    and searched at once (two compiled searches instead of one call per string). False means only
    "not sure": the full walk then judges, and names the first bad string as it always did."""
    if type(gs) is not dict:
        return False
    lines: list[str] = []  # keys and the top-level text fields: one line, at most TEXT_MAX
    texts: list[str] = []  # every other string value: tab and newline allowed, at most TEXT_LONG
    stack: list[tuple[Any, int]] = [(gs, 0)]
    while stack:
        node, depth = stack.pop()
        if depth > _MAX_DEPTH:
            return False
        if type(node) is dict:
            for k, v in node.items():
                if type(k) is not str:
                    return False
                lines.append(k)
                tv = type(v)
                if depth == 0 and k in _TEXT_FIELDS and tv is not str:
                    return False  # "must be a string": the walk says so
                if tv is str:
                    if depth + 1 > _MAX_DEPTH:
                        return False
                    (lines if depth == 0 and k in _TEXT_FIELDS else texts).append(v)
                elif tv is list or tv is dict:
                    stack.append((v, depth + 1))
                elif tv not in _SCALARS:
                    return False
        elif type(node) is list:
            if _NUMBERS.issuperset(map(type, node)):
                continue
            for v in node:
                tv = type(v)
                if tv is str:
                    if depth + 1 > _MAX_DEPTH:
                        return False
                    texts.append(v)
                elif tv is list or tv is dict:
                    stack.append((v, depth + 1))
                elif tv not in _SCALARS:
                    return False
        else:
            return False
    if any(len(x) > TEXT_MAX for x in lines) or any(len(x) > TEXT_LONG for x in texts):
        return False
    return _BAD_LINE.search("".join(lines)) is None and _BAD_MULTILINE.search("".join(texts)) is None


def _check_text(gs: Mapping[str, Any], gid: str) -> None:
    """Every string in the set (keys and values, nested) is sane text (module rules); schema otherwise."""
    if _texts_sane(gs):
        return
    _check_text_walk(gs, gid)


def _check_text_walk(gs: Mapping[str, Any], gid: str) -> None:
    """`_check_text` string by string, in the set's order: the first bad one is named."""
    for key in _TEXT_FIELDS:
        if key in gs:
            v = gs[key]
            if not isinstance(v, str):
                raise Rejected("schema", f"{key} must be a string", gid)
            why = _bad_text(v, TEXT_MAX, multiline=False)
            if why:
                raise Rejected("schema", f"{key} = {_quoted(v)}: {why}", gid)
    # Everything else, iteratively (no recursion on untrusted depth).
    stack: list[tuple[str, Any, int]] = [("", gs, 0)]
    while stack:
        where, node, depth = stack.pop()
        if depth > _MAX_DEPTH:
            raise Rejected("schema", f"{where or 'the set'} is nested deeper than {_MAX_DEPTH} levels", gid)
        # The exact JSON types are tested first (a float, int or bool is never text or a container,
        # a dict is a Mapping): the ABC check of Mapping per value made a push's validation slow.
        # The matrices' rows of numbers are skipped whole (the type set is taken in C).
        tn = type(node)
        if tn is list and _NUMBERS.issuperset(map(type, node)):
            continue
        if tn is str or (tn is not list and tn is not dict and isinstance(node, str)):
            why = _bad_text(node, TEXT_LONG, multiline=True)
            if why:
                raise Rejected("schema", f"{where} = {_quoted(node)}: {why}", gid)
        elif tn is dict or (tn is not list and isinstance(node, Mapping)):
            for k, v in node.items():
                if isinstance(k, str):
                    why = _bad_text(k, TEXT_MAX, multiline=False)
                    if why:
                        raise Rejected("schema", f"a key {_quoted(k)} in {where or 'the set'}: {why}", gid)
                if depth == 0 and k in _TEXT_FIELDS:
                    continue
                tv = type(v)
                if tv in _SCALARS:
                    continue
                if tv is str or tv is list or tv is dict or isinstance(v, (str, list, Mapping)):
                    name = f"{where}.{k}" if where else str(k)
                    stack.append((name[:80], v, depth + 1))
        elif isinstance(node, list):
            for i, v in enumerate(node):
                tv = type(v)
                if tv not in _SCALARS and isinstance(v, (str, list, Mapping)):
                    stack.append((f"{where}[{i}]", v, depth + 1))


def validate(gs: Any, rules: VehicleRules = VehicleRules()) -> Controller:
    """Check a received GainSet against every protocol rule, in the protocol's order; nothing changes.

    Parameters
    ----------
    gs : object
        The decoded payload (anything: a non-mapping is a ``schema`` reject).
    rules : VehicleRules
        The vehicle's loop rate fs (Hz), gain bound, in-flight policy and armed state, and its
        model (Ad, Bd, Cd) with tolerance, and the largest u_max it accepts.

    Returns
    -------
    Controller
        The numbers the loop runs, when every rule holds.

    Raises
    ------
    Rejected
        With the code (REJECT_CODES) and one-line reason of the first rule that fails.
    """
    if not isinstance(gs, Mapping):
        raise Rejected("schema", "the payload is not a JSON object")
    raw_id = gs.get("id")
    gid = str(raw_id) if _is_id(raw_id) else ""  # echoed in the reject: only a well-formed id
    if gs.get("schema") != SCHEMA:
        raise Rejected("schema", f"schema must be {SCHEMA!r}, got {_short(gs.get('schema'))}", gid)
    missing = [k for k in _REQUIRED if k not in gs]
    if missing:
        raise Rejected("schema", f"missing field(s): {', '.join(missing)}", gid)
    _check_text(gs, gid)
    if not _is_id(gs["id"]):
        raise Rejected("schema", "id must be 16 lowercase hex digits", gid)
    if gs["observer"] not in ("predictor", "current"):
        raise Rejected(
            "schema", f"observer must be 'predictor' or 'current', got {_short(gs['observer'])}", gid
        )
    if not isinstance(gs["state"], list) or gs["state"] != list(STATE_NAMES):
        raise Rejected("schema", f"state must be {list(STATE_NAMES)}", gid)
    fs = gs["fs"]
    if isinstance(fs, bool) or not isinstance(fs, (int, float)):
        raise Rejected("schema", "fs must be a number (Hz)", gid)
    aif = gs.get("allow_in_flight", False)
    if not isinstance(aif, bool):
        raise Rejected("schema", "allow_in_flight must be true or false", gid)
    mats = {k: _matrix(gs, k, gid) for k in _SHAPES}
    try:
        fs = float(fs)
    except OverflowError:
        raise Rejected("non_finite", "fs is beyond the float range", gid) from None
    if not math.isfinite(fs) or not all(np.isfinite(m).all() for m in mats.values()):
        bad = [k for k, m in mats.items() if not np.isfinite(m).all()]
        raise Rejected("non_finite", f"non-finite entries in {', '.join(bad) or 'fs'}", gid)
    if gainset_id(gs) != gs["id"]:
        raise Rejected("integrity", "id does not match the content (SHA-256 of the canonical JSON)", gid)
    if abs(float(fs) - rules.fs) > 1e-9 * rules.fs:
        raise Rejected("rate", f"fs = {fs} Hz, but the vehicle's loop runs at {rules.fs} Hz", gid)
    if np.any(mats["u_max"] <= 0):
        raise Rejected("limit", "u_max entries must be positive", gid)
    u_peak = float(np.max(mats["u_max"]))
    if u_peak > rules.u_limit:
        raise Rejected(
            "limit",
            f"u_max reaches {u_peak:.4g}, beyond the vehicle's physical limit {rules.u_limit:g} "
            "(fraction of full throttle)",
            gid,
        )
    for key in ("K", "L"):
        peak = float(np.max(np.abs(mats[key])))
        if peak > rules.k_limit:
            raise Rejected(
                "limit", f"|{key}| reaches {peak:.4g}, beyond the vehicle's bound {rules.k_limit:g}", gid
            )
    model = rules.model
    if model is not None:
        diff = model.mismatch(mats)
        worst = max(diff, key=lambda k: diff[k])
        if diff[worst] > rules.model_tol:
            raise Rejected(
                "model",
                f"{worst} differs from the vehicle's own model by {diff[worst]:.3g} (relative Frobenius "
                f"norm), beyond {rules.model_tol:g}; the vehicle changes its model only by an explicit "
                "model update",
                gid,
            )
        # Judge and run on the vehicle's matrices, never the set's (within the tolerance they agree).
        mats["Ad"], mats["Bd"], mats["Cd"] = model.Ad.copy(), model.Bd.copy(), model.Cd.copy()
    Ad, Bd, Cd, K, L = (mats[k] for k in ("Ad", "Bd", "Cd", "K", "L"))
    rho = float(np.max(np.abs(np.linalg.eigvals(Ad - Bd @ K))))
    if rho >= 1.0:
        raise Rejected("unstable", f"spectral radius of Ad - Bd K is {rho:.6f} (must be < 1)", gid)
    err = Ad - L @ Cd if gs["observer"] == "predictor" else (np.eye(9) - L @ Cd) @ Ad
    rho_o = float(np.max(np.abs(np.linalg.eigvals(err))))
    if rho_o >= 1.0:
        raise Rejected(
            "observer_unstable",
            f"spectral radius of the estimator error dynamics is {rho_o:.6f} (must be < 1)",
            gid,
        )
    if rules.armed and not (rules.policy == "in_flight" and aif):
        why = (
            "the vehicle's policy is disarmed_only"
            if rules.policy != "in_flight"
            else "the set does not allow_in_flight"
        )
        raise Rejected("armed", f"the vehicle is armed and {why}", gid)
    for m in mats.values():
        m.setflags(write=False)
    return Controller(
        fs=float(fs),
        Ad=Ad,
        Bd=Bd,
        Cd=Cd,
        K=K,
        L=L,
        observer=gs["observer"],
        u_max=mats["u_max"],
        id=gs["id"],
        allow_in_flight=aif,
    )
