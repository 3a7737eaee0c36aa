"""A foreign web page cannot drive the app, in real headless Chromium.

The attack: a page on another origin, open in the user's browser, opened a websocket to the app
and pressed Arm (the vehicle armed). Here a second small http server on another loopback port
serves two such pages: viser's own client bundle told to connect to the app
(``?websocket=ws://127.0.0.1:<app>``, a complete UI if the app accepted it), and a bare script that
opens the websocket itself. Both are refused, Arm cannot be pressed, the vehicle stays disarmed and
the app builds no tab for them; the app's own page, in the same browser, still arms it. With the
login on, the own page without the token shows no controls and the login URL does.
"""

from __future__ import annotations

import http.server
import os
import threading

import pytest
import viser
from browser_helpers import chromium_context, dismiss_notices, have_chromium, open_app, wait_for

from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.core import presets

pytestmark = [
    pytest.mark.browser,
    pytest.mark.timeout(180),
    pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)"),
]

VISER_PAGE = os.path.join(os.path.dirname(viser.__file__), "client", "build", "index.html")

SCRIPT_PAGE = """<!doctype html><html><body><p id="state">starting</p><script>
window.__ws = {opened: false, closed: null};
const ws = new WebSocket("ws://127.0.0.1:%(port)d", ["viser-v%(version)s"]);
ws.onopen = () => { window.__ws.opened = true; document.getElementById("state").textContent = "open"; };
ws.onclose = (e) => { window.__ws.closed = e.code; document.getElementById("state").textContent = "closed " + e.code; };
</script></body></html>"""


@pytest.fixture(scope="module")
def app():
    handle = start_app(presets.load("eagle-2018"), options=AppOptions(port=0, connect=(), scene_fps=10.0))
    try:
        assert handle.wait_ready(90.0) and handle.shared.link is not None, handle.shared.warm_error
        yield handle
    finally:
        handle.stop()


@pytest.fixture
def foreign(app):
    """An http server on another loopback port: the attacker's site, as the browser sees it."""
    pages = {
        "/viser.html": open(VISER_PAGE, "rb").read(),
        "/script.html": (SCRIPT_PAGE % {"port": app.port, "version": viser.__version__}).encode(),
    }

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 - http.server's name
            body = pages.get(self.path.split("?")[0])
            self.send_response(200 if body else 404)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.end_headers()
            self.wfile.write(body or b"")

        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    t = threading.Thread(target=server.serve_forever, daemon=True)
    t.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        t.join(5.0)


def _press_arm(page, timeout_ms: int) -> bool:
    """Open the Vehicle tab and press Arm, as the attacking page's user (or script) would."""
    try:
        page.get_by_role("tab", name="Vehicle", exact=True).click(timeout=timeout_ms)
        page.get_by_text("sim-1", exact=False).filter(visible=True).first.wait_for(timeout=timeout_ms)
        page.get_by_role("button", name="Arm", exact=True).click(timeout=timeout_ms)
    except Exception:  # noqa: BLE001 - playwright's TimeoutError: nothing to press
        return False
    return True


def test_a_foreign_page_cannot_arm_and_the_own_page_can(app, foreign):
    node = app.shared.link.node
    assert not node.airframe.armed
    with chromium_context() as ctx:
        # The bare script: its websocket never opens.
        page = ctx.new_page()
        page.goto(foreign + "/script.html")
        closed = wait_for(lambda: page.evaluate("window.__ws.closed"), 15.0)
        assert page.evaluate("window.__ws.opened") is False and closed == 1006
        # viser's whole client on the foreign origin, pointed at the app: no UI, no Arm.
        page = ctx.new_page()
        page.goto(f"{foreign}/viser.html?websocket=ws://127.0.0.1:{app.port}")
        dismiss_notices(page)
        pressed = _press_arm(page, 20_000)
        assert not pressed, "the foreign page got the app's controls"
        assert not node.airframe.armed
        assert app.shared.tabs == {}
        page.close()
        # The app's own page, in the same browser: Arm works (so the check above could fail).
        own = open_app(ctx, app.url)
        dismiss_notices(own)
        assert _press_arm(own, 20_000)
        wait_for(lambda: node.airframe.armed, 10.0)
        own.get_by_role("button", name="Disarm", exact=True).click()
        wait_for(lambda: not node.airframe.armed, 10.0)


def test_with_the_login_the_page_shows_nothing_without_the_token():
    handle = start_app(
        presets.load("eagle-2018"),
        options=AppOptions(port=0, connect=(), sim_vehicle=False, live_sim=False, login=True),
    )
    try:
        with chromium_context() as ctx:
            page = ctx.new_page()
            page.goto(handle.url + "/")
            assert "login required" in page.content()
            assert handle.shared.tabs == {}
            # The login URL: the cookie is set, the address bar loses the token, the page works.
            page = open_app(ctx, handle.login_url)
            assert "token" not in page.url
            wait_for(lambda: len(handle.shared.tabs) == 1, 10.0)
            # A second page of the same browser needs no token any more (the cookie).
            open_app(ctx, handle.url + "/")
            wait_for(lambda: len(handle.shared.tabs) == 2, 10.0)
    finally:
        handle.stop()


def test_over_tls_the_page_logs_in_and_works_in_chromium(tmp_path):
    import subprocess

    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj", "/CN=127.0.0.1",
         "-addext", "subjectAltName=IP:127.0.0.1", "-keyout", str(key), "-out", str(cert)],
        check=True,
        capture_output=True,
    )  # fmt: skip
    handle = start_app(
        presets.load("eagle-2018"),
        options=AppOptions(
            port=0,
            connect=(),
            sim_vehicle=False,
            live_sim=False,
            login=True,
            tls_cert=str(cert),
            tls_key=str(key),
        ),
    )
    try:
        assert handle.login_url.startswith("https://127.0.0.1:")
        with chromium_context(ignore_https_errors=True) as ctx:  # a self-signed certificate
            page = open_app(ctx, handle.login_url)  # https, then viser's client opens wss
            assert page.url.startswith("https://") and "token" not in page.url
            wait_for(lambda: len(handle.shared.tabs) == 1, 10.0)
    finally:
        handle.stop()
