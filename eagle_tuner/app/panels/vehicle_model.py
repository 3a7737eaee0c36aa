"""The Vehicle tab's model part: the vehicle's own model against this tab's, on the status line and
in the push dialog, and the explicit "Update the vehicle's model to this tab's parameters…" action.

A vehicle refuses a set designed on other parameters than its model's (code ``model``,
docs/protocol.md); its model changes only by the ``set_model`` command, refused while armed. This
section makes that visible before a push (app/model_check.py) and offers the update with a
confirmation listing the parameter changes. The update is logged (logger ``eagle_tuner.app.model``)
and shown in the push history (app/push_history.py) as a model update. Model changes made elsewhere
(``eagle-tuner vehicles --set-model``) are seen in the vehicle's info, polled every `POLL_S`.
"""

from __future__ import annotations

import logging
import os
import threading
import time

from ...core.params import ParameterError, Parameters
from ...link.tuner import CommandRejected, Unreachable
from .. import model_check as mc_mod

__all__ = ["ModelSection", "POLL_S"]

log = logging.getLogger("eagle_tuner.app.model")

POLL_S = 1.0  #: how often the selected vehicle's info (its model id) is asked afresh
_STORE_MAX = 64  #: presets of the store considered when naming the parameters behind a model


class ModelSection:
    def __init__(self, panel, gui):
        self.panel = panel
        self._lock = threading.Lock()
        self._polled = 0.0
        self._store_cache: dict[str, tuple[float, Parameters | None]] = {}
        self.button = gui.add_button(
            "Update the vehicle's model to this tab's parameters…",
            hint="the vehicle judges every push against its own model; after a fit (or an edited "
            "inertia) update it explicitly, on the ground",
        )
        self.button.on_click(self._on_click)
        self._modal = None

    # -- what the tab and the vehicle believe -----------------------------------------------------
    @property
    def ctx(self):
        return self.panel.ctx  # the tab's PanelContext (panels/context.py), never the tab

    def tab_params(self):
        return self.ctx.design().params

    def tab_model_id(self, fs: float | None = None) -> str:
        """VehicleModel.from_params(this tab's parameters, fs).id; fs defaults to the tab's rate."""
        d = self.ctx.design()
        return mc_mod.model_of_params(d.params, float(fs if fs is not None else d.fs)).id

    def poll(self, name: str) -> None:
        """From the panel's loop: ask the vehicle's info afresh every POLL_S and note a model change."""
        now = time.monotonic()
        if now - self._polled < POLL_S:
            return
        self._polled = now
        info = self.panel.hub.refresh_info(name)
        self._observe(name, info)

    def _observe(self, name: str, info) -> None:
        v = mc_mod.announced(info) if info is not None else None
        if v is not None:
            self.panel.hub.note_model(name, v.id, v.source, updates=v.updates)

    def candidates(self) -> list[tuple[str, Parameters]]:
        """(label, Parameters) whose model the vehicle's may be: what this app sent with set_model,
        this tab's parameters and loaded preset, the app's start preset, the store's presets."""
        out: list[tuple[str, Parameters]] = []
        for _, params in self.panel.hub.sent_params():
            try:
                out.append(
                    ("the parameters this app sent with its last model update", Parameters.from_dict(params))
                )
            except (ParameterError, TypeError, ValueError):
                continue
        loaded = self.ctx.loaded()
        out.append(("this tab's parameters", self.tab_params()))
        out.append((f"preset {loaded.meta.name} (this tab's loaded preset)", loaded.params))
        out.extend(self._store_presets())
        return out

    def _store_presets(self) -> list[tuple[str, Parameters]]:
        store = self.ctx.store
        if store is None:
            return []
        out: list[tuple[str, Parameters]] = []
        try:
            entries = store.entries()[:_STORE_MAX]
        except OSError:
            return []
        for e in entries:
            key = str(e.path)
            try:
                mtime = os.stat(key).st_mtime
            except OSError:
                continue
            with self._lock:
                hit = self._store_cache.get(key)
            if hit is None or hit[0] != mtime:
                params: Parameters | None
                try:
                    params = store.load(f"{e.group}/{e.name}").params
                except Exception:  # a broken preset file is simply not a candidate
                    params = None
                hit = (mtime, params)
                with self._lock:
                    self._store_cache[key] = hit
            if hit[1] is not None:
                out.append((f"preset {e.group}/{e.name}", hit[1]))
        return out

    def check(self, gs: dict, info) -> mc_mod.ModelCheck:
        return mc_mod.check(gs, info, self.candidates())

    # -- the status line ---------------------------------------------------------------------------
    def status_text(self, name: str) -> str:
        info = self.panel.hub.info(name)
        v = mc_mod.announced(info) if info is not None else None
        if v is None:
            return "vehicle's model: not announced by this vehicle (a push may still be refused `model`)"
        mine = self.tab_model_id(info.fs)
        src = v.source or "source not given"
        updates = f", {v.updates} update(s)" if v.updates else ""
        if v.id == mine:
            return f"vehicle's model `{v.id}` ({src}{updates}) = this tab's parameters"
        return (
            f"⚠️ vehicle's model `{v.id}` ({src}{updates}) is **not** this tab's `{mine}`: a push of "
            "this tab's design is refused `model` until the vehicle's model is updated (button below)"
        )

    # -- the push dialog ---------------------------------------------------------------------------
    def what_differs(self, info, check: mc_mod.ModelCheck) -> str:
        """Markdown naming what differs between the vehicle's model and this tab's parameters."""
        tab = self.tab_params()
        notes = []
        d = self.ctx.design()
        if info is not None and abs(float(d.fs) - float(info.fs)) > 1e-9 * float(info.fs):
            notes.append(
                f"This tab designs at {d.fs:g} Hz, the vehicle runs at {info.fs:g} Hz (refused `rate` too)."
            )
        if check.vehicle_params is not None:
            label, params = check.vehicle_params
            ch = mc_mod.param_changes(params, tab)
            notes.append(
                f"The vehicle's model is that of **{label}**; this tab's parameters differ in:\n\n"
                + mc_mod.changes_markdown(ch, "vehicle's model", "this tab")
            )
        else:
            loaded = self.ctx.loaded()
            ch = mc_mod.param_changes(loaded.params, tab)
            src = check.vehicle.source if check.vehicle is not None else ""
            notes.append(
                f"The parameters behind the vehicle's model ({src or 'source not given'}) are not known "
                f"here. This tab's parameters against its loaded preset **{loaded.meta.name}**:\n\n"
                + mc_mod.changes_markdown(ch, f"preset {loaded.meta.name}", "this tab")
            )
        return "\n\n".join(notes)

    def add_to_push_dialog(self, gui, modal, name: str, gs: dict, info, check: mc_mod.ModelCheck) -> None:
        """Inside the push modal: when the set's model is not the vehicle's, say it will be refused
        and (for a set designed on this tab's parameters) offer the model update."""
        if check.matches is not False or check.vehicle is None:
            return
        gui.add_markdown(
            f"⚠️ **{name} will refuse this set (`model`)**: its model `{check.vehicle.id}` is not "
            f"this set's `{check.set_id}`. The vehicle changes its model only by an explicit update.\n\n"
            + self.what_differs(info, check)
        )
        if check.set_id == self.tab_model_id():
            offer = gui.add_button("Update the vehicle's model to this tab's parameters…")

            @offer.on_click
            def _(_e) -> None:
                modal.close()
                self.confirm(name)

    # -- the update --------------------------------------------------------------------------------
    def _on_click(self, event) -> None:
        name = self.panel.need_vehicle()
        if name is not None:
            self.confirm(name)

    def _armed(self, name: str, info) -> bool:
        tm = self.panel.hub.feed(name).latest()
        if tm is not None:
            return bool(tm.armed)
        extra = getattr(info, "extra", None) or {}
        return extra.get("armed") is True

    def _source(self) -> str:
        loaded = self.ctx.loaded()
        ch = [k for k, _, _ in mc_mod.param_changes(loaded.params, self.tab_params())]
        text = f"{self.panel.tab_label()} of the app: preset {loaded.meta.name}"
        if ch:
            text += " modified (" + ", ".join(ch) + ")"
        text = "".join(c for c in text if c.isprintable())
        return text if len(text) <= 200 else text[:197] + "..."

    def confirm(self, name: str) -> None:
        """The confirmation listing the parameter changes; refused at once, with the reason, while
        the vehicle is armed (it would refuse too) or when its model is already this tab's."""
        hub = self.panel.hub
        info = hub.refresh_info(name) or hub.info(name)
        self._observe(name, info)
        if info is None:
            self.panel.notify(
                f"{name}: model update not possible", "the vehicle does not answer its info query", "red"
            )
            return
        if self._armed(name, info):
            self.panel.notify(
                f"{name}: model update refused",
                "armed: the vehicle is armed, and its model changes only on the ground (disarm first)",
                "red",
            )
            return
        v = mc_mod.announced(info)
        new_id = self.tab_model_id(info.fs)
        if v is not None and v.id == new_id:
            self.panel.notify(
                f"{name}: model already this tab's",
                f"the vehicle's model `{v.id}` is this tab's parameters",
                "blue",
            )
            return
        check = mc_mod.ModelCheck(v, new_id, *self._known(v, info))
        params = self.tab_params()
        source = self._source()
        gui = self.ctx.gui
        modal = gui.add_modal(f"Update {name}'s model?")
        with modal:
            gui.add_markdown(
                f"**{name}** judges every pushed set against its own model. This replaces it by the "
                f"linearised model of **this tab's parameters** at the vehicle's {info.fs:g} Hz: "
                f"`{v.id if v else '?'}` → `{new_id}`. Only on the ground (refused while armed); the "
                "active set keeps running, and a set designed on the old model is refused `model` "
                "afterwards: push this tab's design next."
            )
            gui.add_markdown(self.what_differs(info, check))
            gui.add_markdown(f"Logged by the vehicle and in the push history as: *{source}*")
            go = gui.add_button(f"Update {name}'s model to {new_id}", color="red")
            cancel = gui.add_button("Cancel")
        self._modal = modal

        @go.on_click
        def _(_e) -> None:
            modal.close()
            self._do_update(name, params, source, new_id)

        @cancel.on_click
        def _(_e) -> None:
            modal.close()

    def _known(self, v, info):
        if v is None:
            return (None, None)
        found = mc_mod.known_params(v.id, float(info.fs), self.candidates())
        return (found, mc_mod.model_of_params(found[1], float(info.fs)) if found else None)

    def _do_update(self, name: str, params, source: str, new_id: str) -> None:
        hub = self.panel.hub
        by = self.panel.tab_label()
        tm = hub.feed(name).latest()
        if tm is not None and tm.armed:  # armed between the dialog and the click
            self.panel.notify(
                f"{name}: model update refused",
                "armed: the vehicle is armed, and its model changes only on the ground (disarm first)",
                "red",
            )
            return
        try:
            ack = hub.set_model(
                name,
                params.as_dict(),
                source=source,
                new_id=new_id,
                by=by,
                audit_source=self.panel.audit_source(),
            )
        except CommandRejected as e:
            log.warning("%s: model update by %s refused: %s: %s", name, by, e.code, e.reason)
            self.panel.notify(f"{name}: model update refused", f"{e.code}: {e.reason}", "red")
            return
        except (Unreachable, ValueError) as e:
            log.warning("%s: model update by %s failed: %s", name, by, e)
            self.panel.notify(f"{name}: model update failed", str(e), "red")
            return
        got = ack["model_id"]
        log.warning(
            "%s: model updated by %s (%s): %s -> %s", name, by, source, ack.get("previous_model_id"), got
        )
        self.panel.notify(
            f"{name}: model updated",
            f"{ack.get('previous_model_id') or '?'} → {got}: push this tab's design next",
            "green",
        )
        self.panel.refresh_status()
