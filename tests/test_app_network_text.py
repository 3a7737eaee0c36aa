"""One string from the network must not kick everyone.

The attack: a GainSet with ``"author": "\\ud800"`` (a lone surrogate, valid JSON) was applied; the
notification of the new active set made viser's encoder raise and every tab was disconnected
(1011); with ``"preset": "\\ud800"`` every Push click disconnected that tab. Here a foreign
"vehicle" that checks nothing (a raw Zenoh session: liveliness token, a gains queryable, puts on
gains/active and telemetry) sends those strings to an app with two tabs (viser's websocket driven
from Python); both tabs stay connected and show the text cleaned (U+FFFD).
"""

from __future__ import annotations

import json

import pytest
from browser_helpers import ViserSocket, wait_for
from link_helpers import base_protocol_vehicle, gainset, raw_session, wait_subscribed

from eagle_tuner.app._viser_private import element_id
from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.core import presets
from eagle_tuner.link.config import free_loopback_endpoint

pytestmark = pytest.mark.timeout(120)

VEHICLE = "evil-1"


def _bad_gainset(n: int) -> bytes:
    """A GainSet whose text fields are lone surrogates, as JSON escapes (what a foreign vehicle sends)."""
    gs = gainset()
    gs["author"] = "\ud800"
    gs["preset"] = "\ud800<style>*{display:none}</style>"
    gs["id"] = f"{n:016x}"  # a new id each time: the tuner notifies only a change
    return json.dumps(gs).encode()  # ensure_ascii: "\ud800" goes out as the escape sequence


def _telemetry(seq: int) -> bytes:
    return json.dumps(
        {
            "schema": "eagle.telemetry/1",
            "vehicle": VEHICLE,
            "seq": seq,
            "t": seq / 238.0,
            "q": [1.0, 0.0, 0.0, 0.0],
            "w": [0.0, 0.0, 0.0],
            "n_hat": [0.0, 0.0, 0.0],
            "u": [0.0, 0.0, 0.0],
            "q_ref": [1.0, 0.0, 0.0, 0.0],
            "gains_id": "\ud800\x1b[2J",
            "armed": False,
            "thrust": 0.0,
        }
    ).encode()


def _notes(sock) -> list[str]:
    return [f"{n['props']['title']}: {n['props']['body']}" for n in sock.of_type("NotificationShowMessage")]


def _markdowns(sock) -> list[str]:
    out = [m["props"].get("_markdown", "") for m in sock.of_type("GuiMarkdownMessage")]
    out += [u.get("_markdown", "") for u in (m["updates"] for m in sock.of_type("GuiUpdateMessage"))]
    return out


def test_lone_surrogates_from_a_foreign_vehicle_keep_every_tab_connected():
    ep = free_loopback_endpoint()
    # A base-protocol vehicle that checks none of its strings (link_helpers).
    with raw_session(listen=[ep]) as z, base_protocol_vehicle(z, VEHICLE):
        current = {"payload": _bad_gainset(1)}
        queryable = z.declare_queryable(
            f"eagle/{VEHICLE}/gains", lambda q: q.reply(q.key_expr, current["payload"])
        )
        handle = start_app(
            presets.load("eagle-2018"),
            options=AppOptions(port=0, connect=(ep,), sim_vehicle=False, live_sim=False),
        )
        socks = []
        try:
            assert handle.wait_ready(60.0) and handle.shared.link is not None, handle.shared.warm_error
            for _ in range(2):
                before = set(handle.shared.tabs)
                s = ViserSocket(handle.port)
                s.tab = handle.shared.tabs[wait_for(lambda b=before: set(handle.shared.tabs) - b, 10.0).pop()]
                socks.append(s)
            for s in socks:
                wait_for(lambda s=s: s.tab.panels["Vehicle"].vehicle() == VEHICLE, 20.0)
                # the tab knows the vehicle's set (its status shows it): the put below is a change
                wait_for(lambda s=s: f"`{1:016x}`" in s.tab.panels["Vehicle"].status.content, 20.0)
            # The new active set is announced to every tab (once the app's subscription is known
            # here: a put before that would be lost).
            assert wait_subscribed(z, f"eagle/{VEHICLE}/gains/active")
            current["payload"] = _bad_gainset(2)
            z.put(f"eagle/{VEHICLE}/gains/active", current["payload"])
            wait_for(lambda: all(any("new active gains" in x for x in _notes(s)) for s in socks), 20.0)
            stream = handle.shared.link.feed(VEHICLE).stream
            bad0 = stream.stats().bad
            assert wait_subscribed(z, f"eagle/{VEHICLE}/telemetry")  # the app's feed hears them
            for i in range(20):
                z.put(f"eagle/{VEHICLE}/telemetry", _telemetry(i))
            # all 20 parsed (and refused), then whatever that sent each tab has reached it
            wait_for(lambda: stream.stats().bad >= bad0 + 20, 10.0)
            for s in socks:
                s.barrier(s.tab.client)
            for s in socks:
                assert s.alive, f"a tab was disconnected: {s.closed_by!r}"
                note = next(x for x in _notes(s) if "new active gains" in x)
                assert "by \ufffd" in note and "\ud800" not in note
                assert "<style" not in note  # a tag from the network is never markup on the page
            # Push on one tab: the confirmation shows the vehicle's preset; the tab stays.
            tab = socks[0].tab
            socks[0].set_value(element_id(tab.panels["Vehicle"].push), True)
            wait_for(lambda: any("|preset|\ufffd" in m for m in _markdowns(socks[0])), 10.0)
            for s in socks:  # everything queued for each tab since has reached it
                s.barrier(s.tab.client)
            assert all(s.alive for s in socks)
            # Telemetry whose gains_id is not printable text is refused where it is parsed
            # (protocol.messages.parse_telemetry): counted as bad, never on the page, tabs alive.
            tm = handle.shared.link.feed(VEHICLE).latest()
            assert tm is None or "\ud800" not in tm.gains_id
            assert all(s.alive for s in socks)
        finally:
            for s in socks:
                s.close()
            handle.stop()
            queryable.undeclare()


def test_clean_rules():
    from eagle_tuner.app.text import MAX_CHARS, clean, clean_obj

    assert clean("sim-1") == "sim-1"
    assert clean("\ud800x") == "\ufffdx"
    assert clean("😀") == "😀"  # a real character outside the BMP is kept
    assert clean("a\nb\x00c\x1b\u202ed") == "a b c  d"
    assert clean("<img src=x onerror=alert(1)>") == "\u2039img src=x onerror=alert(1)>"
    assert clean("|u| <= 1000 and a < b") == "|u| <= 1000 and a < b"
    assert len(clean("x" * 10**7)) == MAX_CHARS
    gs = {"id": "ab", "K": [[1.0, 2.0]], "author": "ok"}
    assert clean_obj(gs) is gs  # nothing to change: no copy
    bad = clean_obj({"id": "ab", "meta": {"who": ["\udfff"]}})
    assert bad == {"id": "ab", "meta": {"who": ["\ufffd"]}}


def test_the_page_client_writes_out_each_method_of_the_tuner_it_passes_on():
    """PageClient proxies nothing by name: each method it offers is written out (typed, cleaned
    where the network's text comes back), calls the TunerClient method of the same name, and takes
    parameters that method has; so a call the app makes that the client lacks is a mypy error."""
    import inspect

    from eagle_tuner.app.linkhub import PageClient
    from eagle_tuner.link.tuner import TunerClient

    assert "__getattr__" not in vars(PageClient)
    offered = [n for n, m in vars(PageClient).items() if callable(m) and not n.startswith("_")]
    assert {"push", "revert", "info", "active_gains", "command", "vehicles", "close"} <= set(offered)
    for name in offered:
        theirs = inspect.signature(getattr(TunerClient, name)).parameters
        ours = inspect.signature(getattr(PageClient, name)).parameters
        extra = [p for p in ours if p not in theirs and ours[p].kind != inspect.Parameter.VAR_KEYWORD]
        kw = any(p.kind == inspect.Parameter.VAR_KEYWORD for p in theirs.values())
        assert kw or not extra, f"PageClient.{name} takes {extra}, TunerClient.{name} does not"


def test_the_page_client_cleans_answers_and_errors():
    from eagle_tuner.app.linkhub import PageClient
    from eagle_tuner.link.tuner import Unreachable

    class Tuner:  # the two ways text reaches the page: an answer, an exception's message
        prefix = "eagle"

        def last_known_good(self, name):
            return {"id": "\ud800", "author": name}

        def info(self, name, *, timeout=1.0):
            raise Unreachable(f"{name}: no answer \udfff")

    page = PageClient(Tuner())
    assert page.last_known_good("sim-1") == {"id": "\ufffd", "author": "sim-1"}
    with pytest.raises(Unreachable, match="no answer \ufffd"):
        page.info("sim-1")


def test_a_message_viser_cannot_encode_never_drops_the_tab():
    """The last line (app/_viser_private.guard_text): whatever path a bad string or a huge integer
    takes to a tab, that tab and the others stay connected."""
    handle = start_app(
        presets.load("eagle-2018"),
        options=AppOptions(port=0, connect=(), sim_vehicle=False, live_sim=False),
    )
    socks = []
    try:
        for _ in range(2):
            before = set(handle.shared.tabs)
            s = ViserSocket(handle.port)
            s.tab = handle.shared.tabs[wait_for(lambda b=before: set(handle.shared.tabs) - b, 10.0).pop()]
            socks.append(s)
        tab = socks[0].tab
        tab.client.add_notification("bad \ud800 title", "body \udfff")
        md = tab.client.gui.add_markdown("a \ud800 b")
        n = tab.client.gui.add_number("n", initial_value=1)
        n.value = 10**30  # beyond msgpack's 64-bit integers
        handle.server.gui.add_markdown("to everyone \ud800")  # the broadcast
        wait_for(lambda: any("\ufffd" in x for x in _notes(socks[0])), 10.0)
        wait_for(lambda: any("to everyone \ufffd" in m for m in _markdowns(socks[1])), 10.0)
        for s in socks:  # the huge number and all else queued for each tab has reached it
            s.barrier(s.tab.client)
        assert all(s.alive for s in socks), [s.closed_by for s in socks]
        assert any(m.get("uuid") == element_id(md) for m in socks[0].of_type("GuiMarkdownMessage"))
    finally:
        for s in socks:
            s.close()
        handle.stop()
