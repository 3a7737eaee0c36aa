"""The "Vehicle" panel: alive vehicles and their state (missed deadlines included),
arm/disarm/reference, a kick within the vehicle's limits, Push with a confirmation (diff + the
vehicle's checks), revert with the same confirmation, a step on the vehicle against the model's
prediction (panels/vehicle_step.py), the push history with re-push (panels/vehicle_history.py),
the vehicle's own model against this tab's and its explicit update (panels/vehicle_model.py),
MCAP recording, and telemetry charts with the model's prediction overlaid.

Network calls (push, info, commands) run on the pool thread of the click that asked for them;
they are bounded by their timeouts, and every outcome, including an unreachable vehicle, ends as
a notification, never as an exception in the server.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ...core import gainset as gs_mod
from ...core import quaternion as quat
from ...core.params import MOTOR_MIX
from ...link.tuner import CommandRejected, Unreachable
from ..linkhub import HISTORY_S, Recording
from ..plots import LIVE_POINTS, TimePlots
from . import kick as kick_mod
from .context import PanelContext, PanelHooks
from .push import (
    checks_markdown,
    diff_markdown,
    predict,
    stored_verdict,
    stored_verdict_markdown,
    verdict_markdown,
)
from .vehicle_history import HistorySection
from .vehicle_model import ModelSection
from .vehicle_step import StepSection

if TYPE_CHECKING:
    import viser
    from viser._gui_handles import GuiModalHandle

    from ...protocol.messages import Telemetry
    from ..linkhub import LinkHub

__all__ = ["VehiclePanel"]

NONE = "(none)"
REFRESH_S = 0.25
PREDICT_S = 1.0
MISSED_WINDOW_S = 10.0  #: missed deadlines are shown as a total and as the growth over this window
OWN_PUSH_S = 10.0  #: how long this tab's own push is expected to be announced (then others' again)


class VehiclePanel(PanelHooks):
    def __init__(self, ctx: PanelContext):
        self.ctx = ctx
        gui = ctx.gui
        self.gui = gui
        self._lock = threading.Lock()
        self._recording: Recording | None = None
        self._modal: GuiModalHandle | None = None
        #: (vehicle, set id) -> monotonic s: sets this tab is pushing, whose gains/active announcement
        #: is not toasted here again (the push's own "applied" says it: one push, one toast)
        self._mine: dict[tuple[str, str], float] = {}
        #: vehicle -> the active set id this tab knows of: the link learning a vehicle's set for the
        #: first time (at start, or a vehicle appearing) is no "new active gains", only a change is
        self._seen_active: dict[str, str] = {}
        self.link_state = gui.add_markdown("⏳ link starting…")
        self.select = gui.add_dropdown("vehicle", (NONE,), initial_value=NONE)
        self.select.on_update(self._on_select)
        self.follow = gui.add_checkbox(
            "show it in the 3D scene",
            False,
            hint="a second, labelled quadcopter beside your simulation's, posed from this vehicle's telemetry",
        )
        self.follow.on_update(lambda _e: self._publish_followed())
        self.status = gui.add_markdown("")
        self.arming = gui.add_button_group("motors", ("Arm", "Disarm"))
        self.arming.on_click(self._on_arming)
        self.commands = gui.add_button_group("reference", ("Send Fly reference", "Kick"))
        self.commands.on_click(self._on_command)
        t_max, d_max = kick_mod.limits()
        self.kick_torque = gui.add_vector3(
            "kick torque (N m)",
            kick_mod.KICK_TORQUE,
            step=0.05,
            hint=f"body x, y, z; the vehicle accepts |entries| <= {t_max:g} N m (its info says)",
        )
        self.kick_duration = gui.add_number(
            "kick duration (s)",
            kick_mod.KICK_SECONDS,
            step=0.01,
            hint=f"how long the torque is held; at most {d_max:g} s",
        )
        self.allow = gui.add_checkbox(
            "allow in flight",
            False,
            hint="let the vehicle apply this set while armed, if its own policy allows",
        )
        self.allow.on_update(self._on_allow)
        self.allow_warning = gui.add_markdown("")
        self.push = gui.add_button("Push current design…", color="red")
        self.push.on_click(self._on_push)
        self.revert = gui.add_button("Revert to last known good")
        self.revert.on_click(self._on_revert)

        self.model_section = ModelSection(self, gui)  # the vehicle's own model against this tab's
        self.record = gui.add_button_group("record MCAP", ("Start", "Stop + download"))
        self.record.on_click(self._on_record)
        self.record_state = gui.add_markdown("")
        self.plots = TimePlots(
            gui,
            "Vehicle telemetry",
            window=HISTORY_S,
            overlay=True,
            relative=True,
            height=150,
            points=LIVE_POINTS,
        )
        self.step = StepSection(self, gui)
        self.history = HistorySection(self, gui)
        self._missed: list[tuple[float, int]] = []  # (monotonic s, missed) for the growth window
        self._prediction: tuple[np.ndarray, np.ndarray] | None = None  # (t, attitude deg) of the model
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="eagle-vehicle-panel", daemon=True)
        self._thread.start()

    def _on_select(self, event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
        with self._lock:
            self._missed = []
        self._publish_followed()
        self.refresh_status()

    def _publish_followed(self) -> None:
        """Tell the tab's 3D scene (the Fly panel) which vehicle to show beside the simulation."""
        shown = self.follow.value and self.hub is not None
        self.ctx.values.selected.set(self.vehicle())  # the Review panel's live review reads it
        self.ctx.values.followed.set(self.vehicle() if shown else None)

    # -- helpers -----------------------------------------------------------------------------
    @property
    def hub(self) -> LinkHub | None:
        return self.ctx.hub()

    @property
    def link(self) -> LinkHub:
        """The hub where it must be up: after `need_vehicle` found it (it stays up once up)."""
        hub = self.ctx.hub()
        assert hub is not None, "the link is up once a vehicle was selected"
        return hub

    @property
    def last_recording(self) -> str | None:
        """The newest finished MCAP file of this tab (kept for the Fit tab), or None."""
        return self.ctx.values.recording.get()

    def vehicle(self) -> str | None:
        v = self.select.value
        return None if v == NONE else v

    def notify(self, title: str, body: str, color: str | None = None) -> None:
        self.ctx.notify(title, body, color)

    def need_vehicle(self) -> str | None:
        name = self.vehicle()
        if self.hub is None or name is None:
            self.notify(
                "No vehicle", "select an alive vehicle first (the link may still be starting)", "yellow"
            )
            return None
        return name

    def gainset(self) -> dict:
        """The GainSet of this tab's current design, as Push would send it (so ids compare)."""
        preset, author = self.ctx.provenance()  # a modified design is the user's, not the preset author's
        return gs_mod.build(
            self.ctx.design(),
            preset=preset,
            author=author,
            allow_in_flight=bool(self.allow.value),
        )

    def active(self, name: str) -> dict | None:
        """The vehicle's active set: from the link's cache, asked for once when a late joiner lacks it."""
        hub = self.link
        gs = hub.active_gains(name, refresh=False)
        gs = gs if gs is not None else hub.active_gains(name, refresh=True, timeout=0.5)
        if gs is not None:
            with self._lock:  # what this tab has seen: a later change of it is "new active gains"
                self._seen_active.setdefault(name, str(gs.get("id")))
        return gs

    # -- link events (Zenoh threads via the hub; quick) ----------------------------------------
    def on_ready(self, error: str | None) -> None:
        hub = self.hub
        if hub is None:
            self.link_state.content = f"⚠️ link unavailable: {error or 'not started'}"
        else:
            ep = hub.sim_endpoint
            where = f"; embedded vehicle sim-1 listens on `{ep}`" if ep else ""
            if ep and not hub.sim_linked:
                where += " (not linked to this page: its config makes it a client of a router)"
            elif ep and hub.registry_note:
                where += f" ({hub.registry_note}: give the CLI `--connect {ep}`)"
            self.link_state.content = f"link up{where}"
        self._refresh_choices()

    # data: the vehicle's alive flag ("vehicles") or its announced GainSet dict ("gains")
    def on_link_event(self, kind: str, name: str, data: Any) -> None:
        if kind == "vehicles":
            self._refresh_choices()
        elif kind == "gains":
            with self._lock:
                now = time.monotonic()
                for k in [k for k, t in self._mine.items() if now - t > OWN_PUSH_S]:
                    del self._mine[k]
                gid = str(data.get("id"))
                mine = self._mine.pop((name, gid), None) is not None
                before = self._seen_active.get(name)
                self._seen_active[name] = gid
            if mine or before is None or before == gid:
                return
            self.notify(
                f"{name}: new active gains",
                f"GainSet {data.get('id')} (by {data.get('author') or '?'}, "
                f"preset {data.get('preset') or '?'})",
                "blue",
            )

    def _refresh_choices(self) -> None:
        if self.hub is None:
            return
        names = self.hub.vehicles()
        for n in names:  # what the link already knew before this tab: no toast for it later
            known = self.hub.active_gains(n)  # the link's cache only: no query on this thread
            with self._lock:
                if known is not None and n not in self._seen_active:
                    self._seen_active[n] = str(known.get("id"))
        current = self.vehicle()
        self.select.options = (NONE, *names)
        if current is None and names:
            # the first vehicle to appear is the one a new user wants
            self.select.value = names[0]  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
            self.ctx.values.selected.set(names[0])
        elif current is not None and current not in names:
            self.select.options = (NONE, current, *names)  # keep it selectable: shown offline
        # The status line is refreshed by this panel's own loop: never query the link from here,
        # since this runs on Zenoh's callback thread.

    # -- status and charts -------------------------------------------------------------------
    def refresh_status(self) -> None:
        name = self.vehicle()
        if self.hub is None or name is None:
            self.status.content = "no vehicle selected"
            return
        alive = name in self.hub.vehicles()
        feed = self.hub.feed(name)
        st = feed.stream.stats()
        tm = feed.latest()
        active = self.active(name)
        mine = self.gainset()["id"]
        aid = active.get("id") if active else None
        lat = f"{st.latency_p50 * 1e3:.2f} ms" if st.latency_p50 is not None else "-"
        self.status.content = (
            f"**{name}**: {'online' if alive else 'OFFLINE'}, {'ARMED' if tm is not None and tm.armed else 'disarmed'}\n\n"
            f"active gains `{aid or '?'}`{' (= this tab)' if aid == mine else ''}; this tab's design `{mine}`\n\n"
            f"{self.model_section.status_text(name)}\n\n"
            f"telemetry {st.rate_hz:.0f} Hz, {st.received} received, gaps {st.lost}, latency p50 {lat}\n\n"
            f"{self._missed_text(tm)}"
            + (f"\n\n**{st.identity_note}**" if st.identity_note else "")  # spoofing (link/identity.py)
        )
        if active is not None:
            self.hub.note_active(name, active)  # the set a vehicle runs when first seen

    def _missed_text(self, tm: Telemetry | None) -> str:
        """The vehicle's missed control deadlines (telemetry extension): total and recent growth."""
        if tm is None or tm.missed is None:
            return "missed deadlines: not reported by this vehicle"
        now = time.monotonic()
        with self._lock:
            hist = self._missed
            if hist and tm.missed < hist[-1][1]:
                hist.clear()  # the vehicle restarted (or another one was selected)
            hist.append((now, int(tm.missed)))
            while len(hist) > 1 and now - hist[0][0] > MISSED_WINDOW_S:
                hist.pop(0)
            grew = hist[-1][1] - hist[0][1]
            span = hist[-1][0] - hist[0][0]
        recent = f", +{grew} in the last {span:.0f} s" if span >= 1.0 else ""
        warn = "⚠️ " if grew > 0 else ""
        late = " (its loop is running late: control at the wrong times)" if grew > 0 else ""
        return f"{warn}missed deadlines {tm.missed}{recent}{late}"

    def _loop(self) -> None:
        last_predict = 0.0
        while not self._stop.wait(REFRESH_S):
            try:
                name = self.vehicle()
                if self.hub is None or name is None:
                    self.status.content = "no vehicle selected"
                    continue
                self._publish_followed()
                self.model_section.poll(name)
                self.refresh_status()
                self.history.refresh(name)
                h = self.hub.feed(name).snapshot()
                if len(h) < 2:
                    continue
                now = time.monotonic()
                if now - last_predict >= PREDICT_S:
                    last_predict = now
                    self._prediction = predict(self.ctx.design().params, self.active(name), h)
                pacer = self.ctx.pacer
                if pacer is not None and not pacer.ready():
                    continue  # the page is behind (app/pacing.py): the next refresh draws newer data
                try:
                    self._plot(h)
                finally:
                    if pacer is not None:
                        pacer.mark()
            except Exception:
                if self._stop.is_set():
                    return

    def _plot(self, h: Sequence[Telemetry]) -> None:
        t = np.array([tm.t for tm in h])
        q = np.array([tm.q for tm in h])
        qr = np.array([tm.q_ref for tm in h])
        n_h = self.ctx.design().params.derived.n_h
        model = None
        pred = self._prediction
        if pred is not None:
            pt, pdeg = pred
            model = np.column_stack(
                [np.interp(t, pt, pdeg[:, j], left=np.nan, right=np.nan) for j in range(3)]
            )
        name = self.vehicle()
        if name is None:  # deselected since the loop looked: nothing to draw
            return
        active = self.link.active_gains(name, refresh=False)
        u_max = active.get("u_max", [0.2, 0.2, 0.1]) if active else [0.2, 0.2, 0.1]
        self.plots.update(
            t,
            np.degrees(quat.to_rpy(q)),
            np.degrees(quat.to_rpy(qr)),
            np.array([tm.w for tm in h]),
            n_h + np.array([tm.n_hat for tm in h]) @ MOTOR_MIX.T,
            np.array([tm.u for tm in h]),
            u_max,
            model_deg=model,
        )

    # -- actions (pool threads) --------------------------------------------------------------
    def _on_allow(self, event: viser.GuiEvent[viser.GuiCheckboxHandle]) -> None:
        self.allow_warning.content = (
            "⚠️ **allow in flight is on**: the vehicle may swap gains while flying "
            "(if its policy is `in_flight`). Stand clear and keep a hand on the kill switch."
            if self.allow.value
            else ""
        )

    def _on_arming(self, event: viser.GuiEvent[viser.GuiButtonGroupHandle]) -> None:
        name = self.need_vehicle()
        if name is None:
            return
        self._command(name, "arm" if event.target.value == "Arm" else "disarm")

    def _on_command(self, event: viser.GuiEvent[viser.GuiButtonGroupHandle]) -> None:
        name = self.need_vehicle()
        if name is None:
            return
        if event.target.value == "Kick":
            try:  # refused here, aloud, with the vehicle's own limits, rather than sent to be refused
                torque, duration = kick_mod.check_kick(
                    self.kick_torque.value, self.kick_duration.value, self.link.info(name)
                )
            except kick_mod.KickError as e:
                self.notify(f"{name}: kick refused", str(e), "red")
                return
            self._command(name, "kick", torque=torque, duration=duration)
        else:
            self._command(name, "set_reference", q_ref=self.ctx.values.reference.get())

    def _command(self, name: str, cmd: str, **kw: Any) -> None:
        try:
            self.link.command(name, cmd, source=self.audit_source(), **kw)
        except CommandRejected as e:
            self.notify(f"{name}: {cmd} rejected", f"{e.code}: {e.reason}", "red")
        except (Unreachable, ValueError) as e:
            self.notify(f"{name}: {cmd} failed", str(e), "red")
        else:
            self.notify(f"{name}: {cmd} done", "", "green")
        self.refresh_status()

    def _on_push(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        name = self.need_vehicle()
        if name is None:
            return
        self.confirm_push(name, self.gainset())

    def confirm_push(
        self,
        name: str,
        gs: dict,
        *,
        title: str = "",
        button: str = "",
        note: str = "",
        on_go: Callable[[], None] | None = None,
        action: str = "re-push",
    ) -> None:
        """The push confirmation (difference to the active set, the vehicle's checks); `on_go` runs
        on the confirming click (default: push `gs` from this tab). A stored set (`on_go` given: a
        revert, a re-push; `action` names it) designed for another model than the vehicle's has no
        Push button, which could only be refused `model`: the dialog offers the two ways out
        instead (panels/vehicle_model.py: redesign its weights on the vehicle's model, or restore
        the model it was designed for first, then `on_go`)."""
        active = self.link.active_gains(name, refresh=True)
        info = self.link.refresh_info(name) or self.link.info(name)  # fresh: its model may have changed
        model = self.model_section.check(gs, info)
        tm = self.link.feed(name).latest()
        armed = bool(tm.armed) if tm is not None else False
        own = on_go is None  # this tab's design, whose nonlinear preview the Tune tab shows
        if own:
            verdict = self.ctx.snapshot()[2].verdict
            warn = verdict_markdown(verdict)
        else:
            # A stored set has no preview of its own: judged here on this tab's parameters, once
            # the simulator is warm (the tab's live simulation exists from then on).
            warm = self.ctx.live() is not None
            verdict = stored_verdict(gs, self.ctx.design().params) if warm else None
            warn = stored_verdict_markdown(verdict, warm)
        stale = not own and model.matches is False
        gui = self.ctx.gui
        modal = gui.add_modal(title or f"Push gains to {name}?")
        with modal:
            if note:
                gui.add_markdown(note)
            text, k_table = diff_markdown(gs, active)
            gui.add_markdown(text)
            if k_table:
                gui.add_html(k_table)
            gui.add_markdown(checks_markdown(gs, info, armed, model))
            self.model_section.add_to_push_dialog(gui, modal, name, gs, info, model, own=own)
            if warn is not None:
                gui.add_markdown(warn)
            go = ack = None
            if stale:
                assert on_go is not None  # stale: a stored set, whose own on_go was given
                self.model_section.add_ways_out(gui, modal, name, gs, info, model, then=on_go, action=action)
            else:
                if verdict is not None and not verdict.fine:
                    ack = gui.add_checkbox("push anyway", False)
                go = gui.add_button(
                    button or f"Push {gs['id']} to {name}", color="red", disabled=ack is not None
                )
            cancel = gui.add_button("Cancel")
        self._modal = modal
        if go is not None:
            if ack is not None:
                box = ack
                box.on_update(lambda _e: setattr(go, "disabled", not box.value))

            @go.on_click
            def _(_e: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
                if ack is not None and not ack.value:
                    return
                modal.close()
                (on_go or (lambda: self.do_push(name, gs)))()

        @cancel.on_click
        def _(_e: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
            modal.close()

    def tab_label(self) -> str:
        return f"tab {self.ctx.client_id}"

    def audit_source(self) -> str:
        """Who sent a push or command, in the app's audit log (link/audit.py: "tab:<n>")."""
        return f"tab:{self.ctx.client_id}"

    def _expect_own(self, name: str, gs: dict) -> None:
        with self._lock:
            self._mine[(name, str(gs.get("id")))] = time.monotonic()

    def do_push(self, name: str, gs: dict, *, by: str | None = None) -> None:
        self._expect_own(name, gs)
        r = self.link.push(name, gs, by=by or self.tab_label(), source=self.audit_source())
        if r.status == "applied":
            self.notify(
                f"{name}: applied", f"GainSet {r.id} is active (previous {r.previous_id or '-'})", "green"
            )
        elif r.status == "rejected":
            self.notify(f"{name}: rejected ({r.code})", r.reason, "red")
        else:
            self.notify(f"{name}: unreachable", r.reason, "red")
        self.refresh_status()

    def _on_revert(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        name = self.need_vehicle()
        if name is None:
            return
        good = self.link.last_known_good(name)
        if good is None:
            self.notify(f"{name}: nothing to revert to", "this app has not replaced a set on it", "yellow")
            return
        self.confirm_push(
            name,
            good,
            title=f"Revert {name}?",
            button=f"Revert {name} to {good['id']}",
            note=f"Revert **{name}** to the set that was active before this app's last push.",
            on_go=lambda: self._do_revert(name, good),
            action="revert",
        )

    def _do_revert(self, name: str, good: dict) -> None:
        self._expect_own(name, good)
        r = self.link.revert(name, good, by=f"{self.tab_label()} (revert)", source=self.audit_source())
        if r.status == "applied":
            self.notify(f"{name}: reverted", f"GainSet {r.id} is active again", "green")
        else:
            self.notify(f"{name}: revert {r.status}", f"{r.code}: {r.reason}" if r.code else r.reason, "red")

    def _on_record(self, event: viser.GuiEvent[viser.GuiButtonGroupHandle]) -> None:

        name = self.need_vehicle()
        if name is None:
            return
        if event.target.value == "Start":
            with self._lock:
                if self._recording is not None:
                    return
                self._recording = self.link.start_recording(name)
            self.record_state.content = f"● recording {name} telemetry…"
            return
        with self._lock:
            rec, self._recording = self._recording, None
        if rec is None:
            self.notify("Not recording", "press Start first", "yellow")
            return
        self.link.stop_recording(rec)
        with open(rec.path, "rb") as f:
            data = f.read()
        # Keep the newest recording (only) so the Fit tab can identify the model from it.
        previous = self.ctx.values.recording.get()
        self.ctx.values.recording.set(rec.path)
        if previous and previous != rec.path and os.path.exists(previous):
            os.unlink(previous)
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(rec.started))
        # save_immediately: a real download, and its toast closes itself
        self.ctx.download(f"eagle-{rec.vehicle}-{stamp}.mcap", data, save_immediately=True)
        self.record_state.content = f"recorded {rec.recorder.messages} messages ({len(data)} bytes)"

    def recording(self) -> bool:
        """Whether this tab is recording a vehicle's telemetry now."""
        with self._lock:
            return self._recording is not None

    def close(self) -> None:
        self._stop.set()
        self.step.close()
        last = self.ctx.values.recording.get()
        self.ctx.values.recording.set(None)
        if last and os.path.exists(last):
            os.unlink(last)
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        with self._lock:
            rec, self._recording = self._recording, None
        if rec is not None:
            try:
                hub = self.hub
                if hub is not None:
                    hub.stop_recording(rec)
                else:
                    rec.recorder.close()
            finally:
                if os.path.exists(rec.path):
                    os.unlink(rec.path)
