"""The "Vehicle" panel: alive vehicles and their state, arm/disarm/reference, Push with a
confirmation (diff + the vehicle's checks), revert, MCAP recording, and telemetry charts with the
model's prediction overlaid.

Network calls (push, info, commands) run on the pool thread of the click that asked for them;
they are bounded by their timeouts, and every outcome, including an unreachable vehicle, ends as
a notification, never as an exception in the server.
"""

from __future__ import annotations

import os
import tempfile
import threading
import time

import numpy as np

from ...core import gainset as gs_mod
from ...core import quaternion as quat
from ..linkhub import HISTORY_S
from ..plots import LIVE_POINTS, TimePlots
from .push import checks_markdown, diff_markdown, predict

__all__ = ["VehiclePanel"]

NONE = "(none)"
REFRESH_S = 0.25
PREDICT_S = 1.0


class VehiclePanel:
    def __init__(self, tab):
        self.tab = tab
        gui = tab.client.gui
        self.gui = gui
        self._lock = threading.Lock()
        self._recorder = None
        self.last_recording: str | None = None  # newest finished MCAP file, kept for the Fit tab
        self._modal = None
        self.link_state = gui.add_markdown("⏳ link starting…")
        self.select = gui.add_dropdown("vehicle", (NONE,), initial_value=NONE)
        self.select.on_update(lambda e: self.refresh_status())
        self.follow = gui.add_checkbox(
            "show it in the 3D scene", False, hint="pose the scene's quadcopter from this vehicle's telemetry"
        )
        self.status = gui.add_markdown("")
        self.arming = gui.add_button_group("motors", ("Arm", "Disarm"))
        self.arming.on_click(self._on_arming)
        self.commands = gui.add_button_group("reference", ("Send Fly reference", "Kick"))
        self.commands.on_click(self._on_command)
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
        self._prediction = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="eagle-vehicle-panel", daemon=True)
        self._thread.start()

    # -- helpers -----------------------------------------------------------------------------
    @property
    def hub(self):
        return self.tab.shared.link

    def vehicle(self) -> str | None:
        v = self.select.value
        return None if v == NONE else v

    def _notify(self, title: str, body: str, color: str | None = None) -> None:
        self.tab.client.add_notification(title, body, color=color, auto_close_seconds=8.0)

    def _need(self) -> str | None:
        name = self.vehicle()
        if self.hub is None or name is None:
            self._notify(
                "No vehicle", "select an alive vehicle first (the link may still be starting)", "yellow"
            )
            return None
        return name

    def gainset(self) -> dict:
        """The GainSet of this tab's current design, as Push would send it (so ids compare)."""
        meta = self.tab.session.current.meta
        return gs_mod.build(
            self.tab.session.design,
            preset=meta.name,
            author=meta.author or f"tab-{self.tab.client.client_id}",
            allow_in_flight=bool(self.allow.value),
        )

    def active(self, name: str) -> dict | None:
        """The vehicle's active set: from the link's cache, asked for once when a late joiner lacks it."""
        gs = self.hub.client.active_gains(name, refresh=False)
        return gs if gs is not None else self.hub.client.active_gains(name, refresh=True, timeout=0.5)

    def scene_source(self):
        if not self.follow.value or self.hub is None or self.vehicle() is None:
            return None
        tm = self.hub.feed(self.vehicle()).latest()
        if tm is None:
            return None
        d = self.tab.session.design.params.derived
        from ...core.params import MOTOR_MIX

        return np.asarray(tm.q), d.n_h + MOTOR_MIX @ np.asarray(tm.n_hat)

    # -- link events (Zenoh threads via the hub; quick) ----------------------------------------
    def on_ready(self, error) -> None:
        self.link_state.content = (
            "link up" if self.hub is not None else f"⚠️ link unavailable: {error or 'not started'}"
        )
        self._refresh_choices()

    def on_link_event(self, kind: str, name: str, data) -> None:
        if kind == "vehicles":
            self._refresh_choices()
        elif kind == "gains":
            self._notify(
                f"{name}: new active gains",
                f"GainSet {data.get('id')} (by {data.get('author') or '?'}, "
                f"preset {data.get('preset') or '?'})",
                "blue",
            )

    def _refresh_choices(self) -> None:
        if self.hub is None:
            return
        names = self.hub.vehicles()
        current = self.vehicle()
        self.select.options = (NONE, *names)
        if current is None and names:
            self.select.value = names[0]  # the first vehicle to appear is the one a new user wants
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
            f"telemetry {st.rate_hz:.0f} Hz, {st.received} received, gaps {st.lost}, latency p50 {lat}"
            + (f"\n\n**{st.identity_note}**" if st.identity_note else "")  # spoofing (link/identity.py)
        )

    def _loop(self) -> None:
        last_predict = 0.0
        while not self._stop.wait(REFRESH_S):
            try:
                name = self.vehicle()
                if self.hub is None or name is None:
                    self.status.content = "no vehicle selected"
                    continue
                self.refresh_status()
                h = self.hub.feed(name).snapshot()
                if len(h) < 2:
                    continue
                now = time.monotonic()
                if now - last_predict >= PREDICT_S:
                    last_predict = now
                    self._prediction = predict(self.tab.session.design.params, self.active(name), h)
                self._plot(h)
            except Exception:
                if self._stop.is_set():
                    return

    def _plot(self, h) -> None:
        from ...core.params import MOTOR_MIX

        t = np.array([tm.t for tm in h])
        q = np.array([tm.q for tm in h])
        qr = np.array([tm.q_ref for tm in h])
        n_h = self.tab.session.design.params.derived.n_h
        model = None
        pred = self._prediction
        if pred is not None:
            pt, pdeg = pred
            model = np.column_stack(
                [np.interp(t, pt, pdeg[:, j], left=np.nan, right=np.nan) for j in range(3)]
            )
        active = self.hub.client.active_gains(self.vehicle(), refresh=False)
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
    def _on_allow(self, event) -> None:
        self.allow_warning.content = (
            "⚠️ **allow in flight is on**: the vehicle may swap gains while flying "
            "(if its policy is `in_flight`). Stand clear and keep a hand on the kill switch."
            if self.allow.value
            else ""
        )

    def _on_arming(self, event) -> None:
        name = self._need()
        if name is None:
            return
        self._command(name, "arm" if event.target.value == "Arm" else "disarm")

    def _on_command(self, event) -> None:
        name = self._need()
        if name is None:
            return
        if event.target.value == "Kick":
            from ..live import KICK_SECONDS, KICK_TORQUE

            self._command(name, "kick", torque=KICK_TORQUE, duration=KICK_SECONDS)
        else:
            fly = self.tab.panels.get("Fly")
            self._command(name, "set_reference", q_ref=fly.q_ref if fly is not None else quat.IDENTITY)

    def _command(self, name: str, cmd: str, **kw) -> None:
        from ...link.tuner import CommandRejected, Unreachable

        try:
            getattr(self.hub.client, cmd)(name, **kw)
        except CommandRejected as e:
            self._notify(f"{name}: {cmd} rejected", f"{e.code}: {e.reason}", "red")
        except (Unreachable, ValueError) as e:
            self._notify(f"{name}: {cmd} failed", str(e), "red")
        else:
            self._notify(f"{name}: {cmd} done", "", "green")
        self.refresh_status()

    def _on_push(self, event) -> None:
        name = self._need()
        if name is None:
            return
        gs = self.gainset()
        active = self.hub.client.active_gains(name, refresh=True)
        info = self.hub.info(name)
        tm = self.hub.feed(name).latest()
        armed = bool(tm.armed) if tm is not None else False
        modal = self.tab.client.gui.add_modal(f"Push gains to {name}?")
        with modal:
            self.tab.client.gui.add_markdown(diff_markdown(gs, active))
            self.tab.client.gui.add_markdown(checks_markdown(gs, info, armed))
            go = self.tab.client.gui.add_button(f"Push {gs['id']} to {name}", color="red")
            cancel = self.tab.client.gui.add_button("Cancel")
        self._modal = modal

        @go.on_click
        def _(_e) -> None:
            modal.close()
            self._do_push(name, gs)

        @cancel.on_click
        def _(_e) -> None:
            modal.close()

    def _do_push(self, name: str, gs: dict) -> None:
        r = self.hub.client.push(name, gs, timeout=2.0, retries=2)
        if r.status == "applied":
            self._notify(
                f"{name}: applied", f"GainSet {r.id} is active (previous {r.previous_id or '-'})", "green"
            )
        elif r.status == "rejected":
            self._notify(f"{name}: rejected ({r.code})", r.reason, "red")
        else:
            self._notify(f"{name}: unreachable", r.reason, "red")
        self.refresh_status()

    def _on_revert(self, event) -> None:
        name = self._need()
        if name is None:
            return
        r = self.hub.client.revert(name, timeout=2.0)
        if r.status == "applied":
            self._notify(f"{name}: reverted", f"GainSet {r.id} is active again", "green")
        else:
            self._notify(f"{name}: revert {r.status}", f"{r.code}: {r.reason}" if r.code else r.reason, "red")

    def _on_record(self, event) -> None:
        name = self._need()
        if name is None:
            return
        feed = self.hub.feed(name)
        if event.target.value == "Start":
            if self._recorder is not None:
                return
            from ...link import Recorder

            fd, path = tempfile.mkstemp(prefix=f"eagle-{name}-", suffix=".mcap")
            os.close(fd)
            rec = Recorder(path, prefix=self.hub.client.prefix, metadata={"vehicle": name})
            active = self.hub.client.active_gains(name, refresh=False)
            if active:
                rec.write_gains(name, active)
            self._recorder = (rec, path, name, time.time())
            with feed.lock:
                feed.recorders.add(rec)
            self.record_state.content = f"● recording {name} telemetry…"
            return
        if self._recorder is None:
            self._notify("Not recording", "press Start first", "yellow")
            return
        rec, path, rname, t0 = self._recorder
        self._recorder = None
        with self.hub.feed(rname).lock:
            self.hub.feed(rname).recorders.discard(rec)
        rec.close()
        with open(path, "rb") as f:
            data = f.read()
        # Keep the newest recording (only) so the Fit tab can identify the model from it.
        previous, self.last_recording = self.last_recording, path
        if previous and previous != path and os.path.exists(previous):
            os.unlink(previous)
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(t0))
        self.tab.client.send_file_download(f"eagle-{rname}-{stamp}.mcap", data)
        self.record_state.content = f"recorded {rec.messages} messages ({len(data)} bytes)"

    def close(self) -> None:
        self._stop.set()
        if self.last_recording and os.path.exists(self.last_recording):
            os.unlink(self.last_recording)
        self.last_recording = None
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        if self._recorder is not None:
            rec, path, name, _ = self._recorder
            self._recorder = None
            try:
                rec.close()
            finally:
                if os.path.exists(path):
                    os.unlink(path)
