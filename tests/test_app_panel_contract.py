"""The panel contract (app/panels/context.py, docs/architecture.md): every panel is built from a
PanelContext, never from the tab, and reaches other layers only through it."""

import ast
import contextlib
import inspect
from pathlib import Path

import numpy as np
import pytest

from eagle_tuner.app import panels as panels_pkg
from eagle_tuner.app.panels.fly import FlyPanel
from eagle_tuner.app.session import TuningSession
from eagle_tuner.core import presets
from eagle_tuner.core import quaternion as quat

APP = Path(__file__).resolve().parent.parent / "eagle_tuner" / "app"
PANELS = sorted((APP / "panels").glob("*.py"))
#: viser's private `_impl` is fenced in app/_viser_private.py (element_id and the rest).
IMPL_NOT_YET: set[str] = set()


def _on_hub(path: Path, line: int) -> bool:
    """Whether the attribute on `line` is read from a hub (`hub.x`, `self.hub.x`, `panel.hub.x`)."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.lineno == line and node.attr in ("history", "client"):
            base = node.value
            if (isinstance(base, ast.Name) and base.id == "hub") or (
                isinstance(base, ast.Attribute) and base.attr == "hub"
            ):
                return True
    return False


def _attrs(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            yield node.attr, node.lineno
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name)
            and node.func.id == "getattr"
            and node.args
            and "hub" in ast.unparse(node.args[0])
        ):
            yield "getattr(hub)", node.lineno
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "getattr":
            # a method of the link chosen by a computed name (a metric field by name is fine)
            target = ast.unparse(node.args[0]) if node.args else ""
            computed = len(node.args) >= 2 and not isinstance(node.args[1], ast.Constant)
            if computed and ("client" in target or "hub" in target):
                yield "getattr(<computed name>)", node.lineno


@pytest.mark.parametrize("path", PANELS, ids=lambda p: p.name)
def test_a_panel_reaches_nothing_but_its_context(path):
    found = []
    for attr, line in _attrs(path):
        if attr == "_impl" and path.name not in IMPL_NOT_YET:
            found.append((line, "viser's private _impl (app/_viser_private.py owns it)"))
        if attr == "panels":
            found.append((line, "another panel looked up through the tab's panels"))
        if attr == "recorders":
            found.append((line, "the hub's feed.recorders edited (Feed.attach / LinkHub.start_recording)"))
        if attr == "tab":
            found.append((line, "the raw tab (a panel gets a PanelContext)"))
        if attr == "getattr(<computed name>)":
            found.append((line, "a method called by a computed name (LinkHub.command)"))
        if attr in ("history", "client") and _on_hub(path, line):
            found.append((line, f"the hub's {attr} reached past its operations (docs/architecture.md)"))
        if attr == "getattr(hub)":
            found.append((line, "a hub attribute read by name (LinkHub defines every one)"))
    assert not found, f"{path.name}: " + "; ".join(f"line {n}: {why}" for n, why in found)


def test_every_listed_builder_takes_a_context():
    for title, builder in panels_pkg.extra_panels():
        params = list(inspect.signature(builder).parameters.values())
        assert params and params[0].name == "ctx", f"{title}: built from {params[0].name if params else '?'}"


def _hook_typos(cls: type) -> list[str]:
    """Methods of a panel class named almost like a `Panel` hook (a typo: the tab would never call it)."""
    import difflib

    from eagle_tuner.app.panels.context import HOOKS

    found = []
    for klass in cls.__mro__:
        if klass is object:
            continue
        for name, member in vars(klass).items():
            if not callable(member) or name in HOOKS or name.startswith("_"):
                continue
            near = difflib.get_close_matches(name, HOOKS, n=1, cutoff=0.8)
            if near:
                found.append(f"{klass.__name__}.{name} (meant {near[0]}?)")
    return found


def test_every_panel_declares_its_hooks_through_panel_hooks_and_spells_them_right():
    """Every listed panel is a PanelHooks (so each Panel hook exists, doing nothing unless the panel
    overrides it) and no method of it is named almost like a hook (a misspelled hook is never called)."""
    from eagle_tuner.app.panels.context import HOOKS, Panel, PanelHooks

    protocol_hooks = {n for n in vars(Panel) if not n.startswith("_")}
    assert protocol_hooks == set(HOOKS)
    assert {n for n in vars(PanelHooks) if not n.startswith("_")} == set(HOOKS)
    for title, builder in panels_pkg.extra_panels():
        assert isinstance(builder, type) and issubclass(builder, PanelHooks), title
        assert not _hook_typos(builder), f"{title}: {_hook_typos(builder)}"
        for hook in HOOKS:  # an override keeps the hook's parameters (the tab calls them by position)
            mine = inspect.signature(getattr(builder, hook))
            want = inspect.signature(getattr(PanelHooks, hook))
            assert len(mine.parameters) == len(want.parameters), f"{title}.{hook}{mine}"


def test_the_typo_check_sees_a_misspelled_hook():
    from eagle_tuner.app.panels.context import PanelHooks

    class Typo(PanelHooks):
        def on_desing(self, design) -> None:
            pass

        def on_presets_change(self) -> None:
            pass

        def refresh(self) -> None:  # not a hook, not near one
            pass

    assert _hook_typos(Typo) == [
        "Typo.on_desing (meant on_design?)",
        "Typo.on_presets_change (meant on_presets_changed?)",
    ]


def test_the_tab_calls_its_panels_hooks_directly():
    """tab.py dispatches through the Panel protocol: no hook looked up by name (getattr/hasattr)."""
    tree = ast.parse((APP / "tab.py").read_text())
    found = [
        node.lineno
        for node in ast.walk(tree)
        if isinstance(node, ast.Call)
        and isinstance(node.func, ast.Name)
        and node.func.id in ("getattr", "hasattr")
    ]
    assert not found, f"tab.py looks attributes up by name on lines {found}"


def test_the_fly_panel_works_from_a_context_alone(viser_socket, wait_for, handle_id, panel_context):
    """No Tab at all: a real viser server, the panel built from a PanelContext, a slider moved as a
    browser does; the reference it publishes is what the other panels read."""
    viser = pytest.importorskip("viser")
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    built = []
    session = TuningSession(presets.load("eagle-2018"))

    def on_connect(client):
        ctx = panel_context(client, session)
        built.append((ctx, FlyPanel(ctx)))

    server.on_client_connect(on_connect)
    try:
        sock = viser_socket(server.get_port())
        ctx, fly = wait_for(lambda: built and built[0], 10.0)
        pitch = handle_id(fly.sliders[1])
        wait_for(lambda: any(m.get("uuid") == pitch for m in sock.of_type("GuiSliderMessage")), 5.0)
        sock.set_value(pitch, 12.0)
        want = quat.from_rpy(0.0, np.radians(12.0), 0.0)
        wait_for(lambda: np.allclose(ctx.values.reference.get(), want), 10.0)
        assert np.allclose(fly.q_ref, want)
        # Kick before the simulator is warm: said on the page through the context, nothing raised.
        sock.set_value(handle_id(fly.actions), "Kick")
        wait_for(lambda: any(title == "Not ready" for title, _ in ctx.notes), 10.0)
    finally:
        for _, fly in built:
            with contextlib.suppress(Exception):
                fly.close()
        server.stop()


def _roll_q(deg: float) -> tuple[float, float, float, float]:
    a = np.radians(deg)
    return (float(np.cos(a / 2)), float(np.sin(a / 2)), 0.0, 0.0)


def test_the_review_panel_works_from_a_context_alone(viser_socket, wait_for, handle_id, panel_context):
    """No Tab: the Review and Fly panels built from one PanelContext on a real viser server. The
    replay's pose is published as ctx.values.replay and drawn by the Fly panel at once (its render
    loop is off here: scene_fps=0), the gizmo hidden; unticking the box as a browser does hands the
    view back (None, gizmo shown, the ghost on the Fly reference). The newest recording and the
    selected vehicle come from ctx.values, refusals are said through ctx."""
    from review_records import flight_records

    from eagle_tuner.app.panels.review import ReviewPanel

    viser = pytest.importorskip("viser")
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    built = []
    session = TuningSession(presets.load("eagle-2018"))

    def on_connect(client):
        ctx = panel_context(client, session)
        fly = FlyPanel(ctx)
        built.append((ctx, fly, ReviewPanel(ctx)))

    server.on_client_connect(on_connect)
    try:
        sock = viser_socket(server.get_port())
        ctx, fly, rv = wait_for(lambda: built and built[0], 10.0)
        assert ctx.values.replay.get() is None
        # Nothing recorded yet / no vehicle selected: one line each, nothing opened.
        assert not rv.open_latest_recording()
        assert not rv.start_live()
        wait_for(lambda: {"No recording yet", "No vehicle"} <= {t for t, _ in ctx.notes}, 5.0)
        assert rv.track is None and rv.live is None

        log = flight_records(300, armed_from=50, q=lambda k: _roll_q(0.05 * k), q_ref=lambda k: _roll_q(10.0))
        assert rv.open_bytes("synthetic.dat", log)
        wait_for(lambda: rv.track is not None and ctx.values.replay.get() is not None, 15.0)
        tr = rv.track
        t = float(tr.t[200])
        rv.seek(t)
        i = tr.index_at(t)
        replay = ctx.values.replay.get()
        np.testing.assert_allclose(replay.q, tr.q[i])
        np.testing.assert_allclose(replay.q_ref, tr.q_ref[i])
        assert np.all(replay.motor_rps == 0.0)  # standing still: the props do not spin
        np.testing.assert_allclose(fly.scene.root.wxyz, tr.q[i])  # drawn by the Fly panel, in the batch
        np.testing.assert_allclose(fly.scene.ghost.wxyz, tr.q_ref[i])
        assert not fly.scene.gizmo.visible

        # The Vehicle panel follows a vehicle (its one writer): the line under the box says so at once.
        ctx.values.followed.set("eagle-7")
        assert "the Vehicle tab's **eagle-7** flies beside it" in rv.scene_state.content
        ctx.values.followed.set(None)
        assert "flies beside it" not in rv.scene_state.content

        sock.set_value(handle_id(rv.show3d), False)
        wait_for(lambda: ctx.values.replay.get() is None, 10.0)
        assert fly.scene.gizmo.visible
        np.testing.assert_allclose(fly.scene.ghost.wxyz, ctx.values.reference.get())
    finally:
        for _, fly, rv in built:
            with contextlib.suppress(Exception):
                rv.close()
            with contextlib.suppress(Exception):
                fly.close()
        server.stop()
