"""Pure renderings of a design for the page: markdown tables, warnings and the pole chart image."""

from __future__ import annotations

import math

import numpy as np

from ..core.model import STATE_NAMES

__all__ = ["matrix_markdown", "gains_markdown", "metrics_markdown", "warnings", "poles_image", "summary_markdown",
           "margins_markdown"]

_Y = ("q1", "q2", "q3", "wx", "wy", "wz")


def _fmt(v: float) -> str:
    if v == 0.0:
        return "0"
    a = abs(v)
    return f"{v:.4g}" if 1e-3 <= a < 1e5 else f"{v:.3e}"


def matrix_markdown(M: np.ndarray, rows, cols) -> str:
    head = "| |" + "|".join(cols) + "|\n|" + "---|" * (len(cols) + 1) + "\n"
    body = "".join(f"|**{r}**|" + "|".join(_fmt(float(x)) for x in row) + "|\n" for r, row in zip(rows, M))
    return head + body


def gains_markdown(design) -> str:
    """K (3x9) and L (9x6, transposed to 6 rows so it fits the panel) as tables."""
    k = matrix_markdown(design.K, ("ux", "uy", "uz"), STATE_NAMES)
    lt = matrix_markdown(design.L.T, _Y, STATE_NAMES)
    return f"**K** (u = -K (x̂ - x_ref))\n\n{k}\n**L'** ({design.observer} form, rows = measurement)\n\n{lt}"


def metrics_markdown(preview) -> str:
    def f(v, unit=""):
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.3g}{unit}"

    rows = "".join(
        f"|{axis}|{f(m.rise, ' s')}|{f(m.overshoot, ' %')}|{f(m.settling, ' s')}|{f(m.peak_u)}|{f(100 * m.saturation, ' %')}|\n"
        for axis, m in zip(("roll", "pitch", "yaw"), preview.metrics))
    step = ", ".join(f"{v:g}" for v in preview.ref_deg)
    return (f"Step ({step}) deg, {preview.source} model\n\n|axis|rise|overshoot|settling|peak abs u|saturated|\n"
            "|---|---|---|---|---|---|\n" + rows)


def warnings(design, preview) -> list[str]:
    out = []
    rho = design.spectral_radius
    if rho >= 1.0:
        out.append(f"unstable: spectral radius {rho:.5f} >= 1")
    elif rho > 0.999:
        out.append(f"very slow: spectral radius {rho:.5f} is close to 1")
    if design.observer_spectral_radius > 0.999:
        out.append(f"slow observer: spectral radius {design.observer_spectral_radius:.5f}")
    if not design.controllable:
        out.append("not controllable")
    if not design.observable:
        out.append("not observable")
    sat = [axis for axis, m in zip(("roll", "pitch", "yaw"), preview.metrics) if m.saturation > 0.0]
    if sat:
        out.append("saturating on the preview step: " + ", ".join(sat) + " (inputs hit u_max)")
    return out


def summary_markdown(design, preview) -> str:
    w = warnings(design, preview)
    lines = [f"spectral radius **{design.spectral_radius:.5f}** (observer {design.observer_spectral_radius:.5f}), "
             f"fs {design.fs:g} Hz"]
    lines += [f"⚠️ {x}" for x in w] or ["stable, no saturation on the preview step"]
    return "\n\n".join(lines)


def poles_image(poles: np.ndarray, observer_poles: np.ndarray | None = None, *, size: int = 220,
                zoom: bool = True) -> np.ndarray:
    """RGB image of the unit circle with closed-loop poles (blue) and observer poles (orange).

    With ``zoom`` the view is a window near z = 1, where the poles of a fast-sampled loop crowd, so
    that a change of weight is visible; the unit-circle arc through the window shows the margin.
    """
    img = np.full((size, size, 3), 255, dtype=np.uint8)
    allp = np.concatenate([poles, observer_poles if observer_poles is not None else []])
    if zoom:
        half = max(0.05, float(np.max(np.abs(allp - 1.0))) * 1.15)
        half = min(half, 1.1)
        cx, cy = 1.0 - 0.8 * half, 0.0  # z = 1 sits just inside the right edge
    else:
        half, cx, cy = 1.1, 0.0, 0.0
    span = 2.0 * half

    def to_px(z):
        x = ((np.real(z) - (cx - half)) / span * (size - 1))
        y = ((cy + half - np.imag(z)) / span * (size - 1))
        return x, y

    yy, xx = np.mgrid[0:size, 0:size]
    re = (cx - half) + xx / (size - 1) * span
    im = (cy + half) - yy / (size - 1) * span
    px = span / size
    ring = np.abs(np.hypot(re, im) - 1.0) < 1.2 * px
    img[(np.abs(re) < 0.6 * px) | (np.abs(im) < 0.6 * px)] = (200, 200, 200)
    img[ring] = (60, 60, 60)
    for z, colour in [(poles, (30, 90, 220))] + ([(observer_poles, (240, 140, 20))] if observer_poles is not None else []):
        x, y = to_px(np.asarray(z))
        for xi, yi in zip(x, y):
            m = (xx - xi) ** 2 + (yy - yi) ** 2 <= 9.0
            img[m] = colour
    return img


def margins_markdown(m) -> str:
    """core.margins.Margins as a table: per input channel (others closed) and the disk margin."""
    def f(v, unit=""):
        return "inf" if v == math.inf else ("-" if isinstance(v, float) and math.isnan(v) else f"{v:.3g}{unit}")

    rows = "".join(f"|{ch}|{f(c.gain_margin_db, ' dB')}|{f(c.phase_margin_deg, ' deg')}|{f(c.crossover_hz, ' Hz')}|"
                   f"{f(c.delay_margin_ms, ' ms')}|\n" for ch, c in zip(("ux", "uy", "uz"), m.channels))
    lo, hi = m.disk_gain_db
    return (f"Margins of the {m.loop} loop, broken at the plant input\n\n"
            "|input|gain margin|phase margin|crossover|delay margin|\n|---|---|---|---|---|\n" + rows +
            f"\ndisk margin {m.disk_alpha:.3g}: all inputs at once tolerate {lo:.3g} to {hi:.3g} dB and "
            f"{m.disk_phase_deg:.3g} deg")
