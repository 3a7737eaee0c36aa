"""The Review tab's "Compare flights · step response" section (built by panels/review.py).

- Compare: "Add this flight" puts the flight the Review panel shows (of the recording open now;
  open another recording and add its flights too) on a list of at most review.compare.MAX_FLIGHTS;
  the section overlays them on one time base ("align at": arm, takeoff, or an event of the
  reference such as roll>5) for the chosen axis (attitude solid, reference dashed, one colour per
  flight) and shows one table with each flight's gains and metrics (review.compare.table).
- Step response: the flight the panel shows, its attitude step response per axis estimated from
  the flight itself with its 95 % band, beside the step this tab's design predicts in the
  vehicle's loop (review.step); an axis the flight cannot support says why.

The work (review.compare, review.step: the bootstrap takes 0.3-1.5 s a flight) runs on the
section's own job thread, never on viser's pool; a bad alignment or a flight without the event is
one line on the page, and what was shown stays.
"""

from __future__ import annotations

import threading
from contextlib import AbstractContextManager
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ._job import BackgroundJob
from .panels.context import returns_none

if TYPE_CHECKING:
    import viser
    from viser.uplot import Series

    from ..core.design import Design
    from ..core.params import Parameters
    from ..review.compare import Entry, Overlay
    from ..review.flight import FlightLog
    from ..review.step import FlightStep
    from .panels.context import PanelContext
    from .review_data import Track


class ComparePanel(Protocol):
    """What the section uses of the Review panel (panels/review.py's ReviewPanel, which builds it:
    a Protocol, not an import of that module)."""

    @property
    def gui(self) -> viser.GuiApi: ...
    @property
    def ctx(self) -> PanelContext: ...
    @property
    def _lock(self) -> AbstractContextManager[Any]: ...
    @property
    def track(self) -> Track | None: ...
    @property
    def flight(self) -> int | None: ...


__all__ = ["CompareSection", "COLOURS", "overlay_columns", "step_columns", "table_markdown", "step_markdown"]

COLOURS = ("#d62728", "#2ca02c", "#1f77b4", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")
_AXIS_RGB = ("#d62728", "#2ca02c", "#1f77b4")
MAX_FLIGHTS = len(COLOURS)  #: review.compare.MAX_FLIGHTS (checked in tests/test_app_review_compare.py)
POINTS = 1200  #: at most this many points per overlay series (uPlot resends them all)
AXES = ("roll", "pitch", "yaw")


def _s(label: str, colour: str, *, dash: tuple[float, ...] | None = None, width: float = 1.5) -> Series:
    s: Series = {"label": label, "stroke": colour, "width": width, "points": {"show": False}}
    if dash:
        s["dash"] = dash
    return s


def overlay_columns(ov: Overlay, axis: str) -> tuple[np.ndarray, ...]:
    """(x, then per slot of MAX_FLIGHTS: attitude, reference) in deg on the common grid, thinned to
    at most POINTS; unused slots NaN (the chart's series are fixed when it is made)."""
    j = AXES.index(axis)
    stride = max(1, int(np.ceil(ov.t.size / POINTS)))
    x = ov.t[::stride]
    cols = [x]
    for i in range(MAX_FLIGHTS):
        if i < len(ov.labels):
            cols += [ov.angle[i, ::stride, j], ov.ref[i, ::stride, j]]
        else:
            cols += [np.full(x.size, np.nan)] * 2
    return tuple(np.ascontiguousarray(c, dtype=float) for c in cols)


def step_columns(fs: FlightStep) -> tuple[np.ndarray, ...]:
    """(x, then per axis: estimate, band low, band high, the design's prediction) on the
    prediction's grid (the estimate between its lags drawn as lines; NaN where refused)."""
    tp = next(iter(fs.predicted.values()))[0] if fs.predicted else np.linspace(0, 1.5, 200)
    cols = [np.asarray(tp, dtype=float)]
    for ax in AXES:
        s = fs.axes[ax]
        if s.t.size and not s.refused:
            inside = (tp >= s.t[0]) & (tp <= s.t[-1])
            for v in (s.step, s.lo, s.hi):
                c = np.full(tp.size, np.nan)
                c[inside] = np.interp(tp[inside], s.t, v)
                cols.append(c)
        else:
            cols += [np.full(tp.size, np.nan)] * 3
        pred = fs.predicted.get(ax)
        cols.append(np.interp(tp, *pred) if pred is not None else np.full(tp.size, np.nan))
    return tuple(np.ascontiguousarray(c, dtype=float) for c in cols)


def table_markdown(rows: list[dict], how: str) -> str:
    """The comparison table (review.compare.table's rows) as markdown, units in the headers."""
    lines = [
        f"**{len(rows)} flight(s), t = 0 at {how}**",
        "",
        "| flight | gains | t = 0 at (s) | duration (s) | bias roll / pitch / yaw (deg) | RMS of the rest (deg) "
        "| RMS error (deg) | trim n_hat x / y / z (% hover) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for i, r in enumerate(rows):
        trim = (
            "-" if r["trim_pct_of_hover"] is None else " / ".join(f"{x:+.1f}" for x in r["trim_pct_of_hover"])
        )
        bias = " / ".join(f"{r['bias_deg'][a]:+.2f}" for a in AXES)
        rest = " / ".join(f"{r['rms_rest_deg'][a]:.2f}" for a in AXES)
        rms = " / ".join(f"{r['rms_deg'][a]:.2f}" for a in AXES)
        swatch = f"<span style='color:{COLOURS[i % len(COLOURS)]}'>■</span>"
        lines.append(
            f"| {swatch} {r['label']} | {r['gains']} | {r['aligned_at_s']:.2f} | {r['duration_s']:.1f} "
            f"| {bias} | {rest} | {rms} | {trim} |"
        )
    return "\n".join(lines)


def _ci(ci: tuple[float, float] | None, fmt: str) -> str:
    return "" if ci is None else f" [{format(ci[0], fmt)}, {format(ci[1], fmt)}]"


def step_markdown(fs: FlightStep, label: str) -> str:
    """The step responses' metrics per axis with their 95 % intervals, the design's beside them,
    and "cannot, because" for an axis the flight does not support."""
    lag = next((s.dt for s in fs.axes.values() if s.dt > 0), float("nan"))
    lines = [
        f"**Step response of {label}** from the flight (airborne {fs.start_s:.1f}-{fs.end_s:.1f} s; lags "
        f"every {1000 * lag:.0f} ms, the records' spacing); dashed: this tab's design in the vehicle's loop",
        "",
        "| axis | rise 10-90 % (s) | overshoot (%) | steady gain | band (+- of the step) | the design predicts |",
        "|---|---|---|---|---|---|",
    ]
    for ax in AXES:
        s = fs.axes[ax]
        if s.refused:
            lines.append(f"| {ax} | cannot, because {s.refused.split(': ', 1)[-1]} | | | | |")
            continue
        m, ci = s.metrics, s.metrics_ci
        vs = fs.against.get(ax) or {}
        pm = vs.get("predicted_metrics") or {}
        rise = "-" if m.get("rise_s") is None else f"{m['rise_s']:.2f}{_ci(ci.get('rise_s'), '.2f')}"
        over = (
            "-"
            if m.get("overshoot_pct") is None
            else f"{m['overshoot_pct']:.0f}{_ci(ci.get('overshoot_pct'), '.0f')}"
        )
        pred = (
            f"rise {pm['rise_s']:.2f} s, overshoot {pm['overshoot_pct']:.0f} %, gain {pm['final']:.2f}; inside the "
            f"band at {100 * vs['share_inside_band']:.0f} % of lags"
            if pm.get("rise_s") is not None and pm.get("overshoot_pct") is not None
            else "-"
        )
        lines.append(
            f"| {ax} | {rise} | {over} | {m['final']:.2f}{_ci(ci.get('final'), '.2f')} | {s.half_width:.2f} | {pred} |"
        )
    return "\n".join(lines)


class CompareSection:
    """The section of the module doc, in the Review panel's gui (its current folder)."""

    def __init__(self, panel: ComparePanel) -> None:
        self.panel = panel
        gui = panel.gui
        self._lock = threading.RLock()
        self._job = BackgroundJob("review-compare", on_error=self._failed)
        self.entries: list[Any] = []  #: review.compare.Entry of the flights compared
        self.overlay: Overlay | None = None  #: the last review.compare.Overlay shown
        self.rows: list[dict] = []
        self.step: FlightStep | None = None  #: the last review.step.FlightStep shown
        with gui.add_folder("Compare flights · step response", expand_by_default=False):
            self.add_button = gui.add_button("Add this flight to the comparison")
            self.clear_button = gui.add_button("Clear the comparison")
            self.align = gui.add_text(
                "align at",
                "arm",
                hint="arm, takeoff, or the first airborne time the reference passes an angle from "
                "takeoff: roll>5, pitch<-3 (deg)",
            )
            self.axis = gui.add_dropdown("overlay axis", AXES, initial_value="roll")
            self.state = gui.add_markdown("no flight compared yet: pick one above and add it")
            self.table = gui.add_markdown("")
            series = [_s("s from the alignment", "#000")]
            for i, c in enumerate(COLOURS):
                series += [_s(f"flight {i + 1}", c), _s(f"flight {i + 1} ref", c, dash=(6, 4), width=1.0)]
            z = np.zeros(2)
            self.chart = gui.add_uplot(
                tuple([np.array([0.0, 1.0])] + [z] * (len(series) - 1)),
                tuple(series),
                title="attitude (deg) vs s from the alignment: solid attitude, dashed reference, colour = flight",
                height=180,
                aspect=2.0,
                scales={"x": {"time": False}},
                legend={"show": False},
                visible=False,
            )
            self.step_button = gui.add_button("Step response of this flight (estimated from it)")
            self.step_state = gui.add_markdown("")
            self.step_table = gui.add_markdown("")
            sseries = [_s("s after the step", "#000")]
            for ax, c in zip(AXES, _AXIS_RGB):
                sseries += [
                    _s(f"{ax} from the flight", c, width=2.0),
                    _s(f"{ax} band low", c, dash=(2, 3), width=0.8),
                    _s(f"{ax} band high", c, dash=(2, 3), width=0.8),
                    _s(f"{ax} design", c, dash=(8, 4), width=1.2),
                ]
            self.step_chart = gui.add_uplot(
                tuple([np.array([0.0, 1.5])] + [z] * (len(sseries) - 1)),
                tuple(sseries),
                title="step response (attitude / reference step): roll red, pitch green, yaw blue; thick from "
                "the flight, dotted its 95 % band, dashed the design",
                height=180,
                aspect=2.0,
                scales={"x": {"time": False}},
                legend={"show": False},
                visible=False,
            )
        self.add_button.on_click(returns_none(lambda _e: self.add_current()))
        self.clear_button.on_click(lambda _e: self.clear())
        self.align.on_update(self._on_align)
        self.axis.on_update(self._on_axis)
        self.step_button.on_click(returns_none(lambda _e: self.start_step()))

    def _on_align(self, event: viser.GuiEvent[viser.GuiTextHandle]) -> None:
        if event.client is not None:
            self.refresh()

    def _on_axis(self, event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
        if event.client is not None:
            self.redraw()
            self.panel.ctx.client.flush()

    # -- what the panel shows ---------------------------------------------------------------------
    def _current(self) -> tuple[str, FlightLog] | tuple[None, str]:
        """(label, FlightLog of the selected flight) or (None, reason)."""
        p = self.panel
        with p._lock:
            tr, flight = p.track, p.flight
            if tr is None:
                return None, "open a recording first"
            if flight is None:
                return None, "pick one flight in the list (not the whole recording)"
            log: Any = tr.source
            if log is None:
                return None, f"{tr.name}: no flight data behind it"
            a, b = tr.flights[flight]
            return f"{tr.name} · flight {flight + 1}", log.slice(a, b)

    def _busy(self) -> bool:
        if self._job.running:
            self.panel.ctx.notify("Busy", "still working on the previous comparison or step", "yellow")
            return True
        return False

    def add_current(self) -> bool:
        """Add the panel's flight (False with one line when there is none or the list is full)."""
        # lazy: review.compare loads the review package's what-if (sim); the first comparison pays it
        from ..review.compare import Entry

        got = self._current()
        if got[0] is None:
            self.state.content = f"**cannot add:** {got[1]}"
            return False
        label, fl = got
        with self._lock:
            if any(e.label == label for e in self.entries):
                self.state.content = f"**{label}** is compared already"
                return False
            if len(self.entries) >= MAX_FLIGHTS:
                self.state.content = (
                    f"**cannot add:** at most {MAX_FLIGHTS} flights (clear the comparison first)"
                )
                return False
            self.entries.append(Entry(label, fl))
        return self.refresh()

    def clear(self) -> None:
        with self._lock:
            self.entries = []
            self.overlay, self.rows = None, []
            self.state.content = "no flight compared yet: pick one above and add it"
            self.table.content = ""
            self.chart.visible = False

    def refresh(self) -> bool:
        """Recompute the overlay and the table on the job thread (after an add or a new alignment)."""
        with self._lock:
            if not self.entries:
                return False
            if self._busy():
                return False
            entries, how = list(self.entries), str(self.align.value).strip() or "arm"
            self.state.content = f"aligning {len(entries)} flight(s) at {how}…"
            self._job.start(self._compare, entries, how)
            return True

    def _compare(self, entries: list[Entry], how: str) -> None:
        from ..review.compare import overlay, table  # lazy: as in add_current
        from ..review.flight import FlightError  # lazy: as in add_current

        try:
            ov = overlay(entries, how)
            rows = table(entries, self.panel.ctx.design().params, how)
        except FlightError as e:  # a bad alignment, a flight without the event: said, the last one stays
            with self._lock:
                self.state.content = f"**cannot align at {how}:** {e}"
            self.panel.ctx.client.flush()
            return
        with self._lock:
            self.overlay, self.rows = ov, rows
            self.state.content = f"{len(entries)} flight(s) on one time base, t = 0 at **{how}**" + (
                "; add another flight to compare" if len(entries) == 1 else ""
            )
            self.table.content = table_markdown(rows, how)
            self.redraw()
        self.panel.ctx.client.flush()

    def redraw(self) -> None:
        with self._lock:
            ov = self.overlay
            if ov is None:
                return
            cols = overlay_columns(ov, str(self.axis.value))
            finite = np.concatenate([c[np.isfinite(c)] for c in cols[1:]] + [np.zeros(1)])
            lo, hi = float(finite.min()), float(finite.max())
            pad = max(0.5, 0.05 * (hi - lo))
            self.chart.scales = {
                "x": {"time": False, "range": (float(cols[0][0]), float(cols[0][-1]))},
                "y": {"range": (lo - pad, hi + pad)},
            }
            self.chart.data = cols
            self.chart.visible = True

    # -- step response ----------------------------------------------------------------------------
    def start_step(self) -> bool:
        got = self._current()
        if got[0] is None:
            self.step_state.content = f"**cannot estimate:** {got[1]}"
            return False
        label, fl = got
        with self._lock:
            if self._busy():
                return False
            preset, design, _ = self.panel.ctx.snapshot()
            self.step_state.content = f"estimating the step response of {label} (bootstrap: a few seconds)…"
            self._job.start(self._step, label, fl, preset.params, design)
            return True

    def _step(self, label: str, fl: FlightLog, params: Parameters, design: Design) -> None:
        # lazy: review.step loads the simulator for the prediction; paid by the first estimate
        from ..review.step import flight_step, with_prediction

        fs = with_prediction(flight_step(fl), params, design)
        with self._lock:
            self.step = fs
            self.step_state.content = ""
            self.step_table.content = step_markdown(fs, label)
            self.step_chart.data = step_columns(fs)
            self.step_chart.visible = True
        self.panel.ctx.client.flush()

    def _failed(self, e: Exception) -> None:
        """What a comparison or an estimate raised that nobody expected: one line on the page."""
        with self._lock:
            self.state.content = f"**comparison or step response failed:** {type(e).__name__}: {e}"
            self.step_state.content = ""

    def close(self) -> None:
        self._job.wait(10.0)
