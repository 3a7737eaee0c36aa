"""Who may drive the page (issue 11 item 4), through the app's real viser server and raw websockets.

Written the way the attack found it: a websocket from a foreign Origin drove the tab. Here a
foreign Origin, ``Origin: null`` and a DNS-rebinding name are refused at the handshake (HTTP 403,
no tab built), the page's own origin and a non-browser client (no Origin) work; with the login on,
nothing without the launch's token gets a tab, the token (URL or cookie) does; TLS serves wss.
"""

from __future__ import annotations

import http.client
import ssl
import subprocess
import urllib.error
import urllib.request

import pytest
import viser
from browser_helpers import ViserSocket, wait_for
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.core import presets

pytestmark = pytest.mark.timeout(120)

PROTO = [f"viser-v{viser.__version__}"]


def _options(**kw) -> AppOptions:
    return AppOptions(**{"port": 0, "sim_vehicle": False, "connect": (), "live_sim": False, **kw})


@pytest.fixture(scope="module")
def app():
    handle = start_app(presets.load("eagle-2018"), options=_options())
    try:
        yield handle
    finally:
        handle.stop()


def _refused(port: int, *, origin: str | None = None, path: str = "", headers=None) -> int:
    """The HTTP status a websocket handshake got (101 if it was accepted)."""
    try:
        ws = connect(
            f"ws://127.0.0.1:{port}{path}",
            subprotocols=PROTO,
            origin=origin,
            additional_headers=headers,
            open_timeout=5,
        )
    except InvalidStatus as e:
        return e.response.status_code
    ws.close()
    return 101


def _tabs_after(app, sock_factory) -> int:
    """How many tabs a connection made (its camera message sent, as a browser does)."""
    before = len(app.shared.tabs)
    try:
        s = sock_factory()
    except InvalidStatus:
        # Refused at the HTTP handshake: no websocket, so viser never sees a client to connect and
        # no tab can come later (nothing to wait for).
        return len(app.shared.tabs) - before
    try:
        wait_for(lambda: len(app.shared.tabs) > before, 10.0)
        return len(app.shared.tabs) - before
    finally:
        s.close()
        wait_for(lambda: len(app.shared.tabs) == before, 10.0)


@pytest.mark.parametrize(
    "origin",
    [
        "http://evil.example",
        "http://127.0.0.1:1",  # another port of this machine: another origin
        "null",  # a sandboxed frame or a file: page
        "http://attacker.test:{port}",  # DNS rebinding: the right port under a foreign name
        "https://127.0.0.1.evil.example:{port}",
    ],
)
def test_a_foreign_origin_is_refused_at_the_handshake_and_gets_no_tab(app, origin):
    origin = origin.format(port=app.port)
    assert _refused(app.port, origin=origin) == 403
    assert _tabs_after(app, lambda: ViserSocket(app.port, origin=origin)) == 0


def test_the_pages_own_origin_and_a_client_without_origin_work(app):
    for origin in (f"http://127.0.0.1:{app.port}", f"http://localhost:{app.port}", None):
        assert _tabs_after(app, lambda o=origin: ViserSocket(app.port, origin=o)) == 1, origin


def test_the_gate_rules():
    from eagle_tuner.app.access import Gate, is_loopback, parse_origin

    g = Gate.for_host("127.0.0.1")
    assert g.token is None  # loopback: no login by default
    assert Gate.for_host("192.168.1.5").token is not None  # beyond loopback: always a login
    assert Gate.for_host("0.0.0.0").token is not None
    assert len({Gate.for_host("10.0.0.1").token for _ in range(5)}) == 5  # per launch
    assert is_loopback("::1") and is_loopback("127.0.0.2") and not is_loopback("lab-pc")
    assert parse_origin("HTTPS://Lab-PC:8443") == ("https", "lab-pc", 8443)
    assert parse_origin("null") is None and parse_origin("javascript:alert(1)") is None
    ws = {"Upgrade": "websocket"}
    assert not g.check("/", {**ws, "Origin": "http://evil.example"}, 8080).allow
    assert g.check("/", {**ws, "Origin": "http://localhost:8080"}, 8080).allow
    proxied = Gate.for_host("127.0.0.1", origins=["https://lab-pc:8443"])
    assert proxied.check("/", {**ws, "Origin": "https://lab-pc:8443"}, 8080).allow
    assert not proxied.check("/", {**ws, "Origin": "https://lab-pc:9443"}, 8080).allow
    with pytest.raises(ValueError, match="--allow-origin 'lab-pc'"):
        Gate.for_host("127.0.0.1", origins=["lab-pc"])
    # Every interface: the Host asked for is the page's origin, and still only with the token.
    wild = Gate.for_host("0.0.0.0")
    own = {**ws, "Origin": "http://lab-pc:8080", "Host": "lab-pc:8080"}
    assert not wild.check("/", own, 8080).allow
    assert wild.check(f"/?token={wild.token}", own, 8080).allow
    assert not wild.check(f"/?token={wild.token}", {**own, "Host": "other:8080"}, 8080).allow


@pytest.fixture(scope="module")
def login_app():
    # Binding beyond loopback is not allowed on this machine: the login is switched on explicitly,
    # the same gate `--host <lab address>` gets by default (test_the_gate_rules).
    handle = start_app(presets.load("eagle-2018"), options=_options(login=True))
    try:
        yield handle
    finally:
        handle.stop()


def test_with_the_login_on_nothing_without_the_token_gets_controls(login_app):
    app = login_app
    token = app.gate.token
    assert token and app.login_url.endswith(f"/?token={token}")
    own = f"http://127.0.0.1:{app.port}"
    # The page itself answers 403 with what to do, and so does a wrong token.
    for path in ("/", "/?token=wrong"):
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(own + path, timeout=5)
        assert e.value.code == 403 and b"login" in e.value.read()
    # No websocket without it, from the own origin or none, and no tab.
    assert _refused(app.port, origin=own) == 403
    assert _refused(app.port) == 403
    assert _refused(app.port, path="/?token=wrong") == 403
    assert _tabs_after(app, lambda: ViserSocket(app.port, origin=own)) == 0
    assert len(app.shared.tabs) == 0
    # The login URL: a cookie and a redirect to the page, which then loads.
    conn = http.client.HTTPConnection("127.0.0.1", app.port, timeout=5)
    conn.request("GET", f"/?token={token}")
    r = conn.getresponse()
    assert r.status == 303 and r.getheader("Location") == "/"
    cookie = r.getheader("Set-Cookie")
    assert f"eagle_tuner_token_{app.port}={token}" in cookie and "HttpOnly" in cookie
    assert "SameSite=Strict" in cookie
    conn.close()
    jar = cookie.split(";")[0]
    page = urllib.request.urlopen(urllib.request.Request(own + "/", headers={"Cookie": jar}), timeout=5)
    assert page.status == 200 and b"<html" in page.read()[:200]
    # With the token, in the cookie (a browser) or on the websocket URL (a program): a tab.
    assert _tabs_after(app, lambda: ViserSocket(app.port, origin=own, headers={"Cookie": jar})) == 1
    assert _tabs_after(app, lambda: ViserSocket(app.port, path=f"/?token={token}")) == 1
    # The token does not let a foreign page in.
    assert _refused(app.port, origin="http://evil.example", headers={"Cookie": jar}) == 403


@pytest.fixture(scope="module")
def tls_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("tls")
    cert, key = d / "cert.pem", d / "key.pem"
    subprocess.run(
        [
            "openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1",
            "-subj", "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1",
            "-keyout", str(key), "-out", str(cert),
        ],
        check=True,
        capture_output=True,
    )  # fmt: skip
    return str(cert), str(key)


def test_tls_serves_https_and_wss_with_the_same_rules(tls_files):
    cert, key = tls_files
    handle = start_app(presets.load("eagle-2018"), options=_options(tls_cert=cert, tls_key=key, login=True))
    try:
        assert handle.url.startswith("https://127.0.0.1:")
        ctx = ssl.create_default_context(cafile=cert)
        with pytest.raises(urllib.error.HTTPError) as e:  # TLS does not replace the login
            urllib.request.urlopen(handle.url + "/", timeout=5, context=ctx)
        assert e.value.code == 403
        token = handle.gate.token
        s = ViserSocket(
            handle.port, path=f"/?token={token}", origin=f"https://127.0.0.1:{handle.port}", ssl=ctx
        )
        try:
            wait_for(lambda: len(handle.shared.tabs) == 1, 10.0)
        finally:
            s.close()
        # Plain http on the TLS port gets nothing.
        with pytest.raises((urllib.error.URLError, http.client.HTTPException, ConnectionError)):
            urllib.request.urlopen(f"http://127.0.0.1:{handle.port}/", timeout=5)
    finally:
        handle.stop()


def test_bad_tls_options_are_refused_in_one_line(tmp_path):
    with pytest.raises(ValueError, match="both a certificate"):
        start_app(presets.load("eagle-2018"), options=_options(tls_cert="x.pem"))
    bad = tmp_path / "bad.pem"
    bad.write_text("not a certificate")
    with pytest.raises(ValueError, match="cannot load certificate"):
        start_app(presets.load("eagle-2018"), options=_options(tls_cert=str(bad), tls_key=str(bad)))


def test_a_busy_port_is_refused_not_moved(app):
    with pytest.raises(OSError, match=f"port {app.port} is in use"):
        start_app(presets.load("eagle-2018"), options=_options(port=app.port))


def test_the_command_prints_the_warning_and_the_login_url(login_app):
    import argparse
    import io

    from eagle_tuner.cli.app import _announce_page

    # Its own stream, not capsys: in one full CI run (2026-12-15) capsys read nothing while these
    # lines reached pytest's report, so sys.stdout had been swapped under it (by what, not found)
    preset = presets.load("eagle-2018")
    buf = io.StringIO()
    _announce_page(login_app, preset, argparse.Namespace(host="lab-pc", tls_cert=None), out=buf)
    out = buf.getvalue()
    assert "WARNING: the page is served on lab-pc" in out and "NOT encrypted" in out
    assert f"login URL (keep it private): {login_app.login_url}" in out
    buf = io.StringIO()
    _announce_page(login_app, preset, argparse.Namespace(host="lab-pc", tls_cert="c.pem"), out=buf)
    assert "NOT encrypted" not in buf.getvalue() and "WARNING" in buf.getvalue()


def test_a_bad_allow_origin_is_one_line_and_exit_2():
    from link_helpers import run_cli

    r = run_cli("app", "--port", "0", "--no-sim-vehicle", "--allow-origin", "lab-pc")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1].startswith("eagle-tuner app: error: --allow-origin 'lab-pc'")


@pytest.mark.parametrize("host", ["0.0.0.0", "lab-pc"])
def test_without_the_login_the_warning_says_no_token_is_needed_and_names_no_login_url(app, host):
    # As found: `--host 0.0.0.0 --no-login` served everything with no token while the warning said
    # "whoever has the login URL can arm and push", and there was no login URL.
    import argparse
    import io

    from eagle_tuner.cli.app import _announce_page

    assert app.gate.token is None  # what --no-login gives, whatever the host
    buf = io.StringIO()
    _announce_page(app, presets.load("eagle-2018"), argparse.Namespace(host=host, tls_cert=None), out=buf)
    out = buf.getvalue()
    print("\n" + out)
    assert f"WARNING: the page is served on {host}, beyond this machine, with NO LOGIN (--no-login)" in out
    assert "no token needed" in out and "NOT encrypted" in out
    assert "login URL" not in out and "token=" not in out
    # ... and it is true: a program with no token and no Origin gets a tab and every control.
    assert _tabs_after(app, lambda: ViserSocket(app.port)) == 1
    if host == "0.0.0.0":
        # the wildcard bind's gate with no token: a program passes, a browser elsewhere does not
        from eagle_tuner.app.access import Gate

        g = Gate.for_host("0.0.0.0", login=False)
        ws = {"Upgrade": "websocket", "Host": "lab-pc:8080"}
        assert g.check("/", ws, 8080).allow
        assert g.check("/", {**ws, "Origin": "http://lab-pc:8080"}, 8080).status == 403
        assert "browsers on other machines are refused by the Origin check" in out
