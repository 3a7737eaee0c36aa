"""The "Review" panel: replay a recorded flight, scrub it, and ask what this tab's design would have done.

Sources: the newest recording made on the page (the Vehicle tab's "Record MCAP", as the Fit tab
uses it), an uploaded `.mcap` or original EAGLE `.dat` log (at most `MAX_UPLOAD_BYTES`; read by
eagle_tuner.review on the panel's own thread, never on viser's pool; a bad file shows one line and
the open recording stays), or the live telemetry of the Vehicle tab's vehicle while it grows
(`review_data.LiveBuffer` on the link's feed; "Jump to live" follows the newest sample again).

Timeline: play/pause, speed 0.25x-4x, a time slider (scrub), the flights (armed stretches) as a
list that limits the timeline to one flight. Charts (app/review_plots.py) show a window around the
cursor. The 3D view: while "show in the 3D view" is ticked the tab's quadcopter flies the recorded
attitude and the green ghost shows the recorded reference: the panel publishes the pose at its
cursor as the tab's `values.replay` (panels/context.py; the Fly panel, which owns the scene, draws
it inside this panel's batch, and Tab.scene_source gives it to the Fly tab's render loop);
otherwise it flies the tab's live simulation, and a vehicle the Vehicle tab follows
(`values.followed`) has its own quadcopter beside it. The panel says which source the view shows.

Built like every panel from the tab's `PanelContext` (panels/context.py), never from the tab: the
newest recording is `values.recording`, the Vehicle tab's vehicle `values.selected`, the design
comes from `ctx.snapshot()`, the link from `ctx.hub()`.

"Compare flights · step response" (app/review_compare.py): the flight shown added to a comparison
on one time base with one table of gains and metrics, and its step response estimated from the
flight beside this tab's design (review.compare, review.step).

Threading: every change (scrub, play tick, a load finishing) runs under `self._lock`; a scrub reads
the slider's value under it (viser runs a burst's callbacks in any order, as in Tab._on_field) and
answers at once: charts, time line, pose and ghost, then a flush. One playback thread advances the
cursor at PLAY_HZ (charts at CHART_HZ) while playing or following live.
"""

from __future__ import annotations

import math
import os
import threading
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from ...core.params import MOTOR_MIX
from .. import review_whatif
from .._job import BackgroundJob
from .._viser_private import element_id
from ..review_compare import CompareSection
from ..review_data import LiveBuffer, Track
from ..review_plots import ReviewCharts
from ..review_whatif import PageWhatIf
from .context import PanelContext, PanelHooks, Replay, returns_none

if TYPE_CHECKING:
    import viser

    from ...core.design import Design
    from ...core.presets import Preset
    from ...review.flight import FlightLog
    from ..linkhub import Feed

__all__ = ["ReviewPanel", "MAX_UPLOAD_BYTES", "SPEEDS", "WINDOWS_S"]

#: Uploads larger than this are refused before they are parsed (a 6-minute EAGLE log is 2.6 MB; a
#: 10-minute MCAP of 238 Hz telemetry is about 60 MB).
MAX_UPLOAD_BYTES = 64 * 1024 * 1024
SPEEDS = ("0.25x", "0.5x", "1x", "2x", "4x")
WINDOWS_S = ("2", "5", "10", "20", "60")
PLAY_HZ = 30.0
CHART_HZ = 10.0  #: chart updates per second while playing
SCRUB_CHART_HZ = 30.0  #: at most this many chart updates per second during a drag
#: How often a live track is rebuilt from the buffer (timeline end, flights): following the newest
#: sample, and scrubbed back (where only the timeline's end moves).
LIVE_REFRESH_S = (0.2, 1.0)
LIVE_SLIDER_S = 1.0  #: while following live, the slider (end and value) moves this often
WHOLE = "whole recording"
NONE = "(nothing open)"


def _fmt_span(a: float, b: float) -> str:
    return f"{a:.1f}-{b:.1f} s ({b - a:.1f} s)"


class ReviewPanel(PanelHooks):
    def __init__(self, ctx: PanelContext):
        self.ctx = ctx
        gui = ctx.gui
        self.gui = gui
        self._lock = threading.RLock()
        self._job = BackgroundJob("review-panel", on_error=self._job_failed)
        self.track: Track | None = None
        self.flight: int | None = None  # index into track.flights, None = whole recording
        self.cursor = 0.0
        self.playing = False
        self.live: LiveBuffer | None = None
        self._live_feed: Feed | None = None
        self.following = False  # live: the cursor stays on the newest sample
        self.whatif: PageWhatIf | None = None  # the last what-if result for this track and flight
        self.error: str | None = None
        self.answers = 0  # scrubs answered (tests, benchmark)
        self._charts_at = 0.0  # perf_counter time of the last scrub's chart update
        self._slider_at = 0.0  # perf_counter time the live slider was last moved
        self._trailing: threading.Timer | None = None  # a drag's last chart update, pending

        self.source = gui.add_markdown("**no recording open**: open one below")
        with gui.add_folder("Open a recording"):
            self.open_latest = gui.add_button("Open newest recording (Vehicle tab)")
            self.upload = gui.add_upload_button(
                "Open a .mcap or .dat file",
                mime_type="*/*",
                hint=f"an MCAP recording or an original EAGLE log, at most {MAX_UPLOAD_BYTES // 2**20} MB",
            )
            self.live_button = gui.add_button_group("live telemetry", ("Review live", "Jump to live"))
        self.flights = gui.add_dropdown("flight", (NONE,), initial_value=NONE)
        self.time_label = gui.add_markdown("t = - s")
        self.slider = gui.add_slider(
            "time (s)", min=0.0, max=1.0, step=0.01, initial_value=0.0, disabled=True
        )
        self.play = gui.add_button_group("playback", ("▶ Play", "Pause"))
        self.speed = gui.add_dropdown("speed", SPEEDS, initial_value="1x")
        self.window = gui.add_dropdown("chart window (s)", WINDOWS_S, initial_value="10")
        self.show3d = gui.add_checkbox(
            "show in the 3D view", False, hint="the quadcopter flies the recorded attitude; ghost = reference"
        )
        self.scene_state = gui.add_markdown("")
        self.whatif_button = gui.add_button(
            "What if: fly this tab's design on these references", disabled=True
        )
        self.whatif_state = gui.add_markdown("")
        self.metrics = gui.add_markdown("")
        self.trim = gui.add_markdown("")  # the flight's tracking bias and hover trim (review.trim)
        self.charts = ReviewCharts(gui, half_s=float(self.window.value) / 2.0, height=150)
        # flights side by side and the step response from a flight (app/review_compare.py)
        self.compare = CompareSection(self)

        self.open_latest.on_click(returns_none(lambda _e: self.open_latest_recording()))
        self.upload.on_upload(
            returns_none(lambda e: self.open_bytes(e.target.value.name, e.target.value.content))
        )
        self.live_button.on_click(self._on_live)
        self.flights.on_update(self._on_flight)
        self.slider.on_update(self._on_scrub)
        self.play.on_click(self._on_play)
        self.window.on_update(self._on_window)
        self.show3d.on_update(self._on_show3d)
        self.whatif_button.on_click(returns_none(lambda _e: self.start_whatif()))
        self._followed_seen = ctx.values.followed.get()
        ctx.values.followed.watch(self._on_vehicle_follow)
        self._show_scene_state()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="eagle-review", daemon=True)
        self._thread.start()

    # -- opening ---------------------------------------------------------------------------------
    def _notify(self, title: str, body: str, color: str | None = None) -> None:
        self.ctx.notify(title, body, color)

    def open_latest_recording(self) -> bool:
        path = self.ctx.values.recording.get()
        if not path or not os.path.exists(path):
            self._refuse("no recording yet", "record telemetry in the Vehicle tab first (Start, then Stop)")
            return False
        return self._start_load(path, os.path.basename(path))

    def open_bytes(self, name: str, content: bytes) -> bool:
        """Open an upload: refused (one line, nothing changed) if too large or not .mcap/.dat."""
        size = len(content)
        if size > MAX_UPLOAD_BYTES:
            self._refuse(
                f"cannot open {name}",
                f"size = {size} bytes: expected at most {MAX_UPLOAD_BYTES} bytes ({MAX_UPLOAD_BYTES // 2**20} MB)",
            )
            return False
        if not name.lower().endswith((".mcap", ".dat")):
            self._refuse(f"cannot open {name}", f"file name = {name!r}: expected a .mcap or .dat file")
            return False
        return self._start_load(bytes(content), name)

    def _refuse(self, title: str, message: str) -> None:
        self.error = f"{title}: {message}"
        self.whatif_state.content = ""
        self.source.content = f"**{title}:** {message}" + (
            f"\n\nstill open: **{self.track.name}**" if self.track else ""
        )
        self._notify(title.capitalize(), message, "red")

    def _start_load(self, src: str | bytes, name: str) -> bool:
        with self._lock:
            if self._job.running:
                self._notify("Busy", "still opening the previous file", "yellow")
                return False
            self.source.content = f"opening `{name}`…"
            self._job.start(self._load, src, name)
            return True

    def _load(self, src: str | bytes, name: str) -> None:
        # lazy: eagle_tuner.review costs ~0.5 s after the app's first tab (-X importtime, 2026-12-15),
        # paid by the tab that first opens a file, on its job thread, not by every page
        from ...review import FlightError, load, load_mcap

        try:
            # By the name for .mcap (a damaged recording then says "an MCAP file", not "208-byte
            # records"); otherwise by the content, so an imported log renamed .dat still opens.
            is_mcap = (src if isinstance(src, str) else name).lower().endswith(".mcap")
            flight = load_mcap(src) if is_mcap else load(src)
            track = Track.from_flight(flight, name)
        except (FlightError, ValueError) as e:
            self._refuse(f"cannot open {name}", str(e))
            return
        except Exception as e:  # noqa: BLE001 - anything else is shown too, the tab goes on
            self._refuse(f"cannot open {name}", f"{type(e).__name__}: {e}")
            return
        with self._lock:
            previous = self.track
            try:
                self._detach_live()
                self.error = None
                self._set_track(track, summary=_summary(flight))
            except Exception as e:  # noqa: BLE001 - showing it failed: say so, keep what was open
                self.track = previous
                if previous is not None:
                    self._set_track(previous, keep_cursor=True)
                self._refuse(f"cannot show {name}", f"{type(e).__name__}: {e}")
                return
        self.ctx.client.flush()

    def _job_failed(self, e: Exception) -> None:
        """What a load or a what-if raised that nobody expected: one line on the page."""
        with self._lock:
            self.whatif_state.content = ""
            self._refuse("review failed", f"{type(e).__name__}: {e}")

    def _set_track(self, track: Track, *, summary: str = "", keep_cursor: bool = False) -> None:
        """Show `track` (under the lock): flights list, timeline, charts, 3D."""
        self.track = track
        self.whatif = None
        self.metrics.content = ""
        self.whatif_state.content = ""
        names = [WHOLE + " " + _fmt_span(float(track.t[0]), float(track.t[-1]))]
        names += [
            f"flight {i + 1}: {_fmt_span(float(track.t[a]), float(track.t[b - 1]))}"
            for i, (a, b) in enumerate(track.flights)
        ]
        self._flight_names = names
        self.flights.options = tuple(names)
        # The first flight when there is one: the ground time before it is rarely what one reviews.
        self.flight = 0 if track.flights and not keep_cursor else None
        self.flights.value = names[0 if self.flight is None else 1]  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
        self.source.content = (
            f"**{track.name}**: {len(track)} samples, {_fmt_span(float(track.t[0]), float(track.t[-1]))}, "
            f"{len(track.flights)} flight(s)" + (f"; {summary}" if summary else "")
        )
        self.whatif_button.disabled = False
        self.slider.disabled = False
        self._apply_span(keep_cursor=keep_cursor)
        if not self.show3d.value:
            # programmatic: the handler ignores it
            self.show3d.value = True  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
            self._on_show3d_changed(True)

    def _apply_span(self, *, keep_cursor: bool = False) -> None:
        tr = self.track
        if tr is None:
            return
        a, b = _slider_range(*tr.span(self.flight))
        # Order matters: widen before narrowing so the slider's value always lies in its range.
        self.slider.min = min(self.slider.min, a)
        self.slider.max = max(self.slider.max, b)
        if not keep_cursor or not (a <= self.cursor <= b):
            self.cursor = a
        self.slider.value = round(self.cursor, 2)  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
        self.slider.min, self.slider.max = a, b
        span = (0, len(tr)) if self.flight is None else tr.flights[self.flight]
        self.charts.set_track(tr, span, self._whatif_columns())
        self._show_trim()
        self._render()

    def _show_trim(self) -> None:
        """The selected flight's bias and trim (under the lock); a live or whole recording says how."""
        tr = self.track
        if tr is None or self.live is not None or tr.source is None:
            self.trim.content = ""
            return
        if self.flight is None:
            self.trim.content = "bias and trim: pick a flight" if tr.flights else ""
            return
        a, b = tr.flights[self.flight]
        log: Any = tr.source  # the review.FlightLog the track was made from (Track.from_flight)
        try:
            self.trim.content = review_whatif.trim_markdown(log.slice(a, b), self.ctx.design().params)
        except (ValueError, IndexError) as e:  # a flight too short for its statistics: said, not raised
            self.trim.content = f"bias and trim: cannot, because {e}"

    # -- live ------------------------------------------------------------------------------------
    def _on_live(self, event: viser.GuiEvent[viser.GuiButtonGroupHandle]) -> None:
        if event.target.value == "Review live":
            self.start_live()
        else:
            self.jump_to_live()

    def start_live(self) -> bool:
        name = self.ctx.values.selected.get()
        hub = self.ctx.hub()
        if hub is None or name is None:
            self._refuse("no vehicle", "select an alive vehicle in the Vehicle tab first")
            return False
        with self._lock:
            self._detach_live()
            buf = LiveBuffer(name, fs=self.ctx.design().fs)
            feed = hub.feed(name)
            feed.attach(buf, history=True)  # from the last few seconds the page already has
            self.live, self._live_feed = buf, feed
            self.following = True
            self.track = None
            self._publish_replay()
            self.source.content = f"**live: {name}**: waiting for telemetry…"
        self._wake.set()
        return True

    def jump_to_live(self) -> None:
        with self._lock:
            if self.live is None:
                self._notify("Not live", "press “Review live” first", "yellow")
                return
            self.following = True
            self.flight = None
        self._wake.set()

    def _detach_live(self) -> None:
        feed, self._live_feed = self._live_feed, None
        buf, self.live = self.live, None
        self.following = False
        if feed is not None and buf is not None:
            feed.detach(buf)

    def _refresh_live(self) -> None:
        """Rebuild the live track from the buffer (timeline end grows); follow the newest if asked."""
        buf = self.live
        if buf is None:
            return
        track = buf.track()
        if track is None:
            return
        first = self.track is None
        self.track = track
        if first:
            self._set_track(track, summary="growing", keep_cursor=True)
            self.flight = None
            self.flights.value = self._flight_names[0]  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
        names = [WHOLE + " " + _fmt_span(float(track.t[0]), float(track.t[-1]))]
        names += [
            f"flight {i + 1}: {_fmt_span(float(track.t[a]), float(track.t[b - 1]))}"
            for i, (a, b) in enumerate(track.flights)
        ]
        if names != self._flight_names:
            self._flight_names = names
            self.flights.options = tuple(names)
            self.flights.value = names[0 if self.flight is None else min(self.flight + 1, len(names) - 1)]  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
        a, b = _slider_range(*track.span(self.flight))
        self.source.content = (
            f"**live: {buf.vehicle}** ({'following the newest sample' if self.following else 'scrubbed back'}): "
            f"{len(track)} samples, {_fmt_span(float(track.t[0]), float(track.t[-1]))}, "
            f"{len(track.flights)} flight(s)" + (f"; oldest {buf.dropped} dropped" if buf.dropped else "")
        )
        if self.following:
            self.cursor = b
        now = time.perf_counter()
        if first or not self.following or now - self._slider_at >= LIVE_SLIDER_S:
            # Each update redraws the slider's box: while following, seldom, so that a time being
            # typed into it is not overwritten before it is sent.
            self._slider_at = now
            self.slider.max = b
            self.slider.min = a
            self.slider.value = round(min(max(self.cursor, a), b), 2)  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
        span = (0, len(track)) if self.flight is None else track.flights[self.flight]
        self.charts.set_track(track, span, self._whatif_columns())

    # -- timeline ---------------------------------------------------------------------------------
    def _on_flight(self, event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
        if event.client is None:
            return
        with self._lock:
            if self.track is None:
                return
            try:
                k = self._flight_names.index(event.target.value)
            except ValueError:
                return
            self.flight = None if k == 0 else k - 1
            self.following = False
            self.whatif = None
            self.metrics.content = ""
            self.whatif_state.content = ""
            self._apply_span()
        self.ctx.client.flush()

    def _on_scrub(self, event: viser.GuiEvent[viser.GuiSliderHandle[float]]) -> None:
        if event.client is None:
            return  # set from Python (playback): not a scrub
        with self._lock:
            if self.track is None:
                return
            value = float(self.slider.value)  # the newest value (see the module doc)
            if value == self.cursor:
                return  # a drag's burst: an earlier callback already answered this value
            self.cursor = value
            self.following = False
            # A drag sends a value per pointer move: the time line and the pose answer each one, the
            # charts (five uPlot redraws) at most SCRUB_CHART_HZ, the last one always.
            now = time.perf_counter()
            charts = now - self._charts_at >= 1.0 / SCRUB_CHART_HZ
            if charts:
                self._charts_at = now
            else:
                self._trailing_charts(1.0 / SCRUB_CHART_HZ - (now - self._charts_at))
            self._render(charts=charts)
            self.answers += 1
        self.ctx.client.flush()

    def _trailing_charts(self, delay: float) -> None:
        if self._trailing is not None:
            return  # one is pending: it draws the newest cursor when it fires

        def fire() -> None:
            with self._lock:
                self._trailing = None
                if self._stop.is_set() or self.track is None:
                    return
                self._charts_at = time.perf_counter()
                self.charts.show(self.cursor)
            self.ctx.client.flush()

        self._trailing = threading.Timer(max(0.0, delay), fire)
        self._trailing.daemon = True
        self._trailing.start()

    def seek(self, t: float) -> None:
        """Move the cursor to t (s) as a scrub does (tests)."""
        with self._lock:
            if self.track is None:
                return
            a, b = self.track.span(self.flight)
            self.cursor = min(max(float(t), a), b)
            self.following = False
            self.slider.value = round(self.cursor, 2)  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
            self._render()

    def _on_play(self, event: viser.GuiEvent[viser.GuiButtonGroupHandle]) -> None:
        with self._lock:
            self.playing = event.target.value.endswith("Play") and self.track is not None
            if self.playing and self.track is not None:
                a, b = self.track.span(self.flight)
                if self.cursor >= b - 1e-6:
                    self.cursor = a  # played to the end: again from the start
                self.following = False
            self._publish_replay()  # the props spin while playing only
        self._wake.set()

    def _speed(self) -> float:
        try:
            return float(str(self.speed.value).rstrip("x"))
        except ValueError:
            return 1.0

    def _on_window(self, event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
        try:
            half = float(event.target.value) / 2.0
        except (TypeError, ValueError):
            return
        with self._lock:
            self.charts.set_half_window(half)
            self._render()

    # -- 3D ----------------------------------------------------------------------------------------
    def drives_scene(self) -> bool:
        return bool(self.show3d.value) and self.track is not None

    def scene_source(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(q, motor speeds rps) at the cursor while the replay has the 3D view, else None."""
        replay = self.ctx.values.replay.get()
        return None if replay is None else (replay.q, replay.motor_rps)

    def _publish_replay(self) -> None:
        """The pose at the cursor as the tab's `values.replay` (under the lock), None while the
        replay does not have the 3D view; the Fly panel draws it at once (in this batch)."""
        tr = self.track
        replay = None
        if tr is not None and self.show3d.value:
            i = tr.index_at(self.cursor)
            replay = Replay(tr.q[i], self._motor_rps(tr, i), tr.q_ref[i])
        self.ctx.values.replay.set(replay)

    def _motor_rps(self, tr: Track, i: int) -> np.ndarray:
        """Absolute motor speeds (rps) for the props' spin: hover speed + the observer's n_hat mixed
        to the four motors (as the Vehicle tab does); zero on the ground, and while the replay stands
        still: time is stopped, and a static scene is not re-rendered, so a scrub's answer does not
        wait behind software-rendered frames (benchmarks/bench_review_page.py)."""
        if not tr.armed[i] or not (self.playing or self.following):
            return np.zeros(4)
        n_h = self.ctx.design().params.derived.n_h
        return n_h + MOTOR_MIX @ tr.n_hat[i]

    def _on_show3d(self, event: viser.GuiEvent[viser.GuiCheckboxHandle]) -> None:
        if event.client is None:
            return
        self._on_show3d_changed(bool(event.target.value))

    def _on_show3d_changed(self, on: bool) -> None:
        with self._lock:
            self._render()  # publishes the replay (or None): the Fly panel shows it or its reference

    def _on_vehicle_follow(self, followed: str | None) -> None:
        """The Vehicle panel republishes `followed` every status refresh: answer changes only."""
        if followed != self._followed_seen:
            self._followed_seen = followed
            self._show_scene_state()

    def _show_scene_state(self) -> None:
        tr = self.track
        if tr is not None and self.show3d.value:
            text = (
                f"**3D view: this replay** ({tr.name}): the quadcopter flies the recorded "
                "attitude, the green ghost is the recorded reference"
            )
        else:
            text = "3D view: the Fly tab's **live simulation** (tick the box to replay here)"
        followed = self.ctx.values.followed.get()
        if followed:
            text += f"; the Vehicle tab's **{followed}** flies beside it"
        if self.scene_state.content != text:
            self.scene_state.content = text

    # -- rendering (under the lock) ----------------------------------------------------------------
    def answer_ids(self) -> tuple[list[str], list[str]]:
        """For the page's frame scheduling (app/frame_cap.py): a scrub of the slider holds 3D frames
        until its answer (the time line, sent in one batch with the charts and the pose) is painted;
        a software-rendered frame started before it would delay the answer by 20-40 ms."""
        return [element_id(self.slider)], [element_id(self.time_label)]

    def _render(self, *, charts: bool = True) -> None:
        """Time line, charts, pose and ghost at the cursor, as one batch (under the lock)."""
        with self.ctx.atomic():
            self._render_parts(charts)

    def _render_parts(self, charts: bool) -> None:
        tr = self.track
        self._show_scene_state()
        if tr is None:
            self._publish_replay()
            return
        i = tr.index_at(self.cursor)
        a, _b = tr.span(self.flight)
        r, p, y = tr.rpy_deg[i]
        rr, pr, yr = tr.ref_deg[i]
        where = f"flight {self.flight + 1}, +{self.cursor - a:.2f} s" if self.flight is not None else ""
        self.time_label.content = (
            f"t = {self.cursor:.2f} s{' (' + where + ')' if where else ''} · "
            f"roll {r:+.1f} deg (ref {rr:+.1f}), pitch {p:+.1f} deg (ref {pr:+.1f}), "
            f"yaw {y:+.1f} deg (ref {yr:+.1f}) · {'armed' if tr.armed[i] else 'disarmed'}"
        )
        if charts:
            self.charts.show(self.cursor)
        self._publish_replay()

    # -- what if -----------------------------------------------------------------------------------
    def start_whatif(self) -> bool:
        with self._lock:
            if self.track is None:
                self._notify("Nothing open", "open a recording first", "yellow")
                return False
            if self._job.running:
                self._notify("Busy", "still working on the previous request", "yellow")
                return False
            preset, design, _ = self.ctx.snapshot()
            label = self.ctx.provenance()[0]  # a modified design is the user's, not the preset's
            self.whatif_state.content = "flying this tab's design on the recorded references…"
            self._job.start(self._run_whatif, self.track, self.flight, preset, design, label)
            return True

    def _run_whatif(
        self, track: Track, flight: int | None, preset: Preset, design: Design, label: str = ""
    ) -> None:
        try:
            result = review_whatif.run(track, flight, preset, design, label)
        except Exception as e:  # noqa: BLE001 - shown on the page, the tab goes on
            self._whatif_failed(e)
            return
        with self._lock:
            if track is not self.track and not (self.live is not None and self.track is not None):
                return  # another recording was opened meanwhile
            try:
                self.whatif = result
                self.whatif_state.content = result.summary
                self.metrics.content = result.table
                tr = self.track
                span = (0, len(tr)) if self.flight is None else tr.flights[self.flight]
                self.charts.set_track(tr, span, self._whatif_columns())
                self._render()
            except Exception as e:  # noqa: BLE001 - shown on the page, the tab goes on
                self.whatif = None
                self.metrics.content = ""
                self._whatif_failed(e)
                return
        self.ctx.client.flush()

    def _whatif_failed(self, e: Exception) -> None:
        msg = str(e) if isinstance(e, ValueError) else f"{type(e).__name__}: {e}"
        with self._lock:
            self.whatif_state.content = f"**what-if failed:** {msg}"

    def _whatif_columns(self) -> dict[str, np.ndarray] | None:
        wi, tr = self.whatif, self.track
        if wi is None or tr is None:
            return None
        return wi.on_samples(tr.t)

    # -- playback thread ---------------------------------------------------------------------------
    def _loop(self) -> None:
        last = time.perf_counter()
        last_chart = last_live = 0.0
        while not self._stop.is_set():
            active = self.playing or self.live is not None
            self._wake.wait(1.0 / PLAY_HZ if active else 0.5)
            self._wake.clear()
            if self._stop.is_set():
                return
            now = time.perf_counter()
            dt, last = now - last, now
            try:
                with self._lock:
                    every = LIVE_REFRESH_S[0 if self.following else 1]
                    if self.live is not None and now - last_live >= every:
                        last_live = now
                        self._refresh_live()
                        self._render()
                        last_chart = now
                    if self.track is None or not self.playing:
                        continue
                    a, b = self.track.span(self.flight)
                    self.cursor = min(self.cursor + dt * self._speed(), b)
                    if self.cursor >= b:
                        self.playing = False
                    self.slider.value = round(self.cursor, 2)  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
                    charts = now - last_chart >= 1.0 / CHART_HZ or not self.playing
                    if charts:
                        last_chart = now
                    self._render(charts=charts)
            except Exception:  # a closing websocket must not kill the loop before stop() is seen
                if self._stop.is_set():
                    return
                time.sleep(0.2)

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._trailing is not None:
            self._trailing.cancel()
        with self._lock:
            self._detach_live()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._job.wait(10.0)
        self.compare.close()


def _slider_range(a: float, b: float) -> tuple[float, float]:
    """The slider's ends: the span rounded outward to its 0.01 s step (the page shows them)."""
    lo, hi = math.floor(a * 100.0) / 100.0, math.ceil(b * 100.0) / 100.0
    return lo, max(hi, lo + 0.01)


def _summary(flight: FlightLog) -> str:
    """What the loader read: records, skipped and why (an EAGLE log's IMU-not-ready records)."""
    records = getattr(flight, "records", 0)
    skipped = dict(getattr(flight, "skipped", {}) or {})
    parts = [f"{records} records read"] if records else []
    if skipped:
        parts.append("skipped " + ", ".join(f"{n} ({why})" for why, n in skipped.items()))
    return "; ".join(parts)
