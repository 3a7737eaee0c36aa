"""`eagle-tuner design`: derived constants, discrete model, gains, poles and margins of a preset."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from ..core.margins import margins
from ._common import add_preset_args, load_design

if TYPE_CHECKING:
    from ..core.design import Design


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("design", help="print the derived constants, Ad, Bd, Cd, K, L, poles and margins")
    add_preset_args(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.set_defaults(func=run)


def design_report(d: Design) -> dict:
    """The design as plain JSON-ready values (keys documented in the README)."""
    der = d.derived
    m = margins(d)
    return {
        "preset": None,
        "n_h": der.n_h,
        "k1": der.k1,
        "k2": der.k2,
        "k3": der.k3.tolist(),
        "k4": der.k4.tolist(),
        "Gamma_n": der.Gamma_n.tolist(),
        "Gamma_u": der.Gamma_u.tolist(),
        "u_hover": der.u_hover,
        "fs": d.fs,
        "Ad": d.Ad.tolist(),
        "Bd": d.Bd.tolist(),
        "Cd": d.Cd.tolist(),
        "K": d.K.tolist(),
        "L": d.L.tolist(),
        "observer": d.observer,
        "poles": [[float(p.real), float(p.imag)] for p in d.poles],
        "observer_poles": [[float(p.real), float(p.imag)] for p in d.observer_poles],
        "spectral_radius": d.spectral_radius,
        "observer_spectral_radius": d.observer_spectral_radius,
        "controllable": d.controllable,
        "observable": d.observable,
        "margins": {
            "loop": m.loop,
            "gain_margin_db": [
                c.gain_margin_db if np.isfinite(c.gain_margin_db) else None for c in m.channels
            ],
            "phase_margin_deg": [
                c.phase_margin_deg if np.isfinite(c.phase_margin_deg) else None for c in m.channels
            ],
            "crossover_hz": [c.crossover_hz if np.isfinite(c.crossover_hz) else None for c in m.channels],
            "disk_alpha": m.disk_alpha,
            "disk_gain_db": list(m.disk_gain_db),
            "disk_phase_deg": m.disk_phase_deg,
        },
    }


def _matrix(name: str, a: npt.ArrayLike) -> str:
    a = np.asarray(a)
    rows = [" ".join(f"{v:11.4g}" for v in row) for row in a]
    return f"{name} ({a.shape[0]}x{a.shape[1]}):\n  " + "\n  ".join(rows)


def run(args: argparse.Namespace) -> int:
    preset, d = load_design(args)
    r = design_report(d)
    r["preset"] = preset.meta.name
    if args.json:
        print(json.dumps(r, indent=1))
        return 0
    der = d.derived
    print(f"preset {preset.meta.group}/{preset.meta.name}: fs = {d.fs:g} Hz, observer form {d.observer}")
    print(
        f"  k1 = {der.k1:.6g} rps   k2 = {der.k2:.6g} 1/s   n_h = {der.n_h:.6g} rps   u_hover = {der.u_hover:.4f}"
    )
    print(
        f"  k3 = {np.array2string(der.k3, precision=5)} 1/s^2/rps   k4 = {np.array2string(der.k4, precision=5)}"
    )
    print(f"  Gamma_n = diag{np.array2string(der.Gamma_n, precision=5)} rad/s^2/rps")
    print(f"  Gamma_u = diag{np.array2string(der.Gamma_u, precision=5)} rad/s^2")
    for name in ("Ad", "Bd", "Cd", "K", "L"):
        print(_matrix(name, getattr(d, name)))
    print("closed-loop poles |z|: " + " ".join(f"{abs(p):.5f}" for p in d.poles))
    print(
        f"spectral radius (Ad - Bd K) = {d.spectral_radius:.6f}; observer = {d.observer_spectral_radius:.6f}"
    )
    m = r["margins"]
    for j, axis in enumerate("xyz"):
        gm, pm, fc = m["gain_margin_db"][j], m["phase_margin_deg"][j], m["crossover_hz"][j]
        gm_s = f"{gm:.1f} dB" if gm is not None else "inf"
        pm_s = f"{pm:.1f} deg" if pm is not None else "inf"
        fc_s = f"{fc:.2f} Hz" if fc is not None else "-"
        print(f"  u_{axis} loop (with observer): gain margin {gm_s}, phase margin {pm_s} at {fc_s}")
    print(
        f"  disk margin alpha = {m['disk_alpha']:.3f}: all loops tolerate gain {m['disk_gain_db'][0]:.1f}..+"
        f"{m['disk_gain_db'][1]:.1f} dB or phase +-{m['disk_phase_deg']:.1f} deg at once"
    )
    return 0
