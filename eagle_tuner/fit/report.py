"""What a fit means for the preset: a table with units, the fit-quality figure and a proposed update.

`proposal(result)` changes motor.tau and the inertias I_xx, I_yy, I_zz (implied through (2.2c)-(2.2e),
(2.7)) to the fitted values, but only those whose 95 % interval is tighter than `max_rel_ci`
(default +-10 %), whose interval excludes the preset's value (a value the flight agrees with is not
a change: no "0.035 -> 0.035") and that the parameter checks accept; the rest stay and are listed
with the reason.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..core.params import ParameterError
from ..core.presets import Preset
from .estimate import AXES, FitResult

__all__ = ["Proposal", "proposal", "table", "plot", "figure", "image"]


@dataclass(frozen=True, eq=False)
class Proposal:
    preset: Preset  #: the updated preset (same name: rename before saving)
    changes: dict  #: key -> {"old", "new", "ci95"}
    kept: dict  #: key -> reason it was not changed


def proposal(result: FitResult, preset: Preset, *, max_rel_ci: float = 0.10) -> Proposal:
    params = preset.params
    candidates = [("motor.tau", result.tau, params.motor.tau)]
    for name, est in zip(("Ixx", "Iyy", "Izz"), result.inertia):
        candidates.append((f"airframe.{name}", est, getattr(params.airframe, name)))
    changes, kept = {}, {}
    for key, est, old in candidates:
        if key == "motor.tau" and not result.tau_identified:
            kept[key] = "not identifiable from this flight (see the notes)"
            continue
        if key.startswith("airframe.") and result.k1_mismatch:
            kept[key] = "the preset's k1 disagrees with the flight: fit k1 too, or check Kv (see the notes)"
            continue
        if not (math.isfinite(est.lo) and math.isfinite(est.hi)):
            kept[key] = "no finite 95 % interval (the data do not bound it)"
            continue
        if not est.rel_halfwidth <= max_rel_ci:
            kept[key] = (
                f"95 % interval +-{100 * est.rel_halfwidth:.1f} % is wider than +-{100 * max_rel_ci:g} %"
            )
            continue
        if est.lo <= old <= est.hi or f"{old:.4g}" == f"{est.value:.4g}":
            unit, scale = ("ms", 1e3) if key == "motor.tau" else ("kg m^2", 1.0)
            kept[key] = (
                f"the flight agrees with {old * scale:.4g} {unit} (95 % interval "
                f"{est.lo * scale:.4g} .. {est.hi * scale:.4g} {unit}): nothing to change"
            )
            continue
        try:
            params = params.replace(key, float(est.value))
        except ParameterError as e:
            kept[key] = str(e)
            continue
        changes[key] = {"old": old, "new": float(est.value), "ci95": [est.lo, est.hi]}
    desc = f"{preset.meta.description} | fitted to {result.flight.source or 'telemetry'}: " + ", ".join(
        f"{k} {v['old']:.4g} -> {v['new']:.4g}" for k, v in changes.items()
    )
    updated = dataclasses.replace(
        preset, params=params, meta=dataclasses.replace(preset.meta, description=desc.strip(" |"), created="")
    )
    return Proposal(preset=updated, changes=changes, kept=kept)


def _row(name: str, est, unit: str, preset_value: float | None, scale: float = 1.0) -> str:
    pv = "" if preset_value is None else f"{preset_value * scale:10.4g}"
    if math.isnan(est.lo) or math.isnan(est.hi):
        ci = f"{'(no interval)':>22}"
    else:
        ci = f"[{est.lo * scale:9.4g}, {est.hi * scale:9.4g}]"
    return f"{name:12} {est.value * scale:10.4g}  {ci}  {unit:12} {pv:>10}"


def table(result: FitResult) -> str:
    d = result.params.derived
    lines = [f"{'parameter':12} {'fitted':>10}  {'95 % interval':>22}  {'unit':12} {'preset':>10}"]
    lines.append(_row("tau", result.tau, "ms", result.params.motor.tau, 1e3))
    for j, a in enumerate(AXES):
        lines.append(_row(f"Gamma_n,{a}", result.Gamma_n[j], "rad/s^2/rps", d.Gamma_n[j]))
    for j, a in enumerate(AXES):
        if result.model == "seed" and j < 2:
            continue
        lines.append(_row(f"Gamma_u,{a}", result.Gamma_u[j], "rad/s^2", d.Gamma_u[j]))
    for j, a in enumerate(AXES):
        lines.append(_row(f"I{a}{a}", result.inertia[j], "kg m^2", d.inertia[j]))
    if result.Izz_from_k4 is not None:
        lines.append(_row("Izz (2.2g)", result.Izz_from_k4, "kg m^2", d.inertia[2]))
    if result.disturbance is not None:
        for j, a in enumerate(AXES):
            lines.append(_row(f"d,{a}", result.disturbance[j], "rad/s^2", 0.0))
    p = result.prediction
    lines.append(f"held-out prediction of w, {p.horizon_s * 1e3:.0f} ms ahead, RMS rad/s (x, y, z):")
    for name, v in (("fitted", p.rms_fit), ("preset", p.rms_preset), ("hold w[k]", p.rms_hold)):
        lines.append(f"  {name:10} " + "  ".join(f"{x:.4f}" for x in v))
    if result.decimated:
        lines.append(
            f"{result.samples} records at ~{result.flight.fs:.0f} Hz ({result.train_samples} windows fitted, "
            f"{result.test_samples} held out), windows of {result.window_s * 1e3:.0f} ms, model {result.model}"
        )
    else:
        lines.append(
            f"{result.samples} samples at {result.flight.fs:g} Hz ({result.train_samples} fitted, "
            f"{result.test_samples} held out), windows of {result.window_s * 1e3:.0f} ms, model "
            f"{result.model}, input delay {result.delay_samples} sample(s)"
        )
    for note in result.notes:
        lines.append(f"note: {note}")
    return "\n".join(lines)


def plot(result: FitResult, path, *, seconds: float = 4.0) -> None:
    """PNG: held-out w per axis, measured against the fitted and the preset model's predictions."""
    figure(result, seconds=seconds).savefig(path, format="png")


def image(result: FitResult, *, seconds: float = 4.0, dpi: int = 70) -> np.ndarray:
    """The same figure as an (H, W, 3) uint8 array (for viser's add_image)."""
    # lazy: matplotlib.backends.backend_agg costs ~180 ms after eagle_tuner.fit (-X importtime, 2026-12-15)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = figure(result, seconds=seconds, dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()


def figure(result: FitResult, *, seconds: float = 4.0, dpi: int = 100):
    """The fit-quality figure (a matplotlib Figure, no pyplot state, Agg-safe)."""
    # lazy: matplotlib.figure costs ~280 ms after eagle_tuner.fit (-X importtime, 2026-12-15), and
    # the fits and reviews that draw no figure (`eagle-tuner fit` without --plot, `review`) skip it
    from matplotlib.figure import Figure

    p = result.prediction
    sel = p.t <= p.t[0] + seconds
    fig = Figure(figsize=(9, 7), dpi=dpi)
    axs = fig.subplots(4, 1, gridspec_kw={"height_ratios": [1, 1, 1, 0.8]})
    for j, a in enumerate(AXES):
        ax = axs[j]
        ax.plot(p.t[sel], p.measured[sel, j], color="0.6", lw=0.8, label="measured")
        ax.plot(p.t[sel], p.fit[sel, j], color="tab:blue", lw=1.2, label="fitted model")
        ax.plot(p.t[sel], p.preset[sel, j], color="tab:orange", lw=1.0, ls="--", label="preset model")
        ax.set_ylabel(f"w{a} (rad/s)")
        ax.set_title(
            f"{a}: RMS {p.rms_fit[j]:.3f} fitted, {p.rms_preset[j]:.3f} preset, {p.rms_hold[j]:.3f} hold",
            fontsize=9,
        )
        if j == 0:
            ax.legend(loc="upper right", fontsize=8, ncol=3)
    axs[2].set_xlabel("t (s), held-out data")
    ax = axs[3]
    x = np.arange(3)
    for k, (name, v, c) in enumerate(
        (
            ("fitted", p.rms_fit, "tab:blue"),
            ("preset", p.rms_preset, "tab:orange"),
            ("hold", p.rms_hold, "0.6"),
        )
    ):
        ax.bar(x + (k - 1) * 0.27, v, width=0.25, color=c, label=name)
    ax.set_xticks(x, [f"w{a}" for a in AXES])
    ax.set_ylabel("RMS (rad/s)")
    ax.legend(fontsize=8, ncol=3)
    tau = (
        f"tau = {result.tau.value * 1e3:.1f} ms [{result.tau.lo * 1e3:.1f}, {result.tau.hi * 1e3:.1f}]"
        if math.isfinite(result.tau.lo)
        else f"tau = {result.tau.value * 1e3:.1f} ms (not fitted: not identifiable)"
    )
    fig.suptitle(f"{p.horizon_s * 1e3:.0f} ms-ahead prediction on held-out data; {tau}", fontsize=10)
    fig.tight_layout()
    return fig
