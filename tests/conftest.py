"""Shared fixtures of the test suite: the page helpers (tests/browser_helpers.py) as fixtures, so a
test asks for what it needs by name instead of importing a helper module by its path.

- `wait_for(predicate, timeout_s)`: poll until `predicate()` is truthy; its value, or TimeoutError.
- `viser_socket(port)`: a headless "browser" on viser's websocket (browser_helpers.ViserSocket),
  closed when the test ends.
- `chromium`: a fresh headless Chromium context (skipped when /usr/bin/chromium is missing).
- `handle_id(handle)`: the id viser gives a GUI control on the page (for the websocket and DOM).
- `running_app`: the app started on the eagle-2018 preset on a free loopback port, without a link to
  other vehicles (`connect=()`), saving presets to a temporary folder, warm (the simulator loaded,
  no warm-up error), shared by the tests of one module and stopped after them. A module changes
  the options by a module-level ``APP_OPTIONS = {"scene_fps": 5.0}`` (fields of `AppOptions`).
- `panel_context(client, session, **fields)`: a PanelContext (app/panels/context.py) on a viser
  client (or a ViserServer, whose shared gui needs no connected page) without a Tab, for building
  one panel alone, the way the tab builds it; notifications are kept in `.notes`.

Session-wide: audit logs (link/audit.py), the app's drafts files (app/drafts.py) and the registry of
this user's sessions (link/registry.py) go to temporary folders, never to the user's ~/.local/share
or runtime folder, also for the processes the tests start (they inherit the environment): a test
never finds the vehicle of an app someone else runs on this machine.
"""

from __future__ import annotations

import os

import browser_helpers
import pytest


@pytest.fixture()
def wait_for():
    return browser_helpers.wait_for


@pytest.fixture()
def viser_socket():
    socks = []

    def connect(port: int) -> browser_helpers.ViserSocket:
        s = browser_helpers.ViserSocket(port)
        socks.append(s)
        return s

    yield connect
    for s in socks:
        s.close()


@pytest.fixture()
def chromium():
    if not browser_helpers.have_chromium():
        pytest.skip(f"{browser_helpers.CHROMIUM} is missing")
    with browser_helpers.chromium_context() as ctx:
        yield ctx


@pytest.fixture()
def handle_id():
    return browser_helpers.handle_id


class _Notes(list):
    """(title, body) of every notification a context's panel gave."""

    def __call__(self, title, body, **_kw) -> None:
        self.append((title, body))


#: The `running_app` options a module does not set: a free port, no link to other vehicles.
RUNNING_APP_DEFAULTS = {"port": 0, "connect": (), "scene_fps": 10.0}


@pytest.fixture(scope="module")
def running_app(request, tmp_path_factory):
    # Set up, yield, restore (python-control's `editsdefaults` is the model): the app the module's
    # tests share, stopped (its server, link and threads) however the module ends.
    from eagle_tuner.app.server import AppOptions, start_app
    from eagle_tuner.core import presets

    options = {
        **RUNNING_APP_DEFAULTS,
        "presets_root": str(tmp_path_factory.mktemp("presets")),
        **getattr(request.module, "APP_OPTIONS", {}),
    }
    handle = start_app(presets.load("eagle-2018"), options=AppOptions(**options))
    try:
        # Bounded by pytest's own 300 s timeout; a cold numba compile takes 70-150 s on 2 loaded cores.
        assert handle.wait_ready(240.0) and handle.shared.warm_error is None, handle.shared.warm_error
        yield handle
    finally:
        handle.stop()


@pytest.fixture()
def panel_context(tmp_path):
    from eagle_tuner.app.panels.context import PanelContext, TabValues
    from eagle_tuner.app.server import AppOptions
    from eagle_tuner.core import presets

    def make(client, session, **fields) -> PanelContext:
        notes = _Notes()
        base = dict(
            gui=client.gui,
            scene=client.scene,
            client=client,
            client_id=getattr(client, "client_id", 0),  # a ViserServer (its shared gui) has none
            options=AppOptions(scene_fps=0.0),
            store=presets.PresetStore(tmp_path / "presets"),
            snapshot=session.snapshot,
            loaded=lambda: session.loaded,
            modified=session.modified,
            comparison=session.comparison,
            saved_as=session.saved_as,
            load=session.load,
            apply_preset=session.apply,
            provenance=lambda: (session.loaded.meta.name, session.loaded.meta.author),
            hub=lambda: None,
            live=lambda: None,
            scene_held=lambda: False,
            scene_source=lambda: None,
            atomic=client.atomic,
            download=client.send_file_download,
            presets_changed=lambda: None,
            add_notification=notes,
            values=TabValues(),
        )
        base.update(fields)
        ctx = PanelContext(**base)
        object.__setattr__(ctx, "notes", base["add_notification"])  # the test reads what was said
        return ctx

    return make


@pytest.fixture(autouse=True, scope="session")
def _audit_drafts_and_registry_in_temporary_folders(tmp_path_factory):
    # The audit logs and the app's drafts files (app/drafts.py) of every test and every CLI it
    # starts go to temporary folders, never to the user's ~/.local/share.
    olds = {k: os.environ.get(k) for k in ("EAGLE_TUNER_AUDIT", "EAGLE_TUNER_DRAFTS", "EAGLE_TUNER_RUN")}
    os.environ["EAGLE_TUNER_AUDIT"] = str(tmp_path_factory.mktemp("audit"))
    os.environ["EAGLE_TUNER_DRAFTS"] = str(tmp_path_factory.mktemp("drafts"))
    os.environ["EAGLE_TUNER_RUN"] = str(tmp_path_factory.mktemp("run"))
    yield
    for key, old in olds.items():
        if old is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = old
