"""What a fit means for the preset: a table with units, the fit-quality figure and a proposed update.

`proposal(result)` changes motor.tau and the inertias I_xx, I_yy, I_zz (implied through (2.2c)-(2.2e),
(2.7)) to the fitted values, but only those identified (fit.identify), whose 95 % interval is
tighter than `max_rel_ci` (default +-10 %), whose interval excludes the preset's value (a value the
flight agrees with is not a change: no "0.035 -> 0.035") and that the parameter checks accept; the
rest stay and are listed with the reason.

`table(result)` prints a number with its interval only where it is identified, "not identifiable
from this log" otherwise (the reasons below the table), the held-out rate prediction beside
"persistence" and the preset's model, and `rate_statement(result)`: what records at this rate can
and cannot support, and what logging rate would.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from typing import IO, TYPE_CHECKING

import numpy as np

from ..core.params import ParameterError
from ..core.presets import Preset
from ..core.vehicle_loop import LOOP_HZ
from .estimate import AXES, Estimate, FitResult

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["Proposal", "proposal", "table", "plot", "figure", "image", "rate_statement", "prediction_lines"]

#: The loop rate of the EAGLE firmware and of the project's recordings, Hz.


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
        if est.why:
            kept[key] = f"not identifiable from this log: {est.why}"
            continue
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


def _row(name: str, est: Estimate, unit: str, preset_value: float | None, scale: float = 1.0) -> str:
    pv = "" if preset_value is None else f"{preset_value * scale:10.4g}"
    if est.why:
        return f"{name:12} {'-':>10}  {'not identifiable (below)':>24}  {unit:12} {pv:>10}"
    if not (math.isfinite(est.lo) and math.isfinite(est.hi)):
        ci = f"{'(no interval)':>24}"
    else:
        ci = f"[{est.lo * scale:10.4g}, {est.hi * scale:10.4g}]"
    return f"{name:12} {est.value * scale:10.4g}  {ci}  {unit:12} {pv:>10}"


def _estimates(result: FitResult) -> list[tuple[str, Estimate, str, float | None, float]]:
    """(name, Estimate, unit, preset value, display scale) in table order."""
    d = result.params.derived
    rows: list[tuple[str, Estimate, str, float | None, float]] = [
        ("tau", result.tau, "ms", result.params.motor.tau, 1e3)
    ]
    rows += [
        (f"Gamma_n,{a}", result.Gamma_n[j], "rad/s^2/rps", d.Gamma_n[j], 1.0) for j, a in enumerate(AXES)
    ]
    rows += [
        (f"Gamma_u,{a}", result.Gamma_u[j], "rad/s^2", d.Gamma_u[j], 1.0)
        for j, a in enumerate(AXES)
        if not (result.model == "seed" and j < 2)
    ]
    rows += [(f"I{a}{a}", result.inertia[j], "kg m^2", d.inertia[j], 1.0) for j, a in enumerate(AXES)]
    if result.Izz_from_k4 is not None:
        rows.append(("Izz (2.2g)", result.Izz_from_k4, "kg m^2", d.inertia[2], 1.0))
    if result.disturbance is not None:
        rows += [(f"d,{a}", result.disturbance[j], "rad/s^2", 0.0, 1.0) for j, a in enumerate(AXES)]
    return rows


def rate_statement(result: FitResult) -> str:
    """What records at this fit's rate can and cannot support, and what logging rate would (module doc)."""
    rows = _estimates(result)
    ok = [n for n, e, *_ in rows if not e.why and math.isfinite(e.lo) and math.isfinite(e.hi)]
    no = [n for n, e, *_ in rows if e.why]
    fs = result.flight.fs
    pred = result.predictor
    z = pred.at(0.25) if pred is not None else None
    ratio = ""
    if z is not None:
        r = z.ratio("fitted")
        ratio = (
            f"; a rate predictor fitted on the records, held out {z.horizon_s:.2f} s ahead, is "
            + "/".join(f"{x:.2f}" for x in r)
            + "x persistence (roll/pitch/yaw)"
        )
    if result.decimated:
        step = 1.0 / fs
        return (
            f"What a {fs:.0f} Hz log can support (records {step * 1e3:.0f} ms apart, about one control "
            f"sample in {LOOP_HZ * step:.0f} of the {LOOP_HZ:.0f} Hz loop): the tracking bias and the trim, "
            "the constant disturbance torque for a given plant (eagle-tuner review --with-disturbance)"
            + ratio
            + (f"; identified here: {', '.join(ok)}" if ok else "")
            + ". It cannot support "
            + (", ".join(no) if no else "nothing refused here")
            + ": the motor time constant (~35 ms) is about one record interval and the loop changes u every "
            f"{1e3 / LOOP_HZ:.1f} ms, so the inputs between records, and with them the motor dynamics and "
            f"the inertias, are unknown. What would: the full loop rate ({LOOP_HZ:.0f} Hz, one record per control "
            "sample: eagle-tuner telemetry --record, the project's recorder), from which 30 s of reference "
            "steps give tau and the inertias within 1-2 % (docs/fit.md); in simulated flights Gamma_n and "
            "the roll/pitch inertias come out within 1 % from every 3rd sample (79 Hz) under smooth (1 Hz "
            "sine) references, not from every 7th under steps."
        )
    return (
        f"At the full loop rate ({fs:.0f} Hz) the records resolve the motor dynamics"
        + (f"; identified here: {', '.join(ok)}" if ok else "")
        + (f"; not identifiable from this flight: {', '.join(no)}" if no else "")
        + ratio
        + "."
    )


#: The columns of the held-out prediction table: (name in Horizon.rms, heading).
PREDICTION_COLUMNS = (
    ("mean", "rates' mean"),
    ("preset's model", "preset's model"),
    ("fitted model", "fitted model"),
)


def prediction_lines(v: dict | None, refused: str | None = None) -> list[str]:
    """The held-out rate prediction table of a `fit.predictor.Validation.as_dict()`: per horizon and
    axis the RMS of w (rad/s) of persistence, the rates' mean, the physics models and the fitted
    predictor, each x persistence; then the notes. One table for `fit`, `review` and the pages."""
    if v is None or not v.get("horizons"):
        return [f"rate prediction: cannot, because {refused or (v or {}).get('refused') or 'none was made'}"]
    hz = v["horizons"]
    names = [(k, head) for k, head in PREDICTION_COLUMNS if any(k in z["rms"] for z in hz)]
    lines = [
        f"rate prediction, {v.get('method', 'held out')} (airborne records): RMS error of w (rad/s) and x persistence",
        f"  {'horizon':>8} {'axis':6} {'persistence':>11}"
        + "".join(f" {head:>16}" for _, head in names)
        + f" {'fitted predictor':>28}",
    ]
    for z in hz:
        rms, ratio = z["rms"], z["ratio_to_persistence"]
        for j, a in enumerate(("roll", "pitch", "yaw")):
            cells = ""
            for k, _ in names:
                x = rms.get(k, [None] * 3)[j]
                cells += f" {x:8.3f} ({ratio[k][j]:.2f}x)" if x is not None else f" {'-':>16}"
            fit = f"{rms['fitted'][j]:.3f} ({ratio['fitted'][j]:.2f}x, {z['chosen'][j]})"
            lines.append(
                f"  {z['horizon_s'] * 1e3:5.0f} ms {a:6} {rms['persistence'][j]:11.3f}{cells} {fit:>28}"
            )
    for z in hz:
        for n in z["notes"]:
            lines.append(f"  note: {n}")
    return lines


def table(result: FitResult) -> str:
    lines = [f"{'parameter':12} {'fitted':>10}  {'95 % interval':>24}  {'unit':12} {'preset':>10}"]
    rows = _estimates(result)
    for name, est, unit, pv, scale in rows:
        lines.append(_row(name, est, unit, pv, scale))
    refused = [(name, est) for name, est, *_ in rows if est.why]
    if refused:
        lines.append("not identifiable from this log:")
        for name, est in refused:
            lines.append(f"  {name}: {est.why}")
    p = result.prediction
    if not result.decimated:
        lines.append(
            f"held-out prediction of w by the physics model, {p.horizon_s * 1e3:.0f} ms ahead, RMS rad/s (x, y, z):"
        )
        for name, v in (("fitted", p.rms_fit), ("preset", p.rms_preset), ("hold w[k]", p.rms_hold)):
            lines.append(f"  {name:10} " + "  ".join(f"{x:.4f}" for x in v))
    if result.predictor is not None:
        lines += prediction_lines(result.predictor.as_dict())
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
    lines.append(rate_statement(result))
    return "\n".join(lines)


def plot(result: FitResult, path: str | os.PathLike[str] | IO[bytes], *, seconds: float = 4.0) -> None:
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


def figure(result: FitResult, *, seconds: float = 4.0, dpi: int = 100) -> Figure:
    """The fit-quality figure (a matplotlib Figure, no pyplot state, Agg-safe): held out, the measured
    rates against the rate predictor and "rates stay as they are" (a decimated log; with the
    predictor's RMS per axis beside persistence and the preset's model), or against the fitted and
    the preset's physics models (a full-rate recording)."""
    # lazy: matplotlib.figure costs ~280 ms after eagle_tuner.fit (-X importtime, 2026-12-15), and
    # the fits and reviews that draw no figure (`eagle-tuner fit` without --plot, `review`) skip it
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 7), dpi=dpi)
    axs = fig.subplots(4, 1, gridspec_kw={"height_ratios": [1, 1, 1, 0.8]})
    v = result.predictor
    z = v.at(0.25) if v is not None and not v.refused else None
    if result.decimated and z is not None and z.traces:
        tr = z.traces
        sel = tr["t"] <= tr["t"][0] + seconds
        for j, a in enumerate(AXES):
            ax = axs[j]
            ax.plot(tr["t"][sel], tr["measured"][sel, j], color="0.6", lw=0.8, label="measured")
            ax.plot(tr["t"][sel], tr["fitted"][sel, j], color="tab:blue", lw=1.2, label="rate predictor")
            ax.plot(
                tr["t"][sel], tr["persistence"][sel, j], color="tab:green", lw=0.8, ls=":", label="rates stay"
            )
            ax.set_ylabel(f"w{a} (rad/s)")
            ax.set_title(
                f"{a}: RMS {z.rms['fitted'][j]:.3f} predictor ({z.ratio('fitted')[j]:.2f}x persistence, "
                f"{z.chosen[j]}), {z.rms['persistence'][j]:.3f} persistence",
                fontsize=9,
            )
            if j == 0:
                ax.legend(loc="upper right", fontsize=8, ncol=3)
        bars = [("predictor", z.rms["fitted"], "tab:blue"), ("persistence", z.rms["persistence"], "0.6")]
        if "preset's model" in z.rms:
            bars.append(("preset's model", z.rms["preset's model"], "tab:orange"))
        title = f"{z.horizon_s * 1e3:.0f} ms-ahead rate prediction on held-out records; tau not identifiable"
    else:
        p = result.prediction
        sel = p.t <= p.t[0] + seconds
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
        bars = [
            ("fitted", p.rms_fit, "tab:blue"),
            ("preset", p.rms_preset, "tab:orange"),
            ("hold", p.rms_hold, "0.6"),
        ]
        tau = (
            f"tau = {result.tau.value * 1e3:.1f} ms [{result.tau.lo * 1e3:.1f}, {result.tau.hi * 1e3:.1f}]"
            if result.tau.identified
            else "tau not identifiable"
        )
        title = f"{p.horizon_s * 1e3:.0f} ms-ahead prediction on held-out data; {tau}"
    axs[2].set_xlabel("t (s), held-out data")
    ax = axs[3]
    x = np.arange(3)
    width = 0.8 / len(bars)
    for k, (name, vals, c) in enumerate(bars):
        ax.bar(x + (k - (len(bars) - 1) / 2) * width, vals, width=width * 0.95, color=c, label=name)
    ax.set_xticks(x, [f"w{a}" for a in AXES])
    ax.set_ylabel("RMS (rad/s)")
    ax.legend(fontsize=8, ncol=3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig
