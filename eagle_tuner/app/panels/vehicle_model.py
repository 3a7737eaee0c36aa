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
from collections.abc import Callable
from typing import TYPE_CHECKING

from ...core.params import ParameterError, Parameters
from ...link.tuner import CommandRejected, Unreachable
from .. import model_check as mc_mod

if TYPE_CHECKING:
    import viser
    from viser._gui_handles import GuiModalHandle

    from ...core import gainset as gs_mod
    from ...protocol.messages import VehicleInfo
    from ..linkhub import LinkHub
    from .context import PanelContext
    from .vehicle_host import VehicleHost


__all__ = ["ModelSection", "POLL_S"]

log = logging.getLogger("eagle_tuner.app.model")

POLL_S = 1.0  #: how often the selected vehicle's info (its model id) is asked afresh
_STORE_MAX = 64  #: presets of the store considered when naming the parameters behind a model


class ModelSection:
    def __init__(self, panel: VehicleHost, gui: viser.GuiApi) -> None:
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
        self._modal: GuiModalHandle | None = None

    # -- what the tab and the vehicle believe -----------------------------------------------------
    @property
    def ctx(self) -> PanelContext:
        return self.panel.ctx  # the tab's PanelContext (panels/context.py), never the tab

    @property
    def hub(self) -> LinkHub:
        """The link: every use of this section comes after the panel's `need_vehicle` found it up."""
        hub = self.panel.hub
        assert hub is not None, "the model section is used only with the link up"
        return hub

    def tab_params(self) -> Parameters:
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
        info = self.hub.refresh_info(name)
        self._observe(name, info)

    def _observe(self, name: str, info: VehicleInfo | None) -> None:
        v = mc_mod.announced(info) if info is not None else None
        if v is not None:
            self.hub.note_model(name, v.id, v.source, updates=v.updates)

    def candidates(self) -> list[tuple[str, Parameters]]:
        """(label, Parameters) whose model the vehicle's may be: what this app sent with set_model,
        this tab's parameters and loaded preset, the app's start preset, the store's presets."""
        out: list[tuple[str, Parameters]] = []
        for _, params in self.hub.sent_params():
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

    def check(self, gs: dict, info: VehicleInfo | None) -> mc_mod.ModelCheck:
        return mc_mod.check(gs, info, self.candidates())

    # -- the status line ---------------------------------------------------------------------------
    def status_text(self, name: str) -> str:
        info = self.hub.info(name)
        v = mc_mod.announced(info) if info is not None else None
        if info is None or v is None:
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
    def what_differs(self, info: VehicleInfo | None, check: mc_mod.ModelCheck) -> str:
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

    def stored_differs(self, gs: dict, check: mc_mod.ModelCheck) -> str:
        """Markdown naming what differs between the model a stored set (a revert's, a re-push's) was
        designed for and the vehicle's model now: the set's own parameters against those behind the
        vehicle's model, never this tab's (they may be neither)."""
        mine = mc_mod.set_params(gs)
        if mine is None:
            return (
                "The set does not carry the parameters it was designed on (or they do not rebuild its "
                "matrices): what differs cannot be named here."
            )
        if check.vehicle_params is None:
            src = check.vehicle.source if check.vehicle is not None else ""
            return (
                f"The parameters behind the vehicle's model ({src or 'source not given'}) are not known "
                "here. The set's parameters against this tab's:\n\n"
                + mc_mod.changes_markdown(
                    mc_mod.param_changes(mine, self.tab_params()), "this set", "this tab"
                )
            )
        label, params = check.vehicle_params
        return (
            f"The vehicle's model is that of **{label}**; the set was designed on other parameters:\n\n"
            + mc_mod.changes_markdown(mc_mod.param_changes(mine, params), "this set", "vehicle's model")
        )

    def add_to_push_dialog(
        self,
        gui: viser.GuiApi,
        modal: GuiModalHandle,
        name: str,
        gs: dict,
        info: VehicleInfo | None,
        check: mc_mod.ModelCheck,
        *,
        own: bool = True,
    ) -> None:
        """Inside the push modal: when the set's model is not the vehicle's, say it will be refused
        and (for a set designed on this tab's parameters) offer the model update. `own`: the set is
        this tab's design (else a stored set: a revert's or a re-push's)."""
        if check.matches is not False or check.vehicle is None:
            return
        differs = self.what_differs(info, check) if own else self.stored_differs(gs, check)
        gui.add_markdown(
            f"⚠️ **{name} will refuse this set (`model`)**: its model `{check.vehicle.id}` is not "
            f"this set's `{check.set_id}`. The vehicle changes its model only by an explicit update.\n\n"
            + differs
        )
        if own and check.set_id == self.tab_model_id():
            offer = gui.add_button("Update the vehicle's model to this tab's parameters…")

            @offer.on_click
            def _(_e: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
                modal.close()
                self.confirm(name)

    def add_ways_out(
        self,
        gui: viser.GuiApi,
        modal: GuiModalHandle,
        name: str,
        gs: dict,
        info: VehicleInfo | None,
        check: mc_mod.ModelCheck,
        *,
        then: Callable[[], object],
        action: str,
    ) -> None:
        """The two ways out for a stored set designed for another model (a revert, a re-push):
        redesign its weights on the vehicle's model (into this tab, then the push dialog of that
        design), or restore the model it was designed for and then `then()` (the revert itself).
        A way that cannot be taken is said, with the reason, instead of its button."""
        lines = [f"**Two ways out** (the {action} as it stands would only be refused `model`):"]
        redo = None
        if check.vehicle_params is None:
            lines.append(
                "- Redesign its weights on the vehicle's model: not possible here, the parameters "
                "behind the vehicle's model are not known."
            )
        else:
            label, params = check.vehicle_params
            redo, why = mc_mod.redesigned(gs, params, self.ctx.preset())
            lines.append(
                f"- **Redesign its weights on the vehicle's model** ({label}): its Q, R, observer "
                "variances, fs and u_max go into this tab's Tune form on the vehicle's parameters, "
                "then the push dialog of that design opens."
                if redo is not None
                else f"- Redesign its weights on the vehicle's model: not possible, {why}."
            )
        old = mc_mod.set_params(gs)
        old_id = check.set_id or ""
        lines.append(
            f"- **Restore the model it was designed for** (`{old_id}`), then {action}: the "
            "vehicle's model goes back by an explicit, logged update (on the ground only); this tab's "
            "design is then refused `model` until the model is updated again."
            if old is not None
            else "- Restore the model it was designed for: not possible, the set does not carry the "
            "parameters it was designed on."
        )
        gui.add_markdown("\n".join(lines))
        if redo is not None:
            preset = redo
            b = gui.add_button(f"Redesign these weights on {name}'s model…", color="red")

            @b.on_click
            def _(_e: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
                modal.close()
                self.ctx.apply_preset(preset)
                self.panel.notify(
                    "Redesigned", f"the {action}'s weights on {name}'s model are in the Tune tab", "blue"
                )
                self.panel.confirm_push(name, self.panel.gainset())

        if old is not None:
            params = old
            r = gui.add_button(f"Restore {name}'s model {old_id}, then {action}", color="red")

            @r.on_click
            def _(_e: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
                modal.close()
                if self.restore(name, params, gs, old_id, action):
                    then()

    def restore(self, name: str, params: Parameters, gs: dict, model_id: str, action: str) -> bool:
        """Put the model `params` (the one `gs` was designed for, id `model_id`) back on `name`;
        True when the vehicle took it. Refused while armed, like any model update."""
        hub = self.hub
        info = hub.refresh_info(name) or hub.info(name)
        if info is None or self._armed(name, info):
            why = "the vehicle does not answer" if info is None else "armed: the vehicle is armed"
            self.panel.notify(f"{name}: model not restored", f"{why}; nothing sent", "red")
            return False
        source = f"{self.panel.tab_label()} of the app: the model of set {gs.get('id')} ({action})"
        return self._do_update(name, params, source, model_id, then=f"{action} next")

    # -- the update --------------------------------------------------------------------------------
    def _on_click(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        name = self.panel.need_vehicle()
        if name is not None:
            self.confirm(name)

    def _armed(self, name: str, info: VehicleInfo) -> bool:
        tm = self.hub.feed(name).latest()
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
        hub = self.hub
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
        def _(_e: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
            modal.close()
            self._do_update(name, params, source, new_id)

        @cancel.on_click
        def _(_e: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
            modal.close()

    def _known(
        self, v: mc_mod.VehicleModelInfo | None, info: VehicleInfo
    ) -> tuple[tuple[str, Parameters] | None, gs_mod.VehicleModel | None]:
        if v is None:
            return (None, None)
        found = mc_mod.known_params(v.id, float(info.fs), self.candidates())
        return (found, mc_mod.model_of_params(found[1], float(info.fs)) if found else None)

    def _do_update(
        self,
        name: str,
        params: Parameters,
        source: str,
        new_id: str,
        *,
        then: str = "push this tab's design next",
    ) -> bool:
        hub = self.hub
        by = self.panel.tab_label()
        tm = hub.feed(name).latest()
        if tm is not None and tm.armed:  # armed between the dialog and the click
            self.panel.notify(
                f"{name}: model update refused",
                "armed: the vehicle is armed, and its model changes only on the ground (disarm first)",
                "red",
            )
            return False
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
            return False
        except (Unreachable, ValueError) as e:
            log.warning("%s: model update by %s failed: %s", name, by, e)
            self.panel.notify(f"{name}: model update failed", str(e), "red")
            return False
        got = ack["model_id"]
        log.warning(
            "%s: model updated by %s (%s): %s -> %s", name, by, source, ack.get("previous_model_id"), got
        )
        self.panel.notify(
            f"{name}: model updated",
            f"{ack.get('previous_model_id') or '?'} → {got}: {then}",
            "green",
        )
        self.panel.refresh_status()
        return True
