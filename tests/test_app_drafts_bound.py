"""A tab's draft is its browser's: ids the server issues, bound to the browser's session cookie, and
limits per client (app/drafts.py).

As found: the drafts store trusted a client-chosen tab id, so a client that knew a tab's id read its
unsaved tuning, and 256 fresh ids (~7 min of new tabs) evicted every other tab's draft. Here over
viser's real websocket (browser_helpers.ViserSocket, with the cookie a browser would carry): the
victim's id sent from another session, or with no cookie, restores nothing and gets a fresh id;
256 fresh ids from one session leave the others' drafts alone; the victim's own reload still
restores. The page's HTML gives a browser its session cookie (HttpOnly, SameSite=Strict).
"""

from __future__ import annotations

import json
import re
import urllib.request

import pytest
from browser_helpers import ViserSocket, wait_for

from eagle_tuner.app import drafts
from eagle_tuner.app._viser_private import element_id
from eagle_tuner.app.access import session_cookie_name
from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.core import presets

pytestmark = pytest.mark.timeout(240)

ROLL = "control.Q[0]"
FILE_ROLL = presets.load("eagle-2018").control.weights.Q[0]


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    handle = start_app(
        presets.load("eagle-2018"),
        options=AppOptions(
            port=0,
            connect=(),
            sim_vehicle=False,
            live_sim=False,
            drafts_file=str(tmp_path_factory.mktemp("drafts") / "drafts.json"),
        ),
    )
    try:
        assert handle.wait_ready(120.0), handle.shared.warm_error
        yield handle
    finally:
        handle.stop()


def _page(app, cookie: str | None):
    """A tab as a browser with session cookie `cookie` (None: a client without one) opens it."""
    before = set(app.shared.tabs)
    headers = None if cookie is None else {"Cookie": f"{session_cookie_name(app.port)}={cookie}"}
    sock = ViserSocket(app.port, headers=headers)
    sock.tab = app.shared.tabs[wait_for(lambda: set(app.shared.tabs) - before, 60.0).pop()]
    return sock


def _identify(sock, tab_id: str | None) -> None:
    """What web_assets/identity.js sends once per page load: the id kept in sessionStorage."""
    ident = element_id(sock.tab._identity)
    sock.set_value(ident, json.dumps({"id": tab_id, "author": "", "group": ""}))
    wait_for(lambda: sock.tab._identified, 30.0)


def _assigned(sock) -> list[str]:
    """Draft ids the server told this page to keep (drafts.assign_id's script)."""
    return [
        m.group(1)
        for msg in sock.of_type("RunJavascriptMessage")
        for m in [re.search(r"setItem\('eagle_tuner\.tab', \"([0-9a-f]+)\"\)", msg.get("source", ""))]
        if m
    ]


def test_a_browser_gets_an_httponly_session_cookie_with_the_page(app):
    with urllib.request.urlopen(app.url + "/", timeout=10) as r:
        set_cookie = r.headers.get_all("Set-Cookie") or []
    assert len(set_cookie) == 1, set_cookie
    name, _, rest = set_cookie[0].partition("=")
    value, *flags = rest.split("; ")
    assert name == session_cookie_name(app.port) and len(value) >= 22  # 128 bits, URL-safe base64
    assert {"HttpOnly", "SameSite=Strict", "Path=/"} <= set(flags)
    req = urllib.request.Request(app.url + "/", headers={"Cookie": f"{name}={value}"})
    with urllib.request.urlopen(req, timeout=10) as r:
        assert not r.headers.get_all("Set-Cookie")  # a browser that has one keeps it


def test_a_tabs_id_read_by_another_client_gives_it_nothing_and_fresh_ids_evict_only_its_own(app):
    store = drafts.store_for(app.shared)
    victim_cookie, attacker_cookie = "victim-session-0123456789", "attacker-session-012345678"
    victim = _page(app, victim_cookie)
    try:
        _identify(victim, None)
        vid = victim.tab.browser_id
        assert vid is not None and re.fullmatch(r"[0-9a-f]{32}", vid)  # 128 bits, the server's
        assert wait_for(lambda: _assigned(victim), 30.0) == [vid]
        victim.set_value(element_id(victim.tab.tuning.handles[ROLL]), 500.0)
        wait_for(lambda: victim.tab.session.values()[ROLL] == 500.0, 30.0)
        key = drafts.session_key(victim_cookie)
        wait_for(lambda: store.get(vid, key).current.get(ROLL) == 500.0, 30.0)
    finally:
        victim.close()

    # Another browser session, and a client with no cookie at all, send the victim's id.
    for cookie in (attacker_cookie, None):
        spy = _page(app, cookie)
        try:
            _identify(spy, vid)
            assert spy.tab.browser_id != vid and not spy.tab.restored
            assert spy.tab.session.values()[ROLL] == FILE_ROLL  # the preset's, not the victim's 500
            assert vid not in _assigned(spy)
            if cookie is None:
                assert spy.tab.browser_id is None  # nothing could bring a draft back: none kept
        finally:
            spy.close()

    # 256 fresh ids from one client: three pages through the app, the rest straight to the store.
    attacker = drafts.session_key(attacker_cookie)
    for _ in range(3):
        s = _page(app, attacker_cookie)
        try:
            _identify(s, None)
        finally:
            s.close()
    for _ in range(253):
        store.issue(attacker, drafts.Draft(presets.load("eagle-2018"), presets.load("eagle-2018")))
    print(
        f"\nafter 256 fresh ids from one session: {store.session_count(attacker)} of its drafts kept "
        f"(per session {drafts.PER_SESSION}), {len(store)} in all, the victim's there: "
        f"{store.get(vid, key) is not None}"
    )
    assert store.session_count(attacker) == drafts.PER_SESSION
    assert store.get(vid, key) is not None

    # The victim's own reload (same cookie, the id from its sessionStorage) still restores.
    again = _page(app, victim_cookie)
    try:
        _identify(again, vid)
        assert again.tab.browser_id == vid and again.tab.restored == "the reload"
        assert again.tab.session.values()[ROLL] == 500.0
        assert not _assigned(again)  # it keeps its id
    finally:
        again.close()


def test_fresh_sessions_evict_the_oldest_closed_drafts_never_an_open_tabs():
    # A store of 8 in all, 2 per session: a flood of sessions takes the oldest closed drafts first
    # and never the draft of a tab that is open.
    store = drafts.DraftStore(limit=8, per_session=2)
    d = drafts.Draft(presets.load("eagle-2018"), presets.load("eagle-2018"))
    open_tab = store.issue("a" * 64, d)
    store.hold(open_tab)
    closed = store.issue("b" * 64, d)
    for i in range(100):
        store.issue(f"{i:064x}", d)
    assert store.get(open_tab, "a" * 64) is not None
    assert store.get(closed, "b" * 64) is None and len(store) == 8
    store.release(open_tab)  # closed now, and over nobody's limit: kept until pushed out
    assert store.get(open_tab, "a" * 64) is not None
    # An id is never taken over by another session.
    assert not store.put(open_tab, "c" * 64, d) and store.get(open_tab, "a" * 64) is not None
    assert store.get(open_tab, "c" * 64) is None
