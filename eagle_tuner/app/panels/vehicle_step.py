"""The Vehicle tab's "Step on the vehicle": the controls, the run (its own thread: a step takes
seconds), the overlay chart and the two metric tables (the analysis is panels/step.py)."""

from __future__ import annotations

import json
import threading
from typing import TYPE_CHECKING

import numpy as np

from ...link.tuner import CommandRejected, Unreachable
from ..plots import COLOURS, fit_range, series
from . import step as step_mod

if TYPE_CHECKING:
    import viser
    from viser.uplot import Scale

    from ...protocol.messages import Telemetry
    from .vehicle_host import VehicleHost


__all__ = ["StepSection"]


_s = series  # the page's one series style and palette (app/plots.py)


class StepSection:
    def __init__(self, panel: VehicleHost, gui: viser.GuiApi) -> None:
        self.panel = panel
        self._busy = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.result: step_mod.StepResult | None = None
        with gui.add_folder("Step on the vehicle", expand_by_default=True):
            self.axis = gui.add_dropdown("step axis", step_mod.AXES, initial_value="roll")
            self.size = gui.add_number(
                "step size (deg)", 10.0, step=0.5, hint="added to the current reference"
            )
            self.duration = gui.add_number(
                "step duration (s)", 1.5, step=0.1, hint="how long the stepped reference is held"
            )
            self.button = gui.add_button("Step on the vehicle")
            self.state = gui.add_markdown("")
            self.chart = gui.add_uplot(
                (np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)),
                (
                    _s("t from the step (s)", "#000"),
                    _s("reference", "#555", dash=(6, 4), width=1.0),
                    _s("measured", COLOURS[0]),
                    _s("predicted", COLOURS[2], dash=(2, 3)),
                ),
                title="step on the vehicle: angle (deg)",
                height=170,
                aspect=2.0,
                scales={"x": {"time": False, "range": (-0.3, 2.5)}},
            )
            self.table = gui.add_markdown("")
            self.download = gui.add_button("Download step record (.json)")
        self.button.on_click(self._on_step)
        self.download.on_click(self._on_download)

    # -- the run -------------------------------------------------------------------------------
    def _on_step(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        panel = self.panel
        name = panel.need_vehicle()
        hub = panel.hub
        if name is None or hub is None:  # need_vehicle said why
            return
        try:
            req = step_mod.StepRequest(str(self.axis.value), self.size.value, self.duration.value)
        except step_mod.StepError as e:
            panel.notify(f"{name}: step refused", str(e), "red")
            return
        tm = hub.feed(name).latest()
        reason = None
        if tm is None:
            reason = f"no telemetry from {name} yet: the step could not be measured"
        elif not tm.armed:
            reason = f"{name} is disarmed: a step needs the loop closed in flight; Arm it first"
        if reason is not None:
            panel.notify(f"{name}: step refused", reason, "red")
            self.state.content = f"**Step refused:** {reason}"
            return
        if not self._busy.acquire(blocking=False):
            panel.notify(f"{name}: step refused", "a step is already running on this tab", "yellow")
            return
        assert tm is not None  # refused above without telemetry
        self.state.content = f"⏳ stepping {name}: {req.axis} {req.size_deg:+g} deg for {req.duration_s:g} s…"
        self._thread = threading.Thread(
            target=self._run, args=(name, req, np.asarray(tm.q_ref, dtype=float)), daemon=True
        )
        self._thread.start()

    def _run(self, name: str, req: step_mod.StepRequest, q_base: np.ndarray) -> None:
        panel = self.panel
        hub = panel.hub
        assert hub is not None  # _on_step starts the run only with the link up
        feed = hub.feed(name)
        cap = step_mod.StepCapture()
        q_step = step_mod.stepped_reference(q_base, req.axis, req.size_deg)
        sent = False
        try:
            feed.attach(cap)
            if self._stop.wait(step_mod.PRE_S):
                return
            try:
                hub.command(name, "set_reference", q_ref=q_step)
                sent = True
                if self._stop.wait(req.duration_s):
                    return
                hub.command(name, "set_reference", q_ref=q_base)
                sent = False
            except CommandRejected as e:  # e.g. beyond the vehicle's tilt bound: its own reason
                self._refused(name, f"{e.code}: {e.reason}")
                return
            except (Unreachable, ValueError) as e:
                self._refused(name, str(e))
                return
            except Exception as e:  # e.g. the link closing under us: said, never a dead thread
                self._refused(name, f"{type(e).__name__}: {e}")
                return
            if self._stop.wait(step_mod.TAIL_S):
                return
        finally:
            feed.detach(cap)
            if sent:  # interrupted with the step applied: put the reference back
                try:
                    hub.command(name, "set_reference", q_ref=q_base)
                except Exception:
                    pass
            self._busy.release()
        try:
            self._finish(name, req, cap.samples(), q_step)
        except Exception as e:  # a bug in the analysis must not leave the page saying "stepping…"
            self.state.content = f"**Step not analysed:** {type(e).__name__}: {e}"

    def _refused(self, name: str, reason: str) -> None:
        self.panel.notify(f"{name}: step refused", reason, "red")
        self.state.content = f"**Step refused by {name}:** {reason}"

    def _finish(
        self, name: str, req: step_mod.StepRequest, samples: list[Telemetry], q_step: np.ndarray
    ) -> None:
        panel = self.panel
        hub = panel.hub
        assert hub is not None  # _on_step starts the run only with the link up
        info = hub.info(name)
        design = panel.ctx.design()
        fs = info.fs if info is not None else design.fs
        active = panel.active(name)
        try:
            r = step_mod.analyse(req, name, samples, q_step, params=design.params, active=active, fs=fs)
        except step_mod.StepError as e:
            self.state.content = f"**Step not measured:** {e}"
            panel.notify(f"{name}: step not measured", str(e), "red")
            return
        self.result = r
        pred = r.predicted_deg if r.predicted_deg is not None else np.full_like(r.t, np.nan)
        cols = [r.t, r.ref_deg, r.measured_deg, pred]
        y = fit_range(None, cols[1:], 1.0)
        scales: dict[str, Scale] = {"x": {"time": False, "range": (float(r.t[0]), float(r.t[-1]))}}
        if y is not None:
            scales["y"] = {"range": y}
        self.chart.scales = scales
        self.chart.data = tuple(np.ascontiguousarray(c, dtype=float) for c in cols)
        self.table.content = step_mod.metrics_markdown(r)
        self.state.content = f"step on {name} done: {len(samples)} samples recorded"
        panel.notify(
            f"{name}: step measured", f"{req.axis} {req.size_deg:+g} deg, {len(samples)} samples", "green"
        )

    def _on_download(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:

        r = self.result
        if r is None:
            self.panel.notify("No step yet", "press Step on the vehicle first", "yellow")
            return
        data = json.dumps(step_mod.as_json(r), indent=1).encode()
        self.panel.ctx.download(f"eagle-{r.vehicle}-step-{r.request.axis}.json", data)

    def close(self) -> None:
        self._stop.set()
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout=3.0)
