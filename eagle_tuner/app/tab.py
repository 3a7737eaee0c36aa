"""One browser tab: its tuning session, panels, scene and live simulation, and their wiring.

Threading: viser runs this tab's callbacks concurrently on a pool. Every change goes through
`self._lock` (session update and rendering together), so two slider events can never render out
of order or half-apply. Values set from Python fire the callbacks synchronously with
``event.client is None``; those are ignored, which is what keeps a preset load or a refused value
from feeding back into the session. The details of a design (metrics, pole chart, secondary
charts) follow its K once the page has painted K (it acknowledges the answer's number,
web_assets/frame_cap.js), or after a timer (DETAILS_DELAY_S for a page that never acknowledged,
DETAILS_FALLBACK_S for one that did), under the same lock, only if no newer design was rendered
meanwhile.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import TYPE_CHECKING, Any, Protocol

from ..core.design import DesignError
from ..core.params import ParameterError
from ..core.presets import Preset
from . import drafts, frame_cap, typed
from ._viser_private import element_id, handshake_session
from .bryson import BRYSON_BY_KEY
from .fields import BY_KEY, format_value
from .options import AppOptions
from .pacing import Pacer
from .panels.context import Panel, PanelContext, TabValues
from .panels.tuning import TuningPanel, from_widget, set_content
from .session import FieldRefusal, TuningSession, Update

if TYPE_CHECKING:  # the live simulation is imported once the simulator is warm
    import numpy as np
    import viser
    from viser import ClientHandle

    from ..core.design import Design
    from ..core.presets import PresetStore
    from .linkhub import LinkHub
    from .live import LiveSim
    from .preview import Preview

__all__ = ["Tab", "TabHost", "SCENE_HOLD_S", "DETAILS_DELAY_S", "DETAILS_FALLBACK_S"]

#: After a user's edit in the Tune tab the render loop sends no scene poses (nor live charts) for
#: this long: every pose asks the page for frames, and in a browser without a GPU each costs
#: 20-40 ms of the page's main thread, which the answer would wait behind. The page meanwhile holds
#: its frames until the answer is painted (web_assets/frame_cap.js), which is why sending none
#: loses nothing. A typing user sees the scene pause briefly (benchmarks/bench_app.py).
SCENE_HOLD_S = 0.3

#: The metrics table, the pole chart and the secondary preview charts follow an edit's K and
#: attitude preview, and only for the newest edit: sent together, a browser without a GPU applies
#: all of it before showing K (bench_app.py); during a slider drag only what the drag is for is
#: redrawn, and the details settle when it pauses. They follow by this long for a page whose script
#: does not acknowledge painted answers (a Python client; DETAILS_FALLBACK_S below otherwise).
DETAILS_DELAY_S = 0.06
#: A page that acknowledges painted answers gets the details on that acknowledgement, at once: it
#: can take them then, and a slider drag's next edit has arrived before it (none are sent for a
#: superseded design). This timer only covers an acknowledgement that does not come (a hidden tab).
DETAILS_FALLBACK_S = 0.25


class TabHost(Protocol):
    """What a tab uses of the app (server.Shared; a Protocol because the server imports this module)."""

    options: AppOptions
    store: PresetStore
    link: LinkHub | None
    sim: ModuleType | None
    warm_note: str
    warm_error: str | None
    ready: threading.Event

    def previewer(self) -> Callable[..., Any]: ...
    def extra_panels(self) -> Sequence[tuple[str, Callable[[PanelContext], Panel]]]: ...
    def each_tab(self) -> Sequence[Tab]: ...


class Tab:
    def __init__(self, client: ClientHandle, shared: TabHost, preset: Preset):
        self.client = client
        self.shared = shared
        self._lock = threading.RLock()
        self.session = TuningSession(preset, previewer=shared.previewer())
        self.closed = False
        self.scene_hold_until = 0.0  # perf_counter time before which the render loop sends nothing
        self._details_gen = 0  # the newest render's number: older pending details are dropped
        self._details_timer: threading.Timer | None = None
        self._details_pending: tuple | None = None  # (generation, design, preview) not yet sent
        self._sliders_pending: set[str] = set()  # fields whose sliders follow with the next details
        self.answers_painted = 0  #: answers the page acknowledged as painted (for tests and benchmarks)
        self.browser_id: str | None = None  #: this tab's draft id (drafts.py), once the page asked for it
        #: the browser session its draft is bound to (drafts.session_key of the session cookie its
        #: websocket carried); None: no cookie, no draft
        self.session_key = drafts.session_key(handshake_session(client))
        self._identified = False  # the page sent its identity (once per page load)
        self.author = ""  #: who this browser last saved as; the author of its modified designs
        #: after what the tab's tuning came back from a draft ("the reload", "the app restarted"); "" if not
        self.restored = ""
        gui = client.gui
        gui.configure_theme(control_width="large", dark_mode=False)
        # Docked beside the 3D view rather than floating over it: the view then has about 30 % fewer
        # pixels to render, which is what a frame costs in a browser without a GPU (bench_app.py).
        gui.main_panel.dock_right()
        #: streamed updates to this page paced by its own rendering (app/pacing.py)
        self.pacer = Pacer(client)
        self.tabs = gui.add_tab_group()
        self.live: LiveSim | None = None
        self.scene = None
        self.panels: dict[str, Panel] = {}
        with self.tabs.add_tab("Tune"):
            self.tuning = TuningPanel(
                gui,
                self.session.values(),
                on_field=self._on_field,
                on_link=self._on_link,
                on_reset=self._on_reset,
                on_form=self._on_form,
                form=self.session.current.observer.form,
                on_typed=self._on_typed,
                on_bryson=self._on_bryson,
                on_master=self._on_master,
            )
        self.tuning.margins_button.on_click(self._on_margins)
        if self.shared.warm_note and not self.shared.ready.is_set():
            self.tuning.warming.content = self.shared.warm_note
        typed.install(
            client, self.tuning.text_ids(), self.tuning.slider_ids(), keep_in_view=("Preview step",)
        )
        self.values = TabValues()  #: what one panel publishes for the others (panels/context.py)
        self.context = self._context()
        for name, builder in shared.extra_panels():
            with self.tabs.add_tab(name):
                # A panel gets the context, never this tab (panels/context.py).
                self.panels[name] = builder(self.context)
        inputs, marks = list(self.tuning.input_ids()), list(self.tuning.answer_ids())
        for panel in self.panels.values():  # other panels whose edits are answered at once (Review)
            more_inputs, more_marks = panel.answer_ids()
            inputs += more_inputs
            marks += more_marks
        frame_cap.answer_inputs(client, inputs, marks, self.tuning.detail_ids())
        # The answers' numbers: the page acknowledges each once painted, and gets the details then.
        self._answer = gui.add_text("answer", "0", visible=False)
        self._answer.on_update(self._on_answer_painted)
        frame_cap.answer_ack(client, element_id(self._answer))
        self.render(Update(True, self.session.values(), (), self.session.design, self.session.preview))
        self._identity = gui.add_text("browser tab", "", visible=False)
        self._identity.on_update(self._on_identity)
        drafts.install_identity(client, element_id(self._identity))
        self.pacer.install()  # after the Fly panel sent frame_cap.js (messages to a tab arrive in order)

    def _context(self) -> PanelContext:
        client, shared = self.client, self.shared
        return PanelContext(
            gui=client.gui,
            scene=client.scene,
            client=client,
            client_id=client.client_id,
            options=shared.options,
            store=shared.store,
            snapshot=self.session.snapshot,
            loaded=lambda: self.session.loaded,
            modified=self.session.modified,
            comparison=self.session.comparison,
            saved_as=self.saved_as,
            load=self.load,
            apply_preset=self.apply_preset,
            provenance=self.provenance,
            hub=lambda: shared.link,
            live=lambda: self.live,
            scene_held=self.scene_held,
            scene_source=self.scene_source,
            atomic=client.atomic,
            download=client.send_file_download,
            presets_changed=self._presets_changed,
            add_notification=client.add_notification,
            pacer=self.pacer,
            values=self.values,
        )

    def _presets_changed(self) -> None:
        """Presets on disk are shared: every tab's panels hear that they changed."""
        for tab in self.shared.each_tab():
            tab.on_presets_changed()

    def on_presets_changed(self) -> None:
        for panel in self.panels.values():
            panel.on_presets_changed()

    # -- callbacks (pool threads) ------------------------------------------------------------

    def hold_scene(self, seconds: float = SCENE_HOLD_S) -> None:
        """Keep the scene's pose updates off the websocket for `seconds` from now (see SCENE_HOLD_S)."""
        self.scene_hold_until = max(self.scene_hold_until, time.perf_counter() + seconds)

    def scene_held(self) -> bool:
        return time.perf_counter() < self.scene_hold_until

    def _on_field(self, event: viser.GuiEvent[viser.GuiSliderHandle[float]], key: str) -> None:
        if event.client is None or self.closed:
            return  # programmatic set: not a user edit
        self.hold_scene()  # from the moment the edit arrives: no pose update queued ahead of the answer
        f = BY_KEY[key]
        with self._lock:
            # Read under the lock: viser sets the handle's value in arrival order, then runs the
            # callbacks on a pool in any order, so the callback that applies last reads the newest
            # value and a fast burst always ends on what the user left the control at.
            shown = event.target.value
            try:
                value = from_widget(f, shown)
            except (TypeError, ValueError, OverflowError):
                value = shown
            self.apply(key, value, via="slider")
        self.hold_scene()  # and for a while after the answer was queued

    def _on_typed(self, event: viser.GuiEvent[viser.GuiTextHandle], key: str) -> None:
        """A committed typed value (app/typed.py): applied exactly as typed or refused aloud."""
        if event.client is None or self.closed:
            return
        self.hold_scene()
        with self._lock:
            self.apply(key, str(event.target.value), via="typed")
        self.hold_scene()

    def _on_bryson(self, event: viser.GuiEvent[viser.GuiTextHandle], key: str) -> None:
        """A committed Bryson entry: the weight it means, or refused naming the entry and range."""
        if event.client is None or self.closed:
            return
        self.hold_scene()
        with self._lock:
            text = str(event.target.value)
            try:
                weight = BRYSON_BY_KEY[key].parse(text, self.session.current.control.u_max)
            except ParameterError as e:
                s = self.session
                err = FieldRefusal(e.field, text, e.expected, key)
                self.render(Update(False, s.values(), (), s.design, s.preview, err), edited=key, via="bryson")
            else:
                self.render(self.session.set(key, weight), edited=key, via="bryson")
        self.hold_scene()

    def _on_master(self, event: viser.GuiEvent[viser.GuiSliderHandle[float]]) -> None:
        if event.client is None or self.closed:
            return
        self.hold_scene()
        with self._lock:
            factor = 10.0 ** float(event.target.value)
            self.render(self.session.set_responsiveness(factor), edited="responsiveness", via="slider")
        self.hold_scene()

    def _on_answer_painted(self, event: viser.GuiEvent[viser.GuiTextHandle]) -> None:
        """The page painted answer N ("painted:N"): its details now, if it is still the newest."""
        if event.client is None or self.closed:
            return  # our own number going out
        text = str(event.target.value)
        try:
            if not text.startswith("painted:"):
                raise ValueError(text)
            n = int(text[8:])
        except (TypeError, ValueError):
            return  # not an acknowledgement: a hand-made message changes nothing
        with self._lock:
            self.answers_painted += 1
            pending = self._details_pending
            if pending is None or pending[0] != n:
                return  # sent already (the timer was first), or a newer edit is on its way
            if self._details_timer is not None:
                self._details_timer.cancel()
            self._show_details(*pending)

    def _on_identity(self, event: viser.GuiEvent[viser.GuiTextHandle]) -> None:
        """The page's draft id (and remembered author, group): restore the draft kept before a
        reload if that id is this browser session's; otherwise the server issues the tab one."""
        if event.client is None or self.closed:
            return
        tab_id, author, group = drafts.parse_identity(event.target.value)
        with self._lock:
            if self._identified or self.closed:
                return  # once per page load (set at the end, under the lock: then it is done)
            self.author = author
            session = self.session_key
            if session is not None:
                store = drafts.store_for(self.shared)
                draft = store.get(tab_id, session)
                if draft is not None and tab_id is not None:
                    self.browser_id = tab_id
                    try:
                        update = self.session.restore(draft.loaded, draft.current, draft.responsiveness)
                    except (ParameterError, DesignError):
                        update = None  # e.g. a draft that no longer designs: the preset as loaded
                    if update is not None:
                        self.render(update, restored="the app restarted" if draft.from_file else "the reload")
                else:  # none sent, or not this session's (unknown, evicted, another browser's)
                    s = self.session
                    self.browser_id = store.issue(
                        session, drafts.Draft(s.loaded, s.current, s.responsiveness)
                    )
                    drafts.assign_id(self.client, self.browser_id)
                    self._show_provenance()
                store.hold(self.browser_id)
            self._keep_draft()
            for panel in self.panels.values():
                panel.on_identity(author, group)
            self._identified = True

    def _keep_draft(self) -> None:
        if self.browser_id is not None and self.session_key is not None:
            s = self.session
            drafts.store_for(self.shared).put(
                self.browser_id, self.session_key, drafts.Draft(s.loaded, s.current, s.responsiveness)
            )

    def provenance(self) -> tuple[str, str]:
        """(preset, author) to announce with this tab's design: a modified design is the user's
        ("eagle-2018 (modified)", by the author this tab saved as, else "tab-<id>")."""
        s = self.session
        meta = s.loaded.meta
        mine = self.author or f"tab-{self.client.client_id}"
        if s.modified():
            return f"{meta.name} (modified)", mine
        return meta.name, meta.author or mine

    def _on_link(self, event: viser.GuiEvent[viser.GuiCheckboxHandle]) -> None:
        if event.client is None:
            return
        with self._lock:
            self.session.link_roll_pitch = bool(event.target.value)

    def _on_form(self, event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
        if event.client is None:
            return
        self.hold_scene()
        with self._lock:
            self.render(self.session.set_observer_form(event.target.value), edited="observer.form")
        self.hold_scene()

    def _on_margins(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        with self._lock:
            self.tuning.show_margins(self.session.design)

    def _on_reset(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        """Ask before a reset that would lose changes (the fields and their values, and the form);
        with nothing changed there is nothing to lose, and it is said."""
        s = self.session
        loaded, diff, current, _ = s.comparison()
        ref = f"{loaded.meta.group}/{loaded.meta.name}"
        form = current.observer.form != loaded.observer.form
        if not diff and not form:
            self.client.add_notification(
                "Nothing to reset",
                f"the design is preset {ref} as in its file",
                color="blue",
                auto_close_seconds=4.0,
            )
            return
        gui = self.client.gui
        rows = "".join(f"| {k} | {format_value(a)} | {format_value(b)} |\n" for k, a, b in diff)
        if form:
            rows += f"| observer.form | {loaded.observer.form} | {current.observer.form} |\n"
        n = len(diff) + int(form)
        modal = gui.add_modal(f"Reset to {ref}?")
        with modal:
            gui.add_markdown(
                f"This puts back the values in the file of **{ref}** and loses {n} change(s) of this tab "
                "(Presets → Save as keeps them first):\n\n"
                f"| field | in the file | now |\n|---|---|---|\n{rows}"
            )
            go = gui.add_button(f"Reset to {ref}", color="red")
            cancel = gui.add_button("Cancel")

        @go.on_click
        def _reset(_e: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
            modal.close()
            self.hold_scene()
            with self._lock:
                self.render(self.session.reset())
            self.hold_scene()

        @cancel.on_click
        def _cancel(_e: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
            modal.close()

    # -- actions -----------------------------------------------------------------------------

    def apply(self, key: str, value: object, *, via: str = "slider") -> Update:
        with self._lock:
            update = self.session.set(key, value)
            self.render(update, edited=key, via=via)
            return update

    def apply_preset(self, preset: Preset) -> Update:
        """Design with another preset's numbers (auto-tune's weights, the fit's update), keeping
        the loaded preset: Compare and Reset still refer to the file."""
        with self._lock:
            update = self.session.apply(preset)
            self.render(update)
            return update

    def load(self, preset: Preset) -> Update:
        with self._lock:
            update = self.session.load(preset)
            self.render(update)
            return update

    def saved_as(self, preset: Preset) -> None:
        """Presets → Save as wrote the current design as `preset`; its author is this tab's."""
        with self._lock:
            self.session.saved_as(preset)
            self.author = preset.meta.author or self.author
            drafts.remember(self.client, preset.meta.author, preset.meta.group)
            self._show_provenance()
            self._keep_draft()

    def render(
        self, update: Update, *, edited: str | None = None, via: str | None = None, restored: str = ""
    ) -> None:
        """Show an update; `via` is the view the user edited (slider, typed, bryson): a typed field
        keeps the text that was applied, the others show the value. `restored`: the update is a
        draft restored after a reload or restart (said on the provenance line until the next
        change, which makes the design this session's own)."""
        # One batch: everything an edit changes reaches the page together and is applied in one
        # React commit (viser would otherwise send what is set before the design in a window of its own).
        with self._lock, self.client.atomic():
            self._render(update, edited, via, restored)
        self.client.flush()

    def _render(self, update: Update, edited: str | None, via: str | None, restored: str) -> None:
        current = self.session.current
        if not update.ok:
            err = update.error
            assert err is not None, "a refused update carries its error"
            # Put the field back to the last valid value in every view of it, say why at the
            # field and in a notification.
            key = edited if edited in BY_KEY else err.field
            if key in BY_KEY:
                self.tuning.show_values(update.values, [key])
            elif key == "responsiveness":
                self.tuning.master.value = round(math.log10(self.session.responsiveness), 4)  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
            else:
                self.tuning.form.value = current.observer.form  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
            self.tuning.show_weights(current, self.session.responsiveness)
            self.tuning.status.content = (
                f"**Refused:** **{err.field}** = `{err.value!r}` refused: {err.reason}"
            )
            self.client.add_notification("Value refused", err.message, color="red", auto_close_seconds=6.0)
            return
        self.restored = restored
        others = [k for k in update.changed if k != edited]
        # A typed edit's sliders (the edited field's and the linked ones) follow with the details:
        # a slider is the costliest control to redraw in a browser without a GPU (~9 ms each), and
        # not what the user typed for. A dragged slider's linked sliders follow at once (live).
        defer = via in ("typed", "bryson")
        if others:
            self.tuning.show_values(update.values, others, sliders=not defer)
        if edited in BY_KEY:
            if via == "slider":  # the slider is where it was dragged; its typed value follows
                self.tuning.typed_value(update.values, edited)
            else:  # a typed field keeps the text applied as typed; the slider follows
                self.tuning.show_values(update.values, [edited], typed=via != "typed", sliders=not defer)
            if not defer:
                self.tuning.show_hint(update.values, edited)
        if defer:
            self._sliders_pending.update(others + ([edited] if edited in BY_KEY else []))
        self.tuning.show_weights(
            current, self.session.responsiveness, skip=edited if via == "bryson" else None
        )
        if edited is None:
            self.tuning.master.value = round(math.log10(self.session.responsiveness), 4)  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
        if edited is None:  # a load or reset: the form may have changed too
            self.tuning.form.value = self.session.current.observer.form  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
        if edited is not None:
            self.tuning.status.content = ""
        # K, L and the attitude preview in the same batch, sent at once (the caller flushes:
        # no ~16 ms windowing), numbered; the details once the page has painted it.
        self._details_gen += 1
        self._answer.value = str(self._details_gen)  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
        self.tuning.show_design(update.design, update.preview)
        self._schedule_details(update.design, update.preview)
        self._show_provenance()
        self._keep_draft()
        if self.live is not None:
            self.live.set_design(update.design)
        for panel in self.panels.values():
            panel.on_design(update.design)

    def _show_provenance(self) -> None:
        s = self.session
        m = s.loaded.meta
        ref = f"{m.group}/{m.name}"
        kept = ""
        if self.browser_id is not None:
            kept = (
                " (kept if you reload this tab or restart the app)"
                if self.shared.options.drafts_file is not None
                else " (kept if you reload this tab)"
            )
        if s.modified():
            again = f"restored after {self.restored}; " if self.restored else ""
            text = f"✎ **modified from {ref}**, not saved: {again}yours{kept}. Presets → Save as keeps it."
        else:
            text = f"preset **{ref}** as in its file" + (
                f" (restored after {self.restored})" if self.restored else ""
            )
        set_content(self.tuning.draft, text)

    def _schedule_details(self, design: Design, preview: Preview) -> None:
        self._details_pending = (self._details_gen, design, preview)
        # A page whose script runs (it acknowledged a painted answer, or said hello to the pacer)
        # acknowledges this answer too: the timer is only a fallback then.
        delay = DETAILS_FALLBACK_S if self.answers_painted or self.pacer.active else DETAILS_DELAY_S
        timer = threading.Timer(delay, self._show_details, args=self._details_pending)
        timer.daemon = True
        previous, self._details_timer = self._details_timer, timer
        if previous is not None:
            previous.cancel()
        timer.start()

    def _show_details(self, generation: int, design: Design, preview: Preview) -> None:
        with self._lock:
            pending = self._details_pending
            if self.closed or generation != self._details_gen or pending is None or pending[0] != generation:
                return  # the tab closed, a newer edit scheduled its own details, or these went out
            self._details_pending = None
            with self.client.atomic():
                if self._sliders_pending:  # the values in force now (a later edit may have moved them)
                    self.tuning.show_sliders(self.session.values(), sorted(self._sliders_pending))
                    self._sliders_pending.clear()
                self.tuning.show_details(design, preview)
        self.client.flush()

    # -- live parts ---------------------------------------------------------------------------

    def show_warming(self) -> None:
        """Say what the warm-up does and how long it takes (shared.warm_note), until it is done."""
        with self._lock:
            if not self.closed and not self.shared.ready.is_set() and self.shared.warm_note:
                self.tuning.warming.content = self.shared.warm_note

    def on_ready(self) -> None:
        """Warm-up finished (pool or warm-up thread): start this tab's live simulation."""
        with self._lock:
            if self.closed:
                return
            error = self.shared.warm_error
            if self.shared.sim is not None:
                self.session.set_previewer(self.shared.previewer())
                self.render(
                    Update(True, self.session.values(), (), self.session.design, self.session.preview)
                )
            if (
                error is None
                and self.shared.sim is not None
                and self.live is None
                and self.shared.options.live_sim
            ):
                # lazy: app.live loads eagle_tuner.sim, +0.15 s on app.server's imports (-X importtime,
                # 2026-12-15); tab.py is imported before the server binds, the simulator after
                from .live import LiveSim

                self.live = LiveSim(self.shared.sim, self.session.design, seed=self.client.client_id)
                self.live.set_reference(self.values.reference.get())
            self.tuning.warming.content = "" if error is None else f"⚠️ warm-up failed: {error}"
            for panel in self.panels.values():
                panel.on_ready(error)

    # data: the vehicle's alive flag ("vehicles") or its announced gainset ("gains"), as the panels take it
    def on_link_event(self, kind: str, name: str, data: Any) -> None:
        """A vehicle appeared/vanished or published new gains (called from Zenoh's threads; quick)."""
        if self.closed:
            return
        for panel in list(self.panels.values()):
            panel.on_link_event(kind, name, data)

    def scene_source(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(q, motor speeds rps) of the scene's main quadcopter: the Review tab's replay while it has
        the view, else the live sim (a followed vehicle gets its own quadcopter beside it:
        panels/fly.py)."""
        replay = self.values.replay.get()  # written by the Review panel (panels/context.py)
        if replay is not None:
            return replay.q, replay.motor_rps
        live = self.live
        s = live.latest if live is not None else None
        if s is None:
            return None
        return s.q, s.motor_speeds

    def close(self) -> None:
        with self._lock:
            self.closed = True
            live, self.live = self.live, None
            if self.browser_id is not None and self.session_key is not None:
                drafts.store_for(self.shared).release(self.browser_id)
            if self._details_timer is not None:
                self._details_timer.cancel()
        if live is not None:
            live.stop()
        for panel in self.panels.values():
            panel.close()
