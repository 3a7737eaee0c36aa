"""Shared fixtures of the test suite: the page helpers (tests/browser_helpers.py) as fixtures, so a
test asks for what it needs by name instead of importing a helper module by its path.

- `wait_for(predicate, timeout_s)`: poll until `predicate()` is truthy; its value, or TimeoutError.
- `viser_socket(port)`: a headless "browser" on viser's websocket (browser_helpers.ViserSocket),
  closed when the test ends.
- `chromium`: a fresh headless Chromium context (skipped when /usr/bin/chromium is missing).
- `handle_id(handle)`: the id viser gives a GUI control on the page (for the websocket and DOM).
"""

from __future__ import annotations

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
