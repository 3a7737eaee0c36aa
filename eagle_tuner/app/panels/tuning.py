"""The tuning panel of one tab: a control per field, the design readout and the preview plots.

Every field is a typed value, the source of truth, with a slider under it for dragging:
`typed[key]` is a text field committed on Enter, Tab or clicking away (app/typed.py) that takes
``12``, ``1e2``, ``3.4e-2`` exactly as typed; `handles[key]` is the slider (log10 for weights and
variances, linear for the physical parameters, fs and u_max), whose own number box is hidden
because viser's drops the ``e`` of ``1e2`` and clamps silently to the slider's range. The weights
also have Bryson entries (`bryson[key]`, app/bryson.py) and one "responsiveness" master. The
panel only builds handles and renders; `Tab` decides what a change means.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any, Literal, TypeVar

if TYPE_CHECKING:
    import viser

    from ...core.design import Design
    from ...core.presets import Preset
    from ..preview import Preview

from ...core.margins import margins
from .._viser_private import element_id
from ..bryson import BRYSON
from ..fields import FIELDS, Field, format_value
from ..plots import TimePlots
from ..preview import DURATION
from ..render import gains_html, inline_html, margins_markdown, metrics_html, poles_svg, summary_html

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
    """Where the slider shows a value: at its log10 or at the value, clamped to the slider (the
    typed field above it shows the value itself)."""
    if f.scale == "log":
        return float(min(f.hi, max(f.lo, round(math.log10(value), 4)))) if value > 0 else f.lo
    return float(min(f.hi, max(f.lo, value)))


def from_widget(f: Field, shown: float | str) -> float:
    return float(10.0 ** float(shown)) if f.scale == "log" else float(shown)


_E = TypeVar("_E")  # a viser GuiEvent


def _with_key(on: Callable[[_E, str], None], key: str) -> Callable[[_E], None]:
    """``on(event, key)`` as a viser callback of the control of ``key``."""

    def handler(event: _E) -> None:
        on(event, key)

    return handler


class TuningPanel:
    def __init__(
        self,
        gui: viser.GuiApi,
        values: dict[str, float],
        *,
        on_field: Callable[[viser.GuiEvent[viser.GuiSliderHandle[float]], str], None],
        on_link: Callable[[viser.GuiEvent[viser.GuiCheckboxHandle]], None],
        on_reset: Callable[[viser.GuiEvent[viser.GuiButtonHandle]], None],
        on_form: Callable[[viser.GuiEvent[viser.GuiDropdownHandle[str]]], None] | None = None,
        form: str = "predictor",
        on_typed: Callable[[viser.GuiEvent[viser.GuiTextHandle], str], None] | None = None,
        on_bryson: Callable[[viser.GuiEvent[viser.GuiTextHandle], str], None] | None = None,
        on_master: Callable[[viser.GuiEvent[viser.GuiSliderHandle[float]]], None] | None = None,
    ) -> None:
        # Layout: what a slider changes (attitude preview, summary) sits above the sliders; the
        # gains, poles and remaining charts follow. K, L and poles are open by default.
        self.gui = gui
        self.warming = gui.add_markdown("⏳ **warming up** the simulator and the link (numba JIT)…")
        # 180 points per series (every 2nd sample, 8 ms apart) draw a 1.5 s step smoothly at this
        # width; every point is resent and redrawn on each slider event.
        self.preview = TimePlots(
            gui, "Preview step", window=DURATION, band=True, split=True, height=170, points=180
        )
        self.summary = gui.add_html("")  # HTML: set after every edit (render.py says why)
        self.status = gui.add_markdown("")
        self.draft = gui.add_markdown("")  # modified from which preset; kept across a reload
        self.handles: dict[str, Any] = {}  # viser slider handles by key
        self.typed: dict[str, Any] = {}  # viser text handles by key
        self.bryson: dict[str, Any] = {}  # viser text handles by key
        self.link = None
        for group in ("weights", "observer", "airframe", "motor", "propeller", "sampling"):
            with gui.add_folder(_TITLES[group], expand_by_default=group == "weights"):
                if group == "weights":
                    self.link = gui.add_checkbox(
                        "link roll/pitch", True, hint="move the roll and pitch weights together"
                    )
                    self.link.on_update(on_link)
                    self._weights_header(gui, values, on_bryson, on_master)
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
                    self.typed[f.key] = self._typed(gui, f, values[f.key], on_typed)
                    self.handles[f.key] = self._control(gui, f, values[f.key], on_field)
        self.reset = gui.add_button(
            "Reset to loaded preset", hint="back to the values in the loaded preset's file"
        )
        self.reset.on_click(on_reset)
        with gui.add_folder("Design: K, L, poles, metrics"):
            self.metrics = gui.add_html("")
            self.poles = gui.add_html("")
            self.gains = gui.add_html("")
            # core.margins costs ~8 ms: on request, not on every slider event.
            self.margins_button = gui.add_button("Compute stability margins")
            self.margins = gui.add_markdown("")
        with gui.add_folder("Preview: rates, motors, inputs", expand_by_default=False):
            self.preview.add_secondary(gui)

    def _weights_header(
        self,
        gui: viser.GuiApi,
        values: dict[str, float],
        on_bryson: Callable[[viser.GuiEvent[viser.GuiTextHandle], str], None] | None,
        on_master: Callable[[viser.GuiEvent[viser.GuiSliderHandle[float]]], None] | None,
    ) -> None:
        # Betaflight's master multiplier is the model: one control for a first tuning.
        self.master = gui.add_slider(
            "responsiveness",
            min=-1.0,
            max=1.0,
            step=0.01,
            initial_value=0.0,
            marks=((-1.0, "x0.1"), (0.0, "x1"), (1.0, "x10")),
            hint="scales every Q against R (log10 of the factor); K grows about as its square root",
        )
        if on_master is not None:
            self.master.on_update(on_master)
        self.master_text = gui.add_html("")
        with gui.add_folder("Bryson: largest acceptable error per state and input"):
            gui.add_markdown(
                "Q_ii = 1/x_max², R_jj = 1/u_max² (roll error: q1 ≈ roll/2; inputs as a fraction of u_max)."
            )
            for b in BRYSON:
                h = gui.add_text(b.label, "", hint=f"sets {b.key}")
                if on_bryson is not None:
                    h.on_update(_with_key(on_bryson, b.key))
                self.bryson[b.key] = h
            self.weights_text = gui.add_html("")

    @staticmethod
    def _typed(
        gui: viser.GuiApi,
        f: Field,
        value: float,
        on_typed: Callable[[viser.GuiEvent[viser.GuiTextHandle], str], None] | None,
    ) -> viser.GuiTextHandle:
        h = gui.add_text(f.name, format_value(value), hint=f"{f.key}; {f.expected()}; Enter applies")
        if on_typed is not None:
            h.on_update(_with_key(on_typed, f.key))
        return h

    def slider_ids(self) -> list[str]:
        """The sliders (their own number boxes are hidden on the page)."""
        return [element_id(self.handles[k]) for k in self.typed] + [element_id(self.master)]

    def text_ids(self) -> list[str]:
        """The typed fields committed on Enter/Tab/blur."""
        return [element_id(h) for h in (*self.typed.values(), *self.bryson.values())]

    def input_ids(self) -> list[str]:
        """viser's element ids of the controls whose edits are answered with a new design."""
        return [element_id(h) for h in self.handles.values()] + self.text_ids() + [element_id(self.master)]

    def show_weights(self, preset: Preset, responsiveness: float, skip: str | None = None) -> None:
        """Bryson entries, the resulting Q and R, and the master's factor, from the current preset."""
        u_max = preset.control.u_max
        for b in BRYSON:
            if b.key != skip:
                self.bryson[b.key].value = format_value(b.x_max(preset.get(b.key), u_max))
        Q, R = preset.control.weights.Q, preset.control.weights.R
        q = "Q = diag(" + ", ".join(format_value(v) for v in Q) + ")"
        r = "R = diag(" + ", ".join(format_value(v) for v in R) + ")"
        set_content(self.weights_text, _text_html(q, r))
        set_content(self.master_text, _text_html(f"responsiveness: Q x {responsiveness:.3g} against R"))

    def answer_ids(self) -> list[str]:
        """Elements every answer to such an edit updates: K and L, the summary, or the refusal."""
        return [element_id(h) for h in (self.gains, self.summary, self.status)]

    def detail_ids(self) -> list[str]:
        """Elements the details of every such answer update (sent once the answer is painted)."""
        return [element_id(h) for h in (self.metrics, self.poles)]

    @staticmethod
    def _control(
        gui: viser.GuiApi,
        f: Field,
        value: float,
        on_field: Callable[[viser.GuiEvent[viser.GuiSliderHandle[float]], str], None],
    ) -> viser.GuiSliderHandle[float]:
        hint = f"{f.key}; current value {value:.6g}"
        h = gui.add_slider(
            f.slider_label, min=f.lo, max=f.hi, step=f.step, initial_value=to_widget(f, value), hint=hint
        )
        h.on_update(_with_key(on_field, f.key))
        return h

    def show_values(
        self, values: dict[str, float], keys: Iterable[str], *, typed: bool = True, sliders: bool = True
    ) -> None:
        """Put values into the controls (programmatic: callbacks see client None and ignore it);
        with ``typed=False`` a typed field keeps what the user typed (it was applied as typed), with
        ``sliders=False`` the sliders are left for `show_sliders`."""
        if sliders:
            self.show_sliders(values, keys)
        if typed:
            for k in keys:
                self.typed[k].value = format_value(values[k])

    def show_sliders(self, values: dict[str, float], keys: Iterable[str]) -> None:
        """The sliders (and their hints, which name the value) of `keys` at `values`."""
        by_key = {f.key: f for f in FIELDS}
        for k in keys:
            h = self.handles[k]
            h.hint = f"{k}; current value {values[k]:.6g}"
            h.value = to_widget(by_key[k], values[k])

    def typed_value(self, values: dict[str, float], key: str) -> None:
        self.typed[key].value = format_value(values[key])

    def show_hint(self, values: dict[str, float], key: str) -> None:
        self.handles[key].hint = f"{key}; current value {values[key]:.6g}"

    def show_margins(self, design: Design) -> None:
        self.margins.content = margins_markdown(margins(design))

    def show_design(self, design: Design, preview: Preview) -> None:
        """What a slider edit is for, sent first: the summary, K and L, and the attitude preview.

        `Tab.render` flushes these to the browser at once and `show_details` (metrics, pole chart,
        the three secondary charts: as much again to apply in the page) tab.DETAILS_DELAY_S later.
        """
        self.margins.content = ""  # belonged to the previous design
        self.summary.content = summary_html(design, preview)
        self.gains.content = gains_html(design)
        self._preview(preview, "attitude")

    def show_details(self, design: Design, preview: Preview) -> None:
        self.metrics.content = metrics_html(preview)
        self.poles.content = _POLES_CAPTION + poles_svg(design.poles, design.observer_poles)
        self._preview(preview, "secondary")

    def _preview(self, preview: Preview, part: Literal["attitude", "secondary"]) -> None:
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


def _text_html(*lines: str) -> str:
    """Short lines as the page's markdown shows them (size and padding), in one paragraph."""
    body = "<br>".join(inline_html(x) for x in lines)
    return f'<p style="font-size: 0.875rem; margin: 0 0 0.45em 0; padding: 0 0.75em">{body}</p>'


def set_content(handle: viser.GuiMarkdownHandle | viser.GuiHtmlHandle, text: str) -> None:
    """Set a markdown's content only when it changes: viser resends a content on every assignment,
    and these lines are set after every edit, ahead of the answer the user waits for."""
    if handle.content != text:
        handle.content = text


_POLES_CAPTION = (
    '<div style="font-size: 0.8em; margin: 0.2em 0">closed-loop poles (blue), observer (orange), '
    "near z = 1; hover a pole for its value</div>"
)
