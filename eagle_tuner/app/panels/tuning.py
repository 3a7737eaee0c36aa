"""The tuning panel of one tab: a control per field, the design readout and the preview plots.

Log-scale fields are sliders on log10 of the value (with the slider's own typed entry); physical
parameters are typed number fields with their units. The panel only builds handles and renders;
`Tab` decides what a change means.
"""

from __future__ import annotations

import math

from ..fields import FIELDS, Field
from ..plots import TimePlots
from ..preview import DURATION
from ..render import gains_html, margins_markdown, metrics_markdown, poles_svg, summary_markdown

__all__ = ["TuningPanel", "to_widget", "from_widget"]

_TITLES = {
    "weights": "LQR weights",
    "observer": "Observer variances",
    "airframe": "Airframe",
    "motor": "Motor",
    "propeller": "Propeller",
    "sampling": "Sampling and input limits",
}


def to_widget(f: Field, value: float) -> float:
    """What the control shows for a value: log10 (clamped to the slider) or the value itself."""
    if f.scale == "log":
        return float(min(f.hi, max(f.lo, round(math.log10(value), 4)))) if value > 0 else f.lo
    return float(value)


def from_widget(f: Field, shown) -> float:
    return float(10.0 ** float(shown)) if f.scale == "log" else float(shown)


class TuningPanel:
    def __init__(
        self, gui, values: dict[str, float], *, on_field, on_link, on_reset, on_form=None, form="predictor"
    ):
        # Layout: what a slider changes (attitude preview, summary) sits above the sliders; the
        # gains, poles and remaining charts follow. K, L and poles are open by default.
        self.gui = gui
        self.warming = gui.add_markdown("⏳ **warming up** the simulator and the link (numba JIT)…")
        # 180 points per series (every 2nd sample, 8 ms apart) draw a 1.5 s step smoothly at this
        # width; every point is resent and redrawn on each slider event.
        self.preview = TimePlots(
            gui, "Preview step", window=DURATION, band=True, split=True, height=170, points=180
        )
        self.summary = gui.add_markdown("")
        self.status = gui.add_markdown("")
        self.handles: dict[str, object] = {}
        self.link = None
        for group in ("weights", "observer", "airframe", "motor", "propeller", "sampling"):
            with gui.add_folder(_TITLES[group], expand_by_default=group == "weights"):
                if group == "weights":
                    self.link = gui.add_checkbox(
                        "link roll/pitch", True, hint="move the roll and pitch weights together"
                    )
                    self.link.on_update(on_link)
                if group == "observer":
                    self.form = gui.add_dropdown(
                        "observer form",
                        ("predictor", "current"),
                        initial_value=form,
                        hint="docs/protocol.md: predictor xhat[k+1|k] or current xhat[k|k]",
                    )
                    if on_form is not None:
                        self.form.on_update(on_form)
                for f in (f for f in FIELDS if f.group == group):
                    self.handles[f.key] = self._control(gui, f, values[f.key], on_field)
        self.reset = gui.add_button("Reset to loaded preset")
        self.reset.on_click(on_reset)
        with gui.add_folder("Design: K, L, poles, metrics"):
            self.metrics = gui.add_markdown("")
            self.poles = gui.add_html("")
            self.gains = gui.add_html("")
            # core.margins costs ~8 ms: on request, not on every slider event.
            self.margins_button = gui.add_button("Compute stability margins")
            self.margins = gui.add_markdown("")
        with gui.add_folder("Preview: rates, motors, inputs", expand_by_default=False):
            self.preview.add_secondary(gui)

    def input_ids(self) -> list[str]:
        """viser's element ids of the controls whose edits are answered with a new design."""
        from .._viser_private import element_id

        return [element_id(h) for h in self.handles.values()]

    def answer_ids(self) -> list[str]:
        """Elements every answer to such an edit updates: K and L, the summary, or the refusal."""
        from .._viser_private import element_id

        return [element_id(h) for h in (self.gains, self.summary, self.status)]

    @staticmethod
    def _control(gui, f: Field, value: float, on_field):
        hint = f"{f.key}; current value {value:.6g}"
        if f.scale == "log":
            h = gui.add_slider(
                f.label, min=f.lo, max=f.hi, step=f.step, initial_value=to_widget(f, value), hint=hint
            )
        else:
            h = gui.add_number(f.label, initial_value=float(value), step=f.step, hint=hint)
        h.on_update(lambda event, key=f.key: on_field(event, key))
        return h

    def show_values(self, values: dict[str, float], keys) -> None:
        """Put values into the controls (programmatic: callbacks see client None and ignore it)."""
        by_key = {f.key: f for f in FIELDS}
        for k in keys:
            h = self.handles[k]
            f = by_key[k]
            h.value = to_widget(f, values[k])
            h.hint = f"{k}; current value {values[k]:.6g}"

    def show_hint(self, values: dict[str, float], key: str) -> None:
        self.handles[key].hint = f"{key}; current value {values[key]:.6g}"

    def show_margins(self, design) -> None:
        from ...core.margins import margins

        self.margins.content = margins_markdown(margins(design))

    def show_design(self, design, preview) -> None:
        """What a slider edit is for, sent first: the summary, K and L, and the attitude preview.

        `Tab.render` flushes these to the browser at once and `show_details` (metrics, pole chart,
        the three secondary charts: as much again to apply in the page) tab.DETAILS_DELAY_S later.
        """
        self.margins.content = ""  # belonged to the previous design
        self.summary.content = summary_markdown(design, preview)
        self.gains.content = gains_html(design)
        self._preview(preview, "attitude")

    def show_details(self, design, preview) -> None:
        self.metrics.content = metrics_markdown(preview)
        self.poles.content = _POLES_CAPTION + poles_svg(design.poles, design.observer_poles)
        self._preview(preview, "secondary")

    def _preview(self, preview, part) -> None:
        self.preview.update(
            preview.t,
            preview.angles_deg,
            preview.ref_deg,
            preview.omega,
            preview.motor_rps,
            preview.u,
            preview.u_max,
            band=preview.band,
            part=part,
        )


_POLES_CAPTION = (
    '<div style="font-size: 0.8em; margin: 0.2em 0">closed-loop poles (blue), observer (orange), '
    "near z = 1; hover a pole for its value</div>"
)
