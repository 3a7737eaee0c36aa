"""The GainSet of docs/protocol.md: what the tuner builds, the vehicle validates and export writes.

One definition serves all three. `build` makes the JSON-ready dict (``eagle.gains/1``) from a
`Design`; `gainset_id` is its integrity hash; `validate` applies every rule of the protocol in order,
before anything changes, and returns the `Controller` (the numbers a vehicle runs) or raises
`Rejected` with the protocol's reject code.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from .model import STATE_NAMES

__all__ = [
    "SCHEMA",
    "REJECT_CODES",
    "Controller",
    "Rejected",
    "VehicleRules",
    "build",
    "gainset_id",
    "validate",
    "canonical_json",
]

SCHEMA = "eagle.gains/1"
REJECT_CODES = (
    "schema",
    "shape",
    "non_finite",
    "integrity",
    "rate",
    "limit",
    "unstable",
    "observer_unstable",
    "armed",
)
_SHAPES = {"Ad": (9, 9), "Bd": (9, 3), "Cd": (6, 9), "K": (3, 9), "L": (9, 6), "u_max": (3,)}
_REQUIRED = ("schema", "id", "fs", "state", "Ad", "Bd", "Cd", "K", "L", "observer", "u_max")
_ID_EXCLUDED = ("id", "created", "author")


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


@dataclass(frozen=True)
class VehicleRules:
    """What a vehicle checks a GainSet against (its loop rate, gain bound, policy and armed state)."""

    fs: float = 238.0
    k_limit: float = 1000.0
    policy: Literal["disarmed_only", "in_flight"] = "disarmed_only"
    armed: bool = False


def canonical_json(obj: Any) -> str:
    """Keys sorted, separators ',' and ':', floats as Python's json writes them."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def gainset_id(gs: Mapping[str, Any]) -> str:
    """First 16 hex digits of SHA-256 over the canonical JSON without id, created and author."""
    body = {k: v for k, v in gs.items() if k not in _ID_EXCLUDED}
    return hashlib.sha256(canonical_json(body).encode("utf-8")).hexdigest()[:16]


def _rows(a: np.ndarray) -> list:
    return np.asarray(a, dtype=float).tolist()


def build(
    design,
    *,
    preset: str = "",
    author: str = "",
    allow_in_flight: bool = False,
    provenance: Mapping[str, Any] | None = None,
    created: str | None = None,
) -> dict:
    """A GainSet dict per docs/protocol.md from a `core.design.Design`, id included."""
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


def default_provenance(design) -> dict:
    """The parameters and weights a design came from (free form in the protocol)."""
    return {
        "params": design.params.as_dict(),
        "Q": _rows(design.control.weights.Q),
        "R": _rows(design.control.weights.R),
        "process": _rows(design.observer_spec.process),
        "sensor": _rows(design.observer_spec.sensor),
        "spectral_radius": design.spectral_radius,
    }


def _matrix(gs: Mapping[str, Any], key: str, gid: str) -> np.ndarray:
    value = gs[key]
    shape = _SHAPES[key]
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        # Ragged lists and non-numbers are shape errors; a string inside a matrix as well.
        raise Rejected(
            "shape", f"{key} is not a {'x'.join(map(str, shape))} matrix of numbers", gid
        ) from None
    if arr.shape != shape or not _all_numbers(value):
        raise Rejected("shape", f"{key} has shape {list(arr.shape)}, expected {list(shape)}", gid)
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


def validate(gs: Any, rules: VehicleRules = VehicleRules()) -> Controller:
    """Check a received GainSet against every protocol rule, in the protocol's order; nothing changes.

    Raises `Rejected` with the code of the first rule that fails; returns the `Controller` otherwise.
    """
    if not isinstance(gs, Mapping):
        raise Rejected("schema", "the payload is not a JSON object")
    gid = gs.get("id") if isinstance(gs.get("id"), str) else ""
    if gs.get("schema") != SCHEMA:
        raise Rejected("schema", f"schema must be {SCHEMA!r}, got {gs.get('schema')!r}", gid)
    missing = [k for k in _REQUIRED if k not in gs]
    if missing:
        raise Rejected("schema", f"missing field(s): {', '.join(missing)}", gid)
    if (
        not isinstance(gs["id"], str)
        or len(gs["id"]) != 16
        or any(c not in "0123456789abcdef" for c in gs["id"])
    ):
        raise Rejected("schema", "id must be 16 lowercase hex digits", gid)
    if gs["observer"] not in ("predictor", "current"):
        raise Rejected("schema", f"observer must be 'predictor' or 'current', got {gs['observer']!r}", gid)
    if not isinstance(gs["state"], list) or gs["state"] != list(STATE_NAMES):
        raise Rejected("schema", f"state must be {list(STATE_NAMES)}", gid)
    fs = gs["fs"]
    if isinstance(fs, bool) or not isinstance(fs, (int, float)):
        raise Rejected("schema", "fs must be a number (Hz)", gid)
    aif = gs.get("allow_in_flight", False)
    if not isinstance(aif, bool):
        raise Rejected("schema", "allow_in_flight must be true or false", gid)
    mats = {k: _matrix(gs, k, gid) for k in _SHAPES}
    if not math.isfinite(fs) or not all(np.isfinite(m).all() for m in mats.values()):
        bad = [k for k, m in mats.items() if not np.isfinite(m).all()]
        raise Rejected("non_finite", f"non-finite entries in {', '.join(bad) or 'fs'}", gid)
    if gainset_id(gs) != gs["id"]:
        raise Rejected("integrity", "id does not match the content (SHA-256 of the canonical JSON)", gid)
    if abs(float(fs) - rules.fs) > 1e-9 * rules.fs:
        raise Rejected("rate", f"fs = {fs} Hz, but the vehicle's loop runs at {rules.fs} Hz", gid)
    if np.any(mats["u_max"] <= 0):
        raise Rejected("limit", "u_max entries must be positive", gid)
    for key in ("K", "L"):
        peak = float(np.max(np.abs(mats[key])))
        if peak > rules.k_limit:
            raise Rejected(
                "limit", f"|{key}| reaches {peak:.4g}, beyond the vehicle's bound {rules.k_limit:g}", gid
            )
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
