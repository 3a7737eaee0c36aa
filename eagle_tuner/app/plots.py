"""uPlot charts of one tab: attitude with reference, body rates, motor speeds, inputs with limits.

One `TimePlots` set exists per data source (preview, live simulation, vehicle telemetry). uPlot
resends every point on each update (field notes), so callers decimate to about 1000 points per
series and update at 30 Hz or less; 400 points per chart keep a software-rendered browser fluid. Optional overlays: the model's prediction on the attitude
chart and a min-max band (robustness) drawn with uPlot bands.

Axis ranges are chosen here, not by uPlot: with the 3D scene animating, the browser's uPlot was
seen (headless Chromium, software WebGL) to keep the scales of a chart's first data forever while
its data moved on, so lines left the plot. The x range is fixed per chart and the y range is
refitted here with hysteresis (`fit_range`); a changed range is sent as new scales, which makes the
client rebuild the chart with the current data.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

if TYPE_CHECKING:
    import numpy.typing as npt
    import viser
    from viser.uplot import Series

__all__ = ["TimePlots", "decimate", "fit_range", "series", "COLOURS", "AXIS_COLOURS", "LIVE_POINTS"]

#: Points per series of the rolling 6 s charts (one per 25 ms): each update resends them all, five
#: times a second, and the page applies them even while their tab is hidden.
LIVE_POINTS = 240

#: The page's one palette (every chart takes its colours from here): roll / x red, pitch / y green,
#: yaw / z blue, a fourth series (motor 3) purple. Before, the auto-tune chart drew roll blue.
COLOURS = ("#d62728", "#2ca02c", "#1f77b4", "#9467bd")
AXIS_COLOURS = dict(zip(("roll", "pitch", "yaw"), COLOURS))
_RGB = COLOURS
_AXES = ("roll", "pitch", "yaw")


def decimate(n: int, limit: int = 400) -> slice:
    """Every k-th of n samples, at most `limit`, counted back from the newest so that it is kept
    (a rolling chart's x = 0, a preview's final value)."""
    k = max(1, -(-n // limit))
    return slice((n - 1) % k if n else 0, None, k)


def _nice(v: float, up: bool) -> float:
    if v == 0.0:
        return 0.0
    e = 10.0 ** (math.floor(math.log10(abs(v))) - 1)
    return (math.ceil if up else math.floor)(v / e) * e


def fit_range(
    current: tuple[float, float] | None, columns: Sequence[npt.ArrayLike], min_span: float
) -> tuple[float, float] | None:
    """A new (lo, hi) for the data, or None to keep `current`.

    Kept while the data fits inside and fills at least a quarter of it (no flicker on noise);
    otherwise the data's extent plus 10 %, at least `min_span` wide, rounded outward.
    """
    vals = [np.asarray(c, dtype=float) for c in columns]
    vals = [v[np.isfinite(v)] for v in vals]
    vals = [v for v in vals if v.size]
    if not vals:
        return None
    lo = min(float(v.min()) for v in vals)
    hi = max(float(v.max()) for v in vals)
    span = max(hi - lo, min_span)
    if current is not None:
        clo, chi = current
        if clo <= lo and hi <= chi and (chi - clo) <= 4.0 * span:
            return None
    mid = 0.5 * (lo + hi)
    half = 0.55 * span
    return _nice(mid - half, up=False), _nice(mid + half, up=True)


def series(label: str, colour: str, *, dash: tuple[float, ...] | None = None, width: float = 1.5) -> Series:
    """One uPlot series as every chart of the page draws it (no point markers). Give every series
    a label: uPlot names an unlabelled one "Value" in the legend."""
    s: Series = {"label": label, "stroke": colour, "width": width, "points": {"show": False}}
    if dash:
        s["dash"] = dash
    return s


_s = series


class TimePlots:
    """Four charts in the current GUI container of `gui` (client.gui).

    ``window``: the x range in s; with ``relative`` x is "seconds before the newest sample"
    (rolling views), so the range is (-window, 0); otherwise (0, window). ``points``: at most this
    many points per series are sent (every k-th sample). With ``split`` only the
    attitude chart is built here and `add_secondary` places the other three.
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        title: str,
        *,
        window: float,
        overlay: bool = False,
        band: bool = False,
        relative: bool = False,
        split: bool = False,
        height: int = 170,
        points: int = 400,
    ) -> None:
        self._overlay = overlay
        self._band = band
        self._points = int(points)
        self._relative = relative
        self._x = (-float(window), 0.0) if relative else (0.0, float(window))
        self._y: dict[str, tuple[float, float] | None] = {}
        att = [_s("t (s)", "#000")] + [_s(a, c) for a, c in zip(_AXES, _RGB)]
        att += [_s(f"{a} ref", c, dash=(6, 4), width=1.0) for a, c in zip(_AXES, _RGB)]
        if overlay:
            att += [_s(f"{a} model", c, dash=(2, 3), width=1.0) for a, c in zip(_AXES, _RGB)]
        bands = None
        if band:
            # Min and max of the plant set for roll, pitch, yaw, drawn as filled bands between pairs.
            for a, c in zip(_AXES, _RGB):
                att += [_s(f"{a} min", c + "55", width=0.5), _s(f"{a} max", c + "55", width=0.5)]
            first = 7 + (3 if overlay else 0)
            bands = tuple(
                {"series": (first + 2 * j + 1, first + 2 * j), "fill": _RGB[j] + "22"} for j in range(3)
            )

        self._title, self._height = title, height
        self._gui = gui
        # With a band the legend would list 16 series: the title says what the colours mean instead.
        unit = (
            "attitude (deg): roll red, pitch green, yaw blue; band: plant spread"
            if band
            else "attitude (deg)"
        )
        self.attitude = self._chart(
            gui, "attitude", att, unit, bands=bands, legend={"show": False} if band else None
        )
        self.rates: viser.GuiUplotHandle | None = None
        self.motors: viser.GuiUplotHandle | None = None
        self.inputs: viser.GuiUplotHandle | None = None
        if not split:
            self.add_secondary(gui)

    # Any: add_uplot's own options (bands, legend), passed through.
    def _chart(
        self, gui: viser.GuiApi, name: str, series: list[Series], unit: str, **kw: Any
    ) -> viser.GuiUplotHandle:
        self._y[name] = None
        t = np.array(self._x)
        z = np.zeros(2)
        return gui.add_uplot(
            tuple([t] + [z] * (len(series) - 1)),
            tuple(series),
            title=f"{self._title}: {unit}",
            height=self._height,
            aspect=2.0,
            scales=self._scales(None),
            **kw,
        )

    def add_secondary(self, gui: viser.GuiApi) -> None:
        """Rates, motor speeds and inputs, in `gui`'s current container (e.g. a folder further down)."""
        self.rates = self._chart(
            gui,
            "rates",
            [_s("t (s)", "#000")] + [_s(n, c) for n, c in zip(("wx", "wy", "wz"), _RGB)],
            "body rates (rad/s)",
        )
        self.motors = self._chart(
            gui,
            "motors",
            [_s("t (s)", "#000")] + [_s(f"m{i}", c) for i, c in enumerate(_RGB)],
            "motor speeds (rps)",
        )
        useries = [_s("t (s)", "#000")] + [_s(n, c) for n, c in zip(("ux", "uy", "uz"), _RGB)]
        # Both limits of each input, each with its name: unlabelled, the legend read "Value Value Value".
        useries += [_s(f"+{n} max", c, dash=(3, 3), width=0.8) for n, c in zip(("ux", "uy", "uz"), _RGB)]
        useries += [_s(f"-{n} max", c, dash=(3, 3), width=0.8) for n, c in zip(("ux", "uy", "uz"), _RGB)]
        self.inputs = self._chart(gui, "inputs", useries, "inputs (-)")

    def _scales(self, y: tuple[float, float] | None) -> dict:
        scales = {"x": {"time": False, "range": self._x}}
        if y is not None:
            scales["y"] = {"range": y}
        return scales

    def _set(
        self, name: str, handle: viser.GuiUplotHandle, cols: Sequence[npt.ArrayLike], min_span: float
    ) -> None:
        handle.data = tuple(np.ascontiguousarray(c, dtype=float) for c in cols)
        new = fit_range(self._y[name], cols[1:], min_span)
        if new is not None:
            self._y[name] = new
            handle.scales = self._scales(new)

    def update(
        self,
        t: np.ndarray,
        angles_deg: npt.ArrayLike,
        ref_deg: npt.ArrayLike,
        omega: npt.ArrayLike,
        motor_rps: npt.ArrayLike,
        u: npt.ArrayLike,
        u_max: npt.ArrayLike,
        *,
        model_deg: npt.ArrayLike | None = None,
        band: tuple[npt.ArrayLike, npt.ArrayLike] | None = None,
        part: Literal["all", "attitude", "secondary"] = "all",
    ) -> None:
        """Arrays (n,), (n,3), (n,3) or (3,), (n,3), (n,4), (n,3), (3,); optional model (n,3), band (min, max).

        ``part`` updates only the attitude chart or only the other three (the page sends the
        attitude chart of a slider edit ahead of the rest, see TuningPanel.show_design).
        """
        n = len(t)
        sl = decimate(n, self._points)
        t = np.asarray(t, dtype=float)[sl]
        if self._relative and len(t):
            t = t - t[-1]
        if part != "secondary":
            self._attitude(t, sl, n, angles_deg, ref_deg, model_deg, band)
        if self.rates is None or part == "attitude":
            return
        assert self.motors is not None and self.inputs is not None, "add_secondary adds the three"
        w = np.asarray(omega)[sl]
        self._set("rates", self.rates, [t] + [w[:, j] for j in range(3)], 0.05)
        mo = np.asarray(motor_rps)[sl]
        self._set("motors", self.motors, [t] + [mo[:, j] for j in range(4)], 1.0)
        uu = np.asarray(u)[sl]
        lim = np.asarray(u_max, dtype=float)
        ones = np.ones_like(t)
        self._set(
            "inputs",
            self.inputs,
            [t]
            + [uu[:, j] for j in range(3)]
            + [lim[j] * ones for j in range(3)]
            + [-lim[j] * ones for j in range(3)],
            0.05,
        )

    def _attitude(
        self,
        t: np.ndarray,
        sl: slice,
        n: int,
        angles_deg: npt.ArrayLike,
        ref_deg: npt.ArrayLike,
        model_deg: npt.ArrayLike | None,
        band: tuple[npt.ArrayLike, npt.ArrayLike] | None,
    ) -> None:
        a = np.asarray(angles_deg)[sl]
        r = np.broadcast_to(np.asarray(ref_deg, dtype=float), (n, 3))[sl]
        cols = [t] + [a[:, j] for j in range(3)] + [r[:, j] for j in range(3)]
        if self._overlay:
            m = np.asarray(model_deg)[sl] if model_deg is not None else np.full_like(a, np.nan)
            cols += [m[:, j] for j in range(3)]
        if self._band:
            lo, hi = (np.asarray(band[0])[sl], np.asarray(band[1])[sl]) if band is not None else (a, a)
            for j in range(3):
                cols += [lo[:, j], hi[:, j]]
        self._set("attitude", self.attitude, cols, 1.0)
