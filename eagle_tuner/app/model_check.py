"""Whether a vehicle will accept a set's model, as far as the tuner can know it (no viser here).

A vehicle judges every pushed GainSet against its OWN model (core.gainset.VehicleModel) and
refuses code ``model`` when the set's Ad, Bd, Cd differ from it (docs/protocol.md). It announces
the model's id, source and update count in its VehicleInfo (``model_id``, ``model_source``,
``model_updates``), never its parameters. So the tuner compares ids: the set's model id
(VehicleModel of the set's own matrices, which for this tab's design is
``VehicleModel.from_params(tab params, fs).id``) against the announced one.

To name *what* differs, the tuner needs the parameters behind the vehicle's model. It knows them
when the id is that of parameters it has at hand: a set of parameters this app sent with
``set_model``, the tab's loaded preset, or a preset in the store (the CLI's ``--set-model PRESET``
and the embedded sim-1 use those). Otherwise it says so and lists the tab's changes against its
loaded preset instead.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from ..core import gainset as gs_mod
from ..core.design import ControlSpec, DesignError, ObserverSpec, Weights
from ..core.params import Parameters
from ..core.presets import Preset
from ..protocol.messages import VehicleInfo

__all__ = [
    "ModelCheck",
    "VehicleModelInfo",
    "announced",
    "check",
    "model_of_params",
    "set_model_id",
    "param_changes",
    "known_params",
    "changes_markdown",
    "set_params",
    "redesigned",
]

#: Parameters whose relative change below this is printing noise, not a change worth listing.
_REL = 1e-12


@functools.lru_cache(maxsize=64)
def model_of_params(params: Parameters, fs: float) -> gs_mod.VehicleModel:
    """The vehicle model the vehicle would build from ``params`` at its loop rate ``fs`` (Hz);
    cached (a few hundred microseconds each, asked at the status line's 4 Hz)."""
    return gs_mod.VehicleModel.from_params(params, float(fs), source="tuner")


def set_model_id(gs: dict) -> str | None:
    """The model id of a GainSet's own Ad, Bd, Cd at its fs; None if it has no readable model."""
    try:
        return gs_mod.VehicleModel.from_gainset(gs).id
    except (KeyError, TypeError, ValueError):
        return None


@dataclass(frozen=True)
class VehicleModelInfo:
    """What a vehicle announces of its model (VehicleInfo extension fields)."""

    id: str
    source: str
    updates: int | None


def announced(info: VehicleInfo) -> VehicleModelInfo | None:
    """The model a VehicleInfo announces; None when the vehicle does not announce one (older
    vehicles, other implementations), or announces nonsense."""
    extra = getattr(info, "extra", None) or {}
    mid = extra.get("model_id")
    if not (isinstance(mid, str) and 0 < len(mid) <= 64 and mid.isprintable()):
        return None
    src = extra.get("model_source")
    src = src[:200] if isinstance(src, str) and src.isprintable() else ""
    n = extra.get("model_updates")
    return VehicleModelInfo(mid, src, n if isinstance(n, int) and not isinstance(n, bool) else None)


def param_changes(old: Parameters, new: Parameters) -> list[tuple[str, object, object]]:
    """(``section.field``, old value, new value) for every parameter that differs (SI units)."""
    a, b = old.as_dict(), new.as_dict()
    out = []
    for section in b:
        for key, v in b[section].items():
            u = a.get(section, {}).get(key)
            same = u == v
            if not same and isinstance(u, (int, float)) and isinstance(v, (int, float)):
                same = math.isclose(u, v, rel_tol=_REL, abs_tol=0.0)
            if not same:
                out.append((f"{section}.{key}", u, v))
    return out


def known_params(
    model_id: str, fs: float, candidates: Iterable[tuple[str, Parameters]]
) -> tuple[str, Parameters] | None:
    """The first (label, parameters) among ``candidates`` whose model at ``fs`` is ``model_id``."""
    for label, params in candidates:
        try:
            if model_of_params(params, fs).id == model_id:
                return label, params
        except (ValueError, TypeError):
            continue
    return None


def _fmt(v: object) -> str:
    return f"{v:.6g}" if isinstance(v, float) else "modelled" if v is None else str(v)


def changes_markdown(changes: list[tuple[str, object, object]], old: str, new: str) -> str:
    """The parameter changes as a table with columns ``old`` and ``new``."""
    if not changes:
        return "no parameter differs"
    rows = "".join(f"| {k} | {_fmt(u)} | {_fmt(v)} |\n" for k, u, v in changes)
    return f"| parameter | {old} | {new} |\n|---|---|---|\n{rows}"


def set_params(gs: dict) -> Parameters | None:
    """The parameters a stored set was designed on (its provenance, verified against its own Ad, Bd,
    Cd: `core.gainset.design_params`), or None when it does not carry them."""
    return gs_mod.design_params(gs)


def redesigned(gs: dict, params: Parameters, base: Preset) -> tuple[Preset | None, str]:
    """(`base` with `gs`'s weights, observer variances and form, fs and u_max on `params`, "") or
    (None, why not): the last good weights redesigned on another model (the revert dialog)."""
    got = gs.get("provenance")
    prov: dict = got if isinstance(got, dict) else {}
    try:
        control = ControlSpec(
            fs=float(gs["fs"]),
            weights=Weights(np.asarray(prov["Q"], dtype=float), np.asarray(prov["R"], dtype=float)),
            u_max=np.asarray(gs["u_max"], dtype=float),
        )
        observer = ObserverSpec(
            np.asarray(prov["process"], dtype=float), np.asarray(prov["sensor"], dtype=float), gs["observer"]
        )
    except KeyError as e:
        return None, f"the set does not carry its weights (provenance has no {e.args[0]})"
    except (DesignError, TypeError, ValueError) as e:
        return None, f"the set's weights are not usable here: {e}"
    return dataclasses.replace(base, params=params, control=control, observer=observer), ""


@dataclass(frozen=True)
class ModelCheck:
    """The model part of the push pre-check.

    ``vehicle``: what the vehicle announces (None: unknown). ``set_id``: the set's model id.
    ``matches``: True / False when both are known, else None. ``vehicle_params``: (label,
    parameters) behind the vehicle's model when the tuner knows them. ``model``: the vehicle's
    model to validate the set on, when the tuner can rebuild it (same id, or known parameters).
    """

    vehicle: VehicleModelInfo | None
    set_id: str | None
    vehicle_params: tuple[str, Parameters] | None = None
    model: gs_mod.VehicleModel | None = None

    @property
    def matches(self) -> bool | None:
        if self.vehicle is None or self.set_id is None:
            return None
        return self.vehicle.id == self.set_id


def check(
    gs: dict, info: VehicleInfo | None, candidates: Iterable[tuple[str, Parameters]] = ()
) -> ModelCheck:
    """The model check of ``gs`` against the vehicle whose VehicleInfo is ``info``."""
    v = announced(info) if info is not None else None
    sid = set_model_id(gs)
    if v is None or sid is None:
        return ModelCheck(v, sid)
    if v.id == sid:
        return ModelCheck(v, sid, model=gs_mod.VehicleModel.from_gainset(gs, source=v.source))
    assert info is not None, "v is what info announces"
    found = known_params(v.id, float(info.fs), candidates)
    model = model_of_params(found[1], float(info.fs)) if found is not None else None
    return ModelCheck(v, sid, vehicle_params=found, model=model)
