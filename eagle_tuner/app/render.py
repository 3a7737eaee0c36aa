"""Pure renderings of a design for the page: HTML tables and lines, warnings and the pole chart (SVG).

What the Tune tab shows after every edit is HTML, not markdown: viser's page parses markdown into
components (react-markdown, a Mantine component per paragraph, cell and bold run) on each update,
where an HTML string is set as it is (benchmarks/bench_app.py).
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ..core.model import STATE_NAMES

if TYPE_CHECKING:
    from ..core.design import Design
    from ..core.margins import Margins
    from .preview import Preview

__all__ = [
    "matrix_markdown",
    "matrix_html",
    "gains_html",
    "metrics_html",
    "warnings",
    "poles_svg",
    "summary_markdown",
    "summary_html",
    "inline_html",
    "margins_markdown",
    "verdict_line",
]

_Y = ("q1", "q2", "q3", "wx", "wy", "wz")


def _fmt(v: float) -> str:
    if v == 0.0:
        return "0"
    a = abs(v)
    return f"{v:.4g}" if 1e-3 <= a < 1e5 else f"{v:.3e}"


def matrix_markdown(M: np.ndarray, rows: Sequence[str], cols: Sequence[str]) -> str:
    head = "| |" + "|".join(cols) + "|\n|" + "---|" * (len(cols) + 1) + "\n"
    body = "".join(f"|**{r}**|" + "|".join(_fmt(float(x)) for x in row) + "|\n" for r, row in zip(rows, M))
    return head + body


_TABLE = (
    '<table style="border-collapse: collapse; font-size: 0.6em; font-variant-numeric: tabular-nums; '
    'white-space: nowrap">'
)
# Narrow cells: ten columns of K and L' fit the docked panel without scrolling.
_CELL = 'style="border: 1px solid #dee2e6; padding: 1px 2px; text-align: right"'


def matrix_html(M: np.ndarray, rows: Sequence[str], cols: Sequence[str]) -> str:
    """A matrix as a plain HTML table (what the browser shows of K and L on every slider event).

    HTML rather than markdown: viser's page parses markdown and builds a component per cell on each
    update, ~10 ms for K and L in a browser without a GPU; an HTML string is set as it is.
    """
    head = "<tr><th></th>" + "".join(f"<th {_CELL}>{c}</th>" for c in cols) + "</tr>"
    body = "".join(
        f"<tr><th {_CELL}>{r}</th>" + "".join(f"<td {_CELL}>{_fmt(float(x))}</td>" for x in row) + "</tr>"
        for r, row in zip(rows, M)
    )
    # Nine columns do not always fit the panel: the table scrolls sideways rather than wrap.
    return '<div style="overflow-x: auto; margin-bottom: 0.6em">' + _TABLE + head + body + "</table></div>"


def gains_html(design: Design) -> str:
    """K (3x9) and L (9x6, transposed to 6 rows so it fits the panel) as tables."""
    k = matrix_html(design.K, ("ux", "uy", "uz"), STATE_NAMES)
    lt = matrix_html(design.L.T, _Y, STATE_NAMES)
    return (
        f"<div><b>K</b> (u = -K (x̂ - x_ref))</div>{k}"
        f"<div><b>L'</b> ({design.observer} form, rows = measurement)</div>{lt}"
    )


def _num(v: float | None, unit: str = "") -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.3g}{unit}"


_BOLD = re.compile(r"\*\*(.+?)\*\*")
_CODE = re.compile(r"`([^`]+)`")
#: A line of text as viser's markdown shows one (Mantine's "sm" text, its padding).
_P = '<p style="font-size: 0.875rem; margin: 0 0 0.45em 0; overflow-wrap: anywhere">'


def inline_html(text: str) -> str:
    """One line of the page's markdown-like text as HTML: escaped, **bold** and `code` kept."""
    out = _BOLD.sub(r"<b>\1</b>", html.escape(text, quote=False))
    return _CODE.sub(r"<code>\1</code>", out)


def _lines_html(lines: Sequence[str]) -> str:
    return '<div style="padding: 0 0.75em">' + "".join(f"{_P}{inline_html(x)}</p>" for x in lines) + "</div>"


_MCELL = 'style="border: 1px solid #dee2e6; padding: 1px 4px; text-align: right"'


def metrics_html(preview: Preview) -> str:
    """The Tune table: sim.simulate()'s metrics of the preview run, under the line naming its scenario."""
    head = f"**Scenario** {preview.scenario}"
    if preview.metrics is None or preview.verdict is None:  # both or neither (the simulator's)
        return _lines_html([head, "Metrics and the nonlinear verdict appear when the simulator is warm."])
    cols = ("axis", "rise", "overshoot", "settling", "peak abs u", "limited", "longest limited")
    rows = "".join(
        "<tr>"
        + "".join(
            f"<td {_MCELL}>{c}</td>"
            for c in (
                axis,
                _num(m.rise_s, " s"),
                _num(m.overshoot_pct, " %"),
                _num(m.settling_s, " s"),
                _num(m.peak_u),
                _num(100 * s.share, " %"),
                _num(1000 * s.longest_s, " ms"),
            )
        )
        + "</tr>"
        for axis, m, s in zip(("roll", "pitch", "yaw"), preview.metrics.axes, preview.verdict.saturation)
    )
    table = (
        '<div style="overflow-x: auto; margin: 0 0.75em 0.6em"><table style="border-collapse: collapse; '
        'font-size: 0.75rem; font-variant-numeric: tabular-nums; white-space: nowrap"><thead><tr>'
        + "".join(f"<th {_MCELL}>{c}</th>" for c in cols)
        + f"</tr></thead><tbody>{rows}</tbody></table></div>"
    )
    v = preview.verdict
    return (
        _lines_html([head])
        + table
        + _lines_html(
            [
                f"nonlinear verdict: **{v.kind}** - {v.detail}",
                "(- = not defined: no step on the axis, 90 % never reached, or not settled; "
                "definitions in docs/simulator.md)",
            ]
        )
    )


def warnings(design: Design, preview: Preview) -> list[str]:
    """What is wrong with a design: the linear checks, then the nonlinear verdict when it is not fine."""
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
    v = preview.verdict
    if v is not None and not v.fine:
        out.append(f"nonlinear preview **{v.headline}**: {v.detail}")
    return out


def verdict_line(preview: Preview) -> str:
    """The summary's verdict line for a design whose preview is fine (or not yet simulated)."""
    v = preview.verdict
    if v is None:
        return "nonlinear verdict: pending (the simulator is warming up; linear preview shown)"
    brief = v.brief_saturation()
    return f"nonlinear preview **{v.headline}**" + (
        f"; brief saturation (share of samples, longest), tracking kept: {brief}" if brief else ""
    )


def summary_markdown(design: Design, preview: Preview) -> str:
    w = warnings(design, preview)
    lines = [
        f"spectral radius **{design.spectral_radius:.5f}** (observer {design.observer_spectral_radius:.5f}), "
        f"fs {design.fs:g} Hz"
    ]
    v = preview.verdict
    if v is None or v.fine:
        lines.append(verdict_line(preview))
    lines += [f"⚠️ {x}" for x in w]
    return "\n\n".join(lines)


def summary_html(design: Design, preview: Preview) -> str:
    """`summary_markdown` as HTML (what the page shows after every edit)."""
    return _lines_html(summary_markdown(design, preview).split("\n\n"))


def _pole_window(allp: np.ndarray, zoom: bool) -> tuple[float, float, float]:
    """(centre x, centre y, half width) of the z-plane window the pole chart shows."""
    if not zoom:
        return 0.0, 0.0, 1.1
    half = min(1.1, max(0.05, float(np.max(np.abs(allp - 1.0))) * 1.15)) if allp.size else 1.1
    return 1.0 - 0.8 * half, 0.0, half  # z = 1 sits just inside the right edge


def poles_svg(
    poles: np.ndarray, observer_poles: np.ndarray | None = None, *, size: int = 220, zoom: bool = True
) -> str:
    """An inline SVG of the unit circle with closed-loop poles (blue) and observer poles (orange).

    With ``zoom`` the view is a window near z = 1, where the poles of a fast-sampled loop crowd, so
    that a change of weight is visible; the unit-circle arc through the window shows the margin.
    SVG rather than a PNG: building it costs ~0.1 ms where drawing and encoding an image cost ~5 ms
    on every slider event, and the browser draws it crisply at any zoom.
    """
    poles = np.asarray(poles, dtype=complex)
    obs = np.asarray(observer_poles, dtype=complex) if observer_poles is not None else np.zeros(0, complex)
    cx, cy, half = _pole_window(np.concatenate([poles, obs]), zoom)
    scale = size / (2.0 * half)  # px per unit of z

    def px(z: complex) -> tuple[float, float]:
        return (z.real - (cx - half)) * scale, (cy + half - z.imag) * scale

    ox, oy = px(0j)
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{size}" height="{size}" viewBox="0 0 {size} {size}" '
        'role="img" aria-label="closed-loop poles in the z-plane">',
        f'<rect width="{size}" height="{size}" fill="#fff" stroke="#ccc"/>',
        f'<line x1="0" y1="{oy:.1f}" x2="{size}" y2="{oy:.1f}" stroke="#c8c8c8"/>',
        f'<line x1="{ox:.1f}" y1="0" x2="{ox:.1f}" y2="{size}" stroke="#c8c8c8"/>',
        f'<circle cx="{ox:.1f}" cy="{oy:.1f}" r="{scale:.1f}" fill="none" stroke="#3c3c3c" stroke-width="1.5"/>',
    ]
    for zs, colour, kind in ((poles, "#1e5adc", "pole"), (obs, "#f08c14", "observer")):
        for z in zs:
            x, y = px(complex(z))
            parts.append(
                f'<circle class="{kind}" cx="{x:.1f}" cy="{y:.1f}" r="3" fill="{colour}">'
                f"<title>{kind} z = {z.real:.5f}{z.imag:+.5f}j, |z| = {abs(z):.5f}</title></circle>"
            )
    parts.append("</svg>")
    return "".join(parts)


def margins_markdown(m: Margins) -> str:
    """core.margins.Margins as a table: per input channel (others closed) and the disk margin."""

    def f(v: float, unit: str = "") -> str:

        return (
            "inf" if v == math.inf else ("-" if isinstance(v, float) and math.isnan(v) else f"{v:.3g}{unit}")
        )

    rows = "".join(
        f"|{ch}|{f(c.gain_margin_db, ' dB')}|{f(c.phase_margin_deg, ' deg')}|{f(c.crossover_hz, ' Hz')}|"
        f"{f(c.delay_margin_ms, ' ms')}|\n"
        for ch, c in zip(("ux", "uy", "uz"), m.channels)
    )
    lo, hi = m.disk_gain_db
    return (
        f"Margins of the {m.loop} loop, broken at the plant input\n\n"
        "|input|gain margin|phase margin|crossover|delay margin|\n|---|---|---|---|---|\n"
        + rows
        + f"\ndisk margin {m.disk_alpha:.3g}: all inputs at once tolerate {lo:.3g} to {hi:.3g} dB and "
        f"{m.disk_phase_deg:.3g} deg"
    )
