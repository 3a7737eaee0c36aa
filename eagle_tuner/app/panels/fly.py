"""The "Fly" panel: reference attitude (sliders in degrees and the scene's rotation gizmo), kick,
restart, and the live charts; owns the tab's scene and its render loop (AppOptions.scene_fps, default 30; charts at 5 Hz).

What the scene shows: the tab's own live simulation, always (these charts are of it); when the
Vehicle tab's "show it in the 3D scene" is on, also that vehicle's measured attitude as a second,
labelled quadcopter beside it (`scene.VehicleQuad`), and this panel says which is which. Before,
the vehicle silently took the simulation's place while these charts kept showing the simulation.
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING

import numpy as np

from ...core import quaternion as quat
from ...core.params import MOTOR_MIX
from .. import frame_cap
from ..live import HISTORY_S
from ..plots import LIVE_POINTS, TimePlots
from ..scene import QuadScene
from .context import PanelContext, PanelHooks, Replay
from .kick import KICK_SECONDS, KICK_TORQUE

if TYPE_CHECKING:
    import numpy.typing as npt
    import viser

__all__ = ["FlyPanel"]

PLOT_HZ = 5.0


class FlyPanel(PanelHooks):
    def __init__(self, ctx: PanelContext):
        self.ctx = ctx
        gui = ctx.gui
        self._lock = threading.RLock()  # re-entered if a gizmo update fires while the reference is set
        self.frames = 0  #: scene updates sent
        self.skipped = 0  #: ticks without an update because the page was behind (app/pacing.py)
        self.scene = QuadScene(ctx.scene, on_gizmo=self._on_gizmo)
        self.state = gui.add_markdown("⏳ warming up the simulator…")
        self.legend = gui.add_markdown("")
        self._shown_vehicle: str | None = None
        self.sliders = [
            gui.add_slider(f"{name} ref (deg)", min=-lim, max=lim, step=0.5, initial_value=0.0)
            for name, lim in (("roll", 45.0), ("pitch", 45.0), ("yaw", 180.0))
        ]
        for s in self.sliders:
            s.on_update(self._on_slider)
        row = gui.add_button_group("actions", ("Kick", "Level", "Restart sim"))
        row.on_click(self._on_action)
        self.actions = row
        # A browser without a GPU renders every pose change in software (~50-100 ms a frame here):
        # the user can trade animation smoothness for a snappier panel.
        fps = ctx.options.scene_fps
        choices: tuple[str, ...] = ("0", "5", "10", "20", "30", "60")
        self.rate = gui.add_dropdown(
            "scene updates (Hz)",
            choices if f"{fps:g}" in choices else choices + (f"{fps:g}",),
            initial_value=f"{fps:g}",
            hint="0 pauses the 3D view; lower it on a slow browser",
        )
        self._fps = float(fps)
        self.rate.on_update(self._on_rate)
        cap = ctx.options.frame_cap
        choices = (
            frame_cap.CAP_CHOICES
            if str(cap) in frame_cap.CAP_CHOICES
            else frame_cap.CAP_CHOICES + (str(cap),)
        )
        self.cap = gui.add_dropdown(
            "3D frame cap (fps)",
            choices,
            initial_value=str(cap),
            hint="auto: 30 fps only where WebGL runs without a GPU (web_assets/frame_cap.js)",
        )
        self.cap.on_update(self._on_cap)
        frame_cap.install(ctx.client, cap)
        self.plots = TimePlots(
            gui, "Live sim", window=HISTORY_S, relative=True, height=150, points=LIVE_POINTS
        )
        self._replaying = False  # the Review panel's replay has the 3D view (ctx.values.replay)
        ctx.values.replay.watch(self._on_replay)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="eagle-render", daemon=True)
        self._thread.start()

    # -- reference ---------------------------------------------------------------------------
    @property
    def q_ref(self) -> np.ndarray:
        """The reference attitude (w, x, y, z) the tab's simulation flies (and the Vehicle tab sends)."""
        return self.ctx.values.reference.get()

    def _rpy_deg(self) -> np.ndarray:
        return np.array([float(s.value) for s in self.sliders])

    def set_reference_rpy(self, rpy_deg: npt.ArrayLike | None = None, *, from_gizmo: bool = False) -> None:
        """Fly `rpy_deg` (deg), or what the three sliders show now (read under the lock: see
        Tab._on_field; callbacks of one burst run in any order)."""
        with self._lock:
            if rpy_deg is None:
                rpy_deg = self._rpy_deg()
            q = quat.from_rpy(*np.radians(rpy_deg))
            self.ctx.values.reference.set(q)
            self.scene.set_reference(q, move_gizmo=not from_gizmo)
            live = self.ctx.live()
            if live is not None:
                live.set_reference(q)

    def _on_slider(self, event: viser.GuiEvent[viser.GuiSliderHandle[float]]) -> None:
        if event.client is None:
            return
        self.set_reference_rpy()

    def _on_gizmo(self, event: viser.TransformControlsEvent) -> None:
        with self._lock:  # the gizmo's newest pose, as for the sliders
            rpy = np.degrees(quat.to_rpy(np.asarray(event.target.wxyz)))
            rpy = np.clip(rpy, [-45.0, -45.0, -180.0], [45.0, 45.0, 180.0])
            for s, v in zip(self.sliders, rpy):
                # programmatic: _on_slider ignores it
                s.value = float(round(v * 2.0) / 2.0)  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
            self.set_reference_rpy(rpy, from_gizmo=True)

    def _on_action(self, event: viser.GuiEvent[viser.GuiButtonGroupHandle]) -> None:
        live = self.ctx.live()
        which = event.target.value
        if which == "Level":
            for s in self.sliders:
                s.value = 0.0  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
            self.set_reference_rpy(np.zeros(3))
        elif live is None:
            self.ctx.notify("Not ready", "the simulator is still warming up", seconds=3.0)
        elif which == "Kick":
            live.kick(KICK_TORQUE, KICK_SECONDS)  # the Vehicle tab's default kick, within a vehicle's limit
        elif which == "Restart sim":
            live.reset()

    def _on_rate(self, event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
        try:
            self._fps = max(0.0, min(60.0, float(event.target.value)))
        except (TypeError, ValueError):
            pass  # not one of the choices: keep the current rate

    def _on_cap(self, event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
        if event.client is None:
            return
        try:
            mode = frame_cap.parse_cap(event.target.value)
        except ValueError as e:  # not one of the choices (a hand-made message): keep the current cap
            self.ctx.notify("Frame cap refused", str(e), "red", seconds=6.0)
            return
        frame_cap.set_cap(self.ctx.client, mode)

    def on_ready(self, error: str | None) -> None:
        self.state.content = (
            f"**live simulation** at {self.ctx.design().fs:g} Hz (your gains; drag the gizmo or the sliders)"
            if error is None
            else f"⚠️ live simulation unavailable: {error}"
        )

    def _on_replay(self, replay: Replay | None) -> None:
        """The Review panel moved its replay (on its thread, inside its batch): the pose and the
        recorded reference's ghost are drawn at once, so a scrub's answer carries them; the gizmo
        (it sets this panel's reference, not the replay's) is hidden while the replay has the view."""
        if replay is None:
            if self._replaying:
                self._replaying = False
                self.scene.gizmo.visible = True
                self.scene.set_reference(self.q_ref, move_gizmo=False)
            return
        if not self._replaying:
            self._replaying = True
            self.scene.gizmo.visible = False
        self.scene.root.wxyz = replay.q
        self.scene.ghost.wxyz = replay.q_ref

    # -- render loop -------------------------------------------------------------------------
    def _loop(self) -> None:
        last_plot = 0.0
        last = time.perf_counter()
        dt_skipped = 0.0
        while True:
            period = 1.0 / self._fps if self._fps > 0 else 0.2
            if self._stop.wait(max(0.0, period - (time.perf_counter() - last))):
                return
            now = time.perf_counter()
            dt, last = dt_skipped + now - last, now
            dt_skipped = 0.0
            try:
                if self.ctx.scene_held():
                    continue  # a Tune edit's answer is on its way to the browser (tab.SCENE_HOLD_S)
                pacer = self.ctx.pacer
                if pacer is not None and not pacer.ready():
                    # The page has not painted what it was sent (app/pacing.py): skip this tick's
                    # update, a newer pose follows; the props turn by the time that passed.
                    self.skipped += 1
                    dt_skipped = dt
                    continue
                try:
                    if self._fps > 0:
                        self._frame(dt)
                    if now - last_plot >= 1.0 / PLOT_HZ:
                        last_plot = now
                        self._plots()
                finally:
                    if pacer is not None:
                        pacer.mark()  # behind the update (a token alone when there was none)
            except Exception:  # a closing websocket must not kill the loop before stop() is seen
                if self._stop.is_set():
                    return
                time.sleep(0.2)

    def _frame(self, dt: float) -> bool:
        """Move the scene by one tick; whether anything was sent."""
        src = self.ctx.scene_source()
        vsrc = self._vehicle_source()
        name = vsrc[0] if vsrc is not None else None
        if name != self._shown_vehicle:
            self._shown_vehicle = name
            self.scene.show_vehicle(name)
            self.legend.content = (
                ""
                if name is None
                else f"**3D view:** the centre quadcopter is **your simulation** (these charts); the "
                f"one to its right, labelled, is **{name}** from its telemetry (the Vehicle tab's charts)."
            )
        if src is None and vsrc is None:
            return False
        with self.ctx.atomic():  # bodies and props move together
            if src is not None:
                self.scene.update(src[0], src[1], dt)
            if vsrc is not None and self.scene.vehicle is not None:
                self.scene.vehicle.update(vsrc[1], vsrc[2], dt)
        self.frames += 1
        return True

    def _vehicle_source(self) -> tuple[str, np.ndarray, np.ndarray] | None:
        """(name, q, motor speeds rps) of the vehicle the Vehicle tab shows in the scene, from its
        newest telemetry; None when none is shown or it has not sent any."""
        name = self.ctx.values.followed.get()
        hub = self.ctx.hub()
        if name is None or hub is None:
            return None
        tm = hub.feed(name).latest()
        if tm is None:
            return None
        n_h = self.ctx.design().params.derived.n_h
        return name, np.asarray(tm.q), n_h + MOTOR_MIX @ np.asarray(tm.n_hat)

    def _plots(self) -> bool:
        """Redraw the live charts; whether anything was sent."""
        live = self.ctx.live()
        if live is None:
            return False
        h = live.history()
        if len(h) < 2:
            return False
        t = np.array([s.t for s in h])
        q = np.array([s.q for s in h])
        qr = np.array([s.q_ref for s in h])
        self.plots.update(
            t,
            np.degrees(quat.to_rpy(q)),
            np.degrees(quat.to_rpy(qr)),
            np.array([s.omega for s in h]),
            np.array([s.motor_speeds for s in h]),
            np.array([s.u for s in h]),
            self.ctx.design().u_max,
        )
        return True

    def close(self) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
