"""A tab's unsaved tuning, kept across a reload of the page (issue 12 item 13).

Each browser tab has an id of its own that survives a reload (web_assets/identity.js keeps it
in the tab's sessionStorage and sends it once per page load, with the author and lab group the
browser last saved with). After every change a tab stores (loaded preset, current preset,
responsiveness) under that id here; a page that reconnects with the id gets them back. Drafts
live in the app's memory, one store per app, at most `LIMIT` of them (the oldest goes first):
they survive a reload, not a restart of the app (Save as keeps a design for good).
"""

from __future__ import annotations

import json
import threading
import weakref
from collections import OrderedDict
from dataclasses import dataclass

from ..core.presets import Preset
from . import frame_cap
from .assets import read_asset

__all__ = ["Draft", "DraftStore", "store_for", "install_identity", "parse_identity", "remember"]

LIMIT = 256


@dataclass(frozen=True)
class Draft:
    loaded: Preset
    current: Preset
    responsiveness: float = 1.0


class DraftStore:
    def __init__(self, limit: int = LIMIT):
        self._lock = threading.Lock()
        self._drafts: OrderedDict[str, Draft] = OrderedDict()
        self._limit = limit

    def put(self, tab_id: str, draft: Draft) -> None:
        with self._lock:
            self._drafts[tab_id] = draft
            self._drafts.move_to_end(tab_id)
            while len(self._drafts) > self._limit:
                self._drafts.popitem(last=False)

    def get(self, tab_id: str) -> Draft | None:
        with self._lock:
            return self._drafts.get(tab_id)


_STORES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_STORES_LOCK = threading.Lock()


def store_for(shared) -> DraftStore:
    """The draft store of one app (its `Shared`); made on first use."""
    with _STORES_LOCK:
        store = _STORES.get(shared)
        if store is None:
            store = _STORES[shared] = DraftStore()
        return store


def install_identity(client, uuid: str) -> bool:
    """Ask the page for its tab id, remembered author and group (sent to the text control `uuid`)."""
    script = read_asset("identity.js").decode("utf-8")
    return frame_cap.run_script(client, f"({script})({json.dumps(uuid)});")


def parse_identity(text) -> tuple[str | None, str, str]:
    """(tab id or None, author, group) from what identity.js sent; anything else gives (None, "", "")."""
    try:
        data = json.loads(text)
    except (TypeError, ValueError):
        return None, "", ""
    if not isinstance(data, dict):
        return None, "", ""
    tab_id = data.get("id")
    tab_id = tab_id if isinstance(tab_id, str) and 0 < len(tab_id) <= 100 else None
    author, group = data.get("author"), data.get("group")
    return (
        tab_id,
        author[:200] if isinstance(author, str) else "",
        group[:64] if isinstance(group, str) else "",
    )


def remember(client, author: str, group: str) -> bool:
    """Have this browser remember the author and group it saved with (localStorage)."""
    a, g = json.dumps(author), json.dumps(group)
    return frame_cap.run_script(
        client,
        "try { localStorage.setItem('eagle_tuner.author', "
        + a
        + "); localStorage.setItem('eagle_tuner.group', "
        + g
        + "); } catch (e) {}",
    )
