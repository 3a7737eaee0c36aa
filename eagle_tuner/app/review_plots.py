"""The Review tab's synchronized charts: a window around the cursor of one recording.

Charts: attitude with reference (deg), body rates (rad/s), inputs (-), the observer's n_hat (rps)
and, where the recording has them, the motor commands (PWM duty). The what-if response (the
tab's design flown by the simulator on the recording's references) is dotted over attitude,
rates and inputs once computed.

Why a window and a fixed x range: uPlot resends every point on each update (field notes), so a
scrub sends only +-half the window (at most `points` per series, `review_data.chart_window`), with
x relative to the cursor: the x scale never changes while scrubbing, and the browser does not
rebuild the chart. The y ranges are fitted once per recording (and flight, and what-if) over the
whole shown span, so they do not jump while scrubbing either.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import plots
from .plots import fit_range
from .review_data import Track, chart_window, window_stride

if TYPE_CHECKING:
    import viser
    from viser.uplot import Series

__all__ = ["ReviewCharts", "POINTS"]

#: At most this many points per series in a window: each scrub resends them (field notes: ~1000).
POINTS = 400

_RGB = plots.COLOURS  # the page's one palette (app/plots.py)
_s = plots.series


_CURSOR = _s("cursor", "#444", width=1.0)


class ReviewCharts:
    """The charts in `gui`'s current container; `show(track, t_cursor)` redraws them around t_cursor."""

    def __init__(
        self, gui: viser.GuiApi, *, half_s: float = 5.0, height: int = 150, points: int = POINTS
    ) -> None:
        self.half_s = float(half_s)
        self.points = int(points)
        self._height = height
        x = [_s("t - cursor (s)", "#000")]
        axes = ("roll", "pitch", "yaw")
        self._spec = {
            "attitude": (
                "attitude (deg) vs s from the cursor: roll red, pitch green, yaw blue; dashed reference, dotted what-if",
                x
                + [_s(a, c) for a, c in zip(axes, _RGB)]
                + [_s(f"{a} ref", c, dash=(6, 4), width=1.0) for a, c in zip(axes, _RGB)]
                + [_s(f"{a} what-if", c, dash=(2, 3), width=1.2) for a, c in zip(axes, _RGB)],
                1.0,
            ),
            "rates": (
                "body rates (rad/s): wx red, wy green, wz blue; dotted what-if",
                x
                + [_s(n, c) for n, c in zip(("wx", "wy", "wz"), _RGB)]
                + [_s(f"{n} what-if", c, dash=(2, 3), width=1.2) for n, c in zip(("wx", "wy", "wz"), _RGB)],
                0.05,
            ),
            "inputs": (
                "inputs u (-): ux red, uy green, uz blue; dotted what-if",
                x
                + [_s(n, c) for n, c in zip(("ux", "uy", "uz"), _RGB)]
                + [_s(f"{n} what-if", c, dash=(2, 3), width=1.2) for n, c in zip(("ux", "uy", "uz"), _RGB)],
                0.02,
            ),
            "n_hat": (
                "observer n_hat (rps): n_x red, n_y green, n_z blue",
                x + [_s(n, c) for n, c in zip(("n_x", "n_y", "n_z"), _RGB)],
                1.0,
            ),
            "motors": (
                "motor commands (PWM duty, 0..1): m0 red, m1 green, m2 blue, m3 purple",
                x + [_s(f"m{i}", c) for i, c in enumerate(_RGB)],
                0.1,
            ),
        }
        self._y: dict[str, tuple[float, float]] = {}
        self.handles = {}
        for name, (title, series, _span) in self._spec.items():
            self.handles[name] = self._chart(gui, title, series + [_CURSOR])
        self.handles["motors"].visible = False
        self._track: Track | None = None
        self._whatif: dict[str, np.ndarray] | None = None
        self._stride = 1
        self._span: tuple[int, int] = (0, 0)

    @property
    def attitude(self) -> viser.GuiUplotHandle:
        return self.handles["attitude"]

    def _chart(self, gui: viser.GuiApi, title: str, series: list[Series]) -> viser.GuiUplotHandle:
        z = np.zeros(2)
        return gui.add_uplot(
            tuple([np.array([-self.half_s, self.half_s])] + [z] * (len(series) - 1)),
            tuple(series),
            title=title,
            height=self._height,
            aspect=2.0,
            scales={"x": {"time": False, "range": (-self.half_s, self.half_s)}},
            # The legend of 11-14 series would be taller than the chart: the title names the colours.
            legend={"show": False},
        )

    # -- what to show --------------------------------------------------------------------------
    def set_track(
        self, track: Track | None, span: tuple[int, int] | None = None, whatif: dict | None = None
    ) -> None:
        """A new recording (or flight `span` = [start, stop) of it, or what-if overlay): refit ranges.

        whatif: {"rpy_deg": (N, 3), "w": (N, 3), "u": (N, 3)} on the track's samples (NaN where not
        simulated), or None.
        """
        self._track, self._whatif = track, whatif
        if track is None:
            return
        a, b = span if span is not None else (0, len(track))
        self._span = (a, b)
        self._stride = window_stride(track.dt, self.half_s, self.points)
        self.handles["motors"].visible = track.motors is not None
        for name in self._spec:
            cols = [c[a:b] for c in self._columns(name)]
            if not cols:
                continue
            rng = fit_range(None, cols, self._spec[name][2])
            self._y[name] = rng if rng is not None else (-1.0, 1.0)
            self.handles[name].scales = {
                "x": {"time": False, "range": (-self.half_s, self.half_s)},
                "y": {"range": self._y[name]},
            }

    def set_half_window(self, half_s: float) -> None:
        self.half_s = float(half_s)
        track, whatif, span = self._track, self._whatif, self._span
        for h in self.handles.values():
            h.scales = {"x": {"time": False, "range": (-self.half_s, self.half_s)}}
        self.set_track(track, span, whatif)

    def _columns(self, name: str) -> list[np.ndarray]:
        tr, wi = self._track, self._whatif
        assert tr is not None
        n = len(tr)
        nan3 = np.full((n, 3), np.nan)
        if name == "attitude":
            m = wi["rpy_deg"] if wi else nan3
            return (
                [tr.rpy_deg[:, j] for j in range(3)]
                + [tr.ref_deg[:, j] for j in range(3)]
                + [m[:, j] for j in range(3)]
            )
        if name == "rates":
            m = wi["w"] if wi else nan3
            return [tr.w[:, j] for j in range(3)] + [m[:, j] for j in range(3)]
        if name == "inputs":
            m = wi["u"] if wi else nan3
            return [tr.u[:, j] for j in range(3)] + [m[:, j] for j in range(3)]
        if name == "n_hat":
            return [tr.n_hat[:, j] for j in range(3)]
        if tr.motors is None:
            return []
        return [tr.motors[:, j] for j in range(4)]

    def show(self, t_cursor: float) -> None:
        """Send every chart's window around t_cursor (s, on the recording's clock)."""
        tr = self._track
        if tr is None:
            return
        for name, handle in self.handles.items():
            series = self._columns(name)
            if not series:
                continue
            cols = chart_window(tr.t, series, t_cursor, self.half_s, self._stride, self._y[name])
            handle.data = tuple(np.ascontiguousarray(c, dtype=float) for c in cols)
