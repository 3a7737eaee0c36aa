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


def _attrs(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            yield node.attr, node.lineno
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
    assert not found, f"{path.name}: " + "; ".join(f"line {n}: {why}" for n, why in found)


def test_every_listed_builder_takes_a_context():
    for title, builder in panels_pkg.extra_panels():
        params = list(inspect.signature(builder).parameters.values())
        assert params and params[0].name == "ctx", f"{title}: built from {params[0].name if params else '?'}"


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
