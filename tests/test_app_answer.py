"""What an edit of a tuning field costs the page, in real Chromium with software WebGL: the answer
in one batch without the sliders, the details once the page has painted it (its acknowledgement),
and 3D frames drawn only when the scene changed (app/tab.py, web_assets/frame_cap.js).

The page's websocket batches are read where viser's worker hands them to the page (a wrapper
around the page's Worker, installed before viser's script runs), with the page's own clock.
"""

from __future__ import annotations

import contextlib

import numpy as np
import pytest
from browser_helpers import chromium_context, field_input, handle_id, have_chromium, open_app, wait_for

from eagle_tuner.app import render
from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.app.session import TuningSession
from eagle_tuner.core import presets

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)"),
]

# Every batch the worker posts to the page: when (performance.now()), its messages' types, element
# ids and property names; every message the page sends, when.
_LOG = r"""(() => {
  const log = window.__batches = { got: [], sent: [] };
  const W = window.Worker;
  window.Worker = function (...args) {
    const w = new W(...args);
    w.addEventListener('message', (e) => {
      const d = e.data;
      if (d && d.type === 'message_batch') log.got.push({ t: performance.now(), msgs: d.messages.map((m) =>
        ({ type: m.type, uuid: m.uuid || m.name || '', keys: Object.keys(m.updates || {}) })) });
    });
    const post = w.postMessage.bind(w);
    w.postMessage = (msg, transfer) => {
      if (msg && msg.type === 'send') log.sent.push({ t: performance.now(), uuid: msg.message.uuid || '',
        value: msg.message.updates ? String(msg.message.updates.value) : '' });
      return post(msg, transfer);
    };
    return w;
  };
  window.Worker.prototype = W.prototype;
})();"""


@contextlib.contextmanager
def _page(**options):
    with (
        start_app(
            presets.load("eagle-2018"),
            options=AppOptions(port=0, connect=(), sim_vehicle=False, **options),
        ) as app,
        chromium_context() as ctx,
    ):
        assert app.wait_ready(60.0)
        ctx.add_init_script(_LOG)
        page = open_app(ctx, app.url, timeout_s=60)
        tab = wait_for(lambda: next(iter(app.shared.each_tab()), None), 20.0)
        wait_for(
            lambda: page.evaluate("() => !!(window.__eagleFrameCap && window.__eagleFrameCap.hooked)"), 20.0
        )
        wait_for(lambda: tab.live is not None, 30.0)
        yield app, page, tab
        page.close()


def _batches_since(page, t0: float) -> list[dict]:
    return page.evaluate("(t0) => window.__batches.got.filter((b) => b.t >= t0)", t0)


def _with(batch: dict, uuid: str) -> bool:
    return any(m["uuid"] == uuid for m in batch["msgs"])


@pytest.mark.timeout(180)
def test_a_typed_edit_is_answered_in_one_batch_and_its_details_follow_the_painted_answer():
    with _page() as (app, page, tab):
        tu = tab.tuning
        ids = {
            name: handle_id(h)
            for name, h in (
                ("gains", tu.gains),
                ("summary", tu.summary),
                ("chart", tu.preview.attitude),
                ("poles", tu.poles),
                ("metrics", tu.metrics),
                ("slider q1", tu.handles["control.Q[0]"]),
                ("slider q2", tu.handles["control.Q[1]"]),
                ("answer", tab._answer),
            )
        }
        box = field_input(page, handle_id(tu.typed["control.Q[0]"]))  # a typed value, committed on Enter
        preset = presets.load("eagle-2018")
        for n, text in enumerate(("250", "640")):
            want = TuningSession(preset, previewer=app.shared.previewer()).set("control.Q[0]", text)
            pole_title = render.poles_svg(want.design.poles, want.design.observer_poles)
            pole_title = pole_title.split("<title>", 1)[1].split("</title>", 1)[0]
            painted0 = tab.answers_painted
            t0 = page.evaluate("() => performance.now()")
            box.fill(text)
            box.press("Enter")
            # The details show the new design (the pole chart's first pole), then nothing more of it comes.
            page.get_by_text(f"{want.design.K[0, 0]:.4g}", exact=True).first.wait_for(timeout=20_000)
            wait_for(lambda t=pole_title: t in page.evaluate("() => document.body.innerHTML"), 20.0)
            wait_for(lambda p=painted0: tab.answers_painted > p, 10.0)
            got = _batches_since(page, t0)
            answers = [b for b in got if _with(b, ids["gains"])]
            details = [b for b in got if _with(b, ids["poles"])]
            # One batch holds the whole answer: K and L', the summary, the attitude preview, its number.
            assert len(answers) == 1, f"edit {n}: the answer came in {len(answers)} batches"
            answer = answers[0]
            for name in ("summary", "chart", "answer"):
                assert _with(answer, ids[name]), f"edit {n}: {name} is not in the answer's batch"
            # Eight GUI updates (the linked typed value, two Bryson entries, Q and R, the summary,
            # K and L', the preview, the number); the first edit also says "modified" (the
            # provenance line, the Presets tab's line and its list).
            gui = [m for m in answer["msgs"] if m["type"] == "GuiUpdateMessage"]
            assert len(gui) <= 12, f"edit {n}: {len(gui)} GUI updates in the answer: {answer}"
            # The sliders (the edited field's, the linked pitch weight's) follow with the details.
            for name in ("slider q1", "slider q2", "metrics", "poles"):
                assert not _with(answer, ids[name]), f"edit {n}: {name} is in the answer's batch"
            assert len(details) == 1, f"edit {n}: the details came in {len(details)} batches"
            for name in ("slider q1", "slider q2", "metrics"):
                assert _with(details[0], ids[name]), f"edit {n}: {name} is not in the details' batch"
            # ... sent once the page had said it painted this answer (its number), not on a timer.
            acks = page.evaluate(
                "([t0, uuid]) => window.__batches.sent.filter((s) => s.t >= t0 && s.uuid === uuid)",
                [t0, ids["answer"]],
            )
            assert [a["value"].startswith("painted:") for a in acks] == [True], acks
            assert acks[0]["t"] < details[0]["t"] and answer["t"] < acks[0]["t"]
            # The preview on the page is the new design's (uPlot's data, roll's last sample).
            last = float(np.asarray(want.preview.angles_deg)[-1, 0])
            shown = page.evaluate(
                "(u) => { const d = window.__viserTestpoints.uplots[u].chart.data[1]; return d[d.length - 1]; }",
                ids["chart"],
            )
            assert shown == pytest.approx(last, abs=1e-9)
            assert tu.handles["control.Q[0]"].value == pytest.approx(np.log10(float(text)), abs=1e-4)


# Over a window on the page's clock: three.js renders, and the batches that moved a scene node.
_FRAMES = """(ms) => new Promise((done) => { const r = () => window.__viserTestpoints.rendererInfo.render.frame;
    const r0 = r(), t0 = performance.now(), c = window.__eagleFrameCap, s0 = c.skipped;
    setTimeout(() => { const t1 = performance.now();
        const poses = window.__batches.got.filter((b) => b.t >= t0 && b.t < t1
            && b.msgs.some((m) => m.type === 'SetOrientationMessage')).length;
        done({renders: r() - r0, poses, skipped: c.skipped - s0, seconds: (t1 - t0) / 1000}); }, ms); })"""


@pytest.mark.timeout(180)
def test_the_3d_view_draws_a_frame_per_scene_change_and_none_while_a_tuning_field_is_typed_in():
    # A slow scene: viser alone draws every frame for 250 ms after each pose, so at 5 poses a second
    # it renders as fast as the cap allows (30/s here); drawn on change, about 5 a second.
    with _page() as (app, page, tab):
        tab.panels["Fly"].rate.value = "5"
        wait_for(lambda: page.evaluate(_FRAMES, 1000)["poses"] >= 2, 30.0)
        w = page.evaluate(_FRAMES, 3000)
        # At most one frame per pose batch applied, plus viser's 1 s heartbeat and a frame at each end.
        assert 1 <= w["renders"] <= w["poses"] + w["seconds"] + 2, w
        assert w["skipped"] > 0, w  # viser asked for frames that were not drawn
        # The scene still moves on the page: the frame after a pose shows it (renders keep coming).
        r0 = page.evaluate("() => window.__viserTestpoints.rendererInfo.render.frame")
        wait_for(
            lambda: page.evaluate("() => window.__viserTestpoints.rendererInfo.render.frame") >= r0 + 3, 20.0
        )
        # Typing into a tuning field (keystrokes, before its Enter) pauses the drawing: the Enter
        # then finds no software frame under way. It resumes once the field loses focus.
        tab.panels["Fly"].rate.value = "30"
        wait_for(lambda: page.evaluate(_FRAMES, 500)["renders"] >= 2, 30.0)
        box = field_input(page, handle_id(tab.tuning.typed["control.Q[2]"]))
        box.click()
        # Frames the page ran but did not draw, whichever rule caught them first: the typing pause,
        # the answer's hold, or "nothing changed" (the server may send no pose in those 0.3 s).
        renders = (
            "() => [window.__viserTestpoints.rendererInfo.render.frame, window.__eagleFrameCap.typingHeld"
            " + window.__eagleFrameCap.held + window.__eagleFrameCap.skipped]"
        )
        page.evaluate(
            """() => { window.__typing = []; window.addEventListener('beforeinput',
                () => window.__typing.push(window.__viserTestpoints.rendererInfo.render.frame), true); }"""
        )
        held0 = page.evaluate(renders)[1]
        box.press_sequentially("123", delay=150)
        at_keys = page.evaluate("() => window.__typing")
        r1, held1 = page.evaluate(renders)
        # From the first keystroke to the last (0.3 s, ~9 frames at 30 Hz): none drawn, on the
        # page's own record (one may have been under way at the first).
        assert len(at_keys) == 3 and at_keys[-1] - at_keys[0] <= 1 and held1 > held0, (at_keys, held0, held1)
        box.press("Escape")  # the shown value back, nothing committed
        page.get_by_text("responsiveness: Q x").first.click()  # somewhere that is not a control
        wait_for(lambda: page.evaluate(renders)[0] >= r1 + 3, 20.0)
        # With the cap off the page is viser's own: every frame is drawn.
        page.evaluate("() => window.__eagleFrameCap.set('off')")
        off = page.evaluate(_FRAMES, 3000)
        assert off["skipped"] == 0, off
