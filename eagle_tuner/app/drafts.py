"""A tab's unsaved tuning, kept across a reload of the page and a restart of the app.

Each browser tab has a draft id that survives a reload (web_assets/identity.js keeps it in the
tab's sessionStorage and sends it once per page load, with the author and lab group the browser
last saved with). The id is the server's, never the page's choice: 128 random bits
(`secrets.token_hex(16)`) issued by `DraftStore.issue` and bound to the browser's session, the
HttpOnly cookie ``eagle_tuner_session_<port>`` the app sets on its page (app/access.py
`new_session`; the store keeps a SHA-256 of it, never the cookie). A page that sends an id comes
back to that draft only when the id is bound to the session its websocket carries; any other id
(unknown, evicted, another browser's) gets a fresh one, which the server hands to the page
(`assign_id`). So knowing a tab's id reads nothing, and a page without the cookie keeps no draft
(nothing could ever bring it back).

After every change a tab stores (loaded preset, current preset, responsiveness) under its id. The
store keeps at most `PER_SESSION` drafts per browser session and `LIMIT` in all (the oldest go
first; the session holding the most gives first, so one client opening tab after tab evicts its
own drafts, not anyone else's; a draft whose tab is open is never evicted), in the app's memory
and, when the app was given a file (`eagle-tuner app` does by default: `default_drafts_path`), in that
file too: a tab left open while the app restarts reconnects to its own tuning instead of the
preset's values.

The file (JSON, written whole to a temporary file and renamed, so a crash leaves the old one):
``{"format": "eagle_tuner.drafts/1", "drafts": [{"id", "session" (SHA-256 of the session cookie,
hex), "saved" (unix s), "loaded", "current" (preset TOML, core.presets.dumps), "responsiveness"}]}``,
oldest first. Writes follow a change by at most `WRITE_DELAY_S` (many changes a second cost one
write) and `close()` writes what is pending. A file that cannot be read is moved aside
(``<name>.unreadable-<unix s>``, logged) and the app starts with no drafts; an entry that no longer
loads (a preset rule changed, or written before drafts were bound to a session) is skipped and
logged. Drafts older than `MAX_AGE_S` are not loaded. Save as keeps a design for good.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import re
import secrets
import tempfile
import threading
import time
import weakref
from collections import OrderedDict
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from ..core.presets import Preset, dumps, loads
from . import frame_cap
from .assets import read_asset

if TYPE_CHECKING:
    import viser

    from .options import AppOptions

__all__ = [
    "Draft",
    "DraftStore",
    "default_drafts_path",
    "check_file",
    "store_for",
    "close_store",
    "install_identity",
    "parse_identity",
    "remember",
    "assign_id",
    "session_key",
    "LIMIT",
    "PER_SESSION",
]

log = logging.getLogger(__name__)

LIMIT = 1024  #: drafts in all (each ~8 KB of presets)
PER_SESSION = 16  #: drafts per browser session: a browser's open tabs and their recent reloads
FORMAT = "eagle_tuner.drafts/1"
WRITE_DELAY_S = 0.5  #: a change reaches the file at most this long after it was made
MAX_AGE_S = 30 * 86400.0  #: drafts not touched for 30 days are not loaded again


@dataclass(frozen=True)
class Draft:
    loaded: Preset
    current: Preset
    responsiveness: float = 1.0
    #: read from the app's file at start (the app restarted since the tab last changed it)
    from_file: bool = False


def default_drafts_path(port: int) -> Path:
    """``$EAGLE_TUNER_DRAFTS/app-<port>.json`` if set, else under the user's data dir
    (``$XDG_DATA_HOME``, ``~/.local/share``) ``eagle_tuner/drafts/app-<port>.json``: one file per
    port, so two apps on one machine never write over each other's drafts."""
    env = os.environ.get("EAGLE_TUNER_DRAFTS")
    if env:
        root = Path(env)
    else:
        base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
        root = Path(base) / "eagle_tuner" / "drafts"
    return root / f"app-{int(port)}.json"


def check_file(path: str | os.PathLike) -> None:
    """ValueError unless `path` is absent or a drafts file (its ``format``): a file the user named
    by mistake (a preset, a log) is refused before the app starts, never moved aside."""
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{p}: a folder; expected a file or 'off'")
    if not p.exists():
        return
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise ValueError(
            f"{p}: not a drafts file ({e}); expected format {FORMAT!r}, another file or 'off'"
        ) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValueError(f"{p}: not a drafts file; expected format {FORMAT!r}, another file or 'off'")


_ID = re.compile(r"^[0-9a-f]{32}$")
_SESSION = re.compile(r"^[0-9a-f]{64}$")


def session_key(cookie: str | None) -> str | None:
    """What the store binds drafts to for a session cookie's value: its SHA-256 (hex); None for no
    cookie (the page then keeps no draft)."""
    if not cookie:
        return None
    return hashlib.sha256(cookie.encode("utf-8", "replace")).hexdigest()


class DraftStore:
    """The drafts of one app, by server-issued id bound to a browser session; kept in `path` too
    when given (module doc)."""

    def __init__(
        self, limit: int = LIMIT, *, per_session: int = PER_SESSION, path: str | os.PathLike | None = None
    ):
        self._lock = threading.Lock()
        # id -> (draft, saved, session); least recently changed first
        self._drafts: OrderedDict[str, tuple[Draft, float, str]] = OrderedDict()
        self._by_session: dict[str, OrderedDict[str, None]] = {}  # session -> its ids, oldest first
        self._held: dict[str, int] = {}  # id -> open tabs showing it: never evicted
        self._limit = limit
        self._per_session = per_session
        self.evicted = 0  #: drafts evicted for the limits (tests, logs)
        # The writer thread's own cache: id -> (draft, loaded TOML, current TOML), so a write
        # serializes only the drafts that changed since the last one, off the caller's thread.
        self._texts: dict[str, tuple[Draft, str, str]] = {}
        self._last_text: str | None = None  # what the file holds (skip a write that changes nothing)
        self.path = None if path is None else Path(path)
        self._dirty = threading.Event()
        self._closed = threading.Event()
        self._writer: threading.Thread | None = None
        if self.path is not None:
            self._read()
            self._writer = threading.Thread(target=self._write_loop, name="eagle-drafts", daemon=True)
            self._writer.start()

    def issue(self, session: str, draft: Draft) -> str:
        """A fresh id (128 random bits, hex) for `draft`, bound to `session`."""
        while True:
            tab_id = secrets.token_hex(16)
            with self._lock:
                if tab_id in self._drafts:
                    continue
                self._set(tab_id, session, draft, time.time())
            break
        if self.path is not None:
            self._dirty.set()
        return tab_id

    def put(self, tab_id: str, session: str, draft: Draft) -> bool:
        """Keep `draft` under `tab_id`; False (nothing changed) if that id is another session's."""
        with self._lock:
            got = self._drafts.get(tab_id)
            if got is not None and got[2] != session:
                return False
            self._set(tab_id, session, draft, time.time())
        if self.path is not None:
            self._dirty.set()  # the writer serializes it (a slider drag pays nothing here)
        return True

    def get(self, tab_id: str | None, session: str | None) -> Draft | None:
        """The draft under `tab_id` if it is bound to `session`, else None (whoever else asks)."""
        if not tab_id or not session:
            return None
        with self._lock:
            got = self._drafts.get(tab_id)
            return None if got is None or got[2] != session else got[0]

    def hold(self, tab_id: str) -> None:
        """An open tab shows this draft: it is not evicted until `release`."""
        with self._lock:
            self._held[tab_id] = self._held.get(tab_id, 0) + 1

    def release(self, tab_id: str) -> None:
        with self._lock:
            n = self._held.get(tab_id, 0) - 1
            if n > 0:
                self._held[tab_id] = n
            else:
                self._held.pop(tab_id, None)
            self._evict()

    def session_count(self, session: str) -> int:
        """Drafts bound to `session` (tests)."""
        with self._lock:
            return len(self._by_session.get(session, ()))

    def __len__(self) -> int:
        with self._lock:
            return len(self._drafts)

    # -- under the lock ------------------------------------------------------------------------------
    def _set(self, tab_id: str, session: str, draft: Draft, saved: float, *, from_file: bool = False) -> None:
        self._drafts[tab_id] = (draft if from_file else replace(draft, from_file=False), saved, session)
        self._drafts.move_to_end(tab_id)
        ids = self._by_session.setdefault(session, OrderedDict())
        ids[tab_id] = None
        ids.move_to_end(tab_id)
        self._evict(session)

    def _drop(self, tab_id: str) -> None:
        _, _, session = self._drafts.pop(tab_id)
        ids = self._by_session[session]
        del ids[tab_id]
        if not ids:
            del self._by_session[session]
        self.evicted += 1

    def _oldest_free(self, session: str) -> str | None:
        return next((i for i in self._by_session.get(session, ()) if i not in self._held), None)

    def _evict(self, session: str | None = None) -> None:
        """The limits (module doc): the session just changed first, then the one holding the most."""
        if session is not None:
            while len(self._by_session.get(session, ())) > self._per_session:
                victim = self._oldest_free(session)
                if victim is None:
                    break
                self._drop(victim)
        while len(self._drafts) > self._limit:
            # The session with the most drafts that has one to give (ties: the older draft goes).
            best: tuple[int, float, str] | None = None
            for s, ids in self._by_session.items():
                victim = self._oldest_free(s)
                if victim is None:
                    continue
                key = (len(ids), -self._drafts[victim][1], victim)
                if best is None or key[:2] > best[:2]:
                    best = key
            if best is None:
                break  # every draft is an open tab's: bounded by the tabs
            self._drop(best[2])

    def close(self) -> None:
        """Write what is pending and stop the writer (the app's stop)."""
        self._closed.set()
        self._dirty.set()
        if self._writer is not None:
            self._writer.join(timeout=5.0)

    # -- the file ----------------------------------------------------------------------------------
    def _read(self) -> None:
        assert self.path is not None
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
            if not isinstance(data, dict) or data.get("format") != FORMAT:
                raise ValueError(f"format = {_short(data)}: expected {FORMAT!r}")
            entries = data.get("drafts")
            if not isinstance(entries, list):
                raise ValueError(f"drafts = {_short(entries)}: expected a list")
        except FileNotFoundError:
            return
        except (OSError, ValueError) as e:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
            aside = self.path.with_name(f"{self.path.name}.unreadable-{int(time.time())}")
            try:
                os.replace(self.path, aside)
            except OSError:
                aside = self.path
            log.warning(
                "drafts file %s: cannot read it (%s); kept as %s, starting with none", self.path, e, aside
            )
            return
        now, skipped = time.time(), 0
        for i, entry in enumerate(entries):
            try:
                tab_id, session, saved, draft = _entry(entry, i)
            except (ValueError, TypeError) as e:  # PresetError is a ValueError
                skipped += 1
                log.warning("drafts file %s: drafts[%d] skipped: %s", self.path, i, e)
                continue
            if now - saved <= MAX_AGE_S:
                self._set(tab_id, session, draft, saved, from_file=True)
                self._texts[tab_id] = (draft, entry["loaded"], entry["current"])
        self.evicted = 0
        if skipped:
            self._dirty.set()  # rewrite without what no longer loads

    def _write_loop(self) -> None:
        while True:
            self._dirty.wait()
            if not self._closed.is_set():
                self._closed.wait(WRITE_DELAY_S)  # changes within the delay share one write
            self._dirty.clear()
            self._write()
            if self._closed.is_set():
                return

    def _write(self) -> None:
        assert self.path is not None
        with self._lock:
            items = [(tab_id, d, saved, session) for tab_id, (d, saved, session) in self._drafts.items()]
        texts, entries = {}, []
        for tab_id, d, saved, session in items:
            cached = self._texts.get(tab_id)
            if cached is None or cached[0] is not d:
                cached = (d, dumps(d.loaded), dumps(d.current))
            texts[tab_id] = cached
            entries.append(
                {
                    "id": tab_id,
                    "session": session,
                    "saved": saved,
                    "loaded": cached[1],
                    "current": cached[2],
                    "responsiveness": d.responsiveness,
                }
            )
        self._texts = texts  # drafts gone from the store leave the cache too
        text = json.dumps({"format": FORMAT, "drafts": entries}, ensure_ascii=False)
        if text == self._last_text:
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", dir=self.path.parent)
            try:
                with os.fdopen(fd, "w", encoding="utf-8") as f:
                    f.write(text)
                os.replace(tmp, self.path)
                self._last_text = text
            except BaseException:
                os.unlink(tmp)
                raise
        except OSError as e:  # a full or read-only disk: the drafts stay in memory, said once a write
            log.error("drafts file %s: write failed (%s); drafts kept in memory only", self.path, e)


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:59] + "…"


def _entry(entry: object, i: int) -> tuple[str, str, float, Draft]:
    """(id, session, saved, Draft) of one entry of the file; ValueError naming the field otherwise."""
    if not isinstance(entry, dict):
        raise ValueError(f"drafts[{i}] = {_short(entry)}: expected an object")
    tab_id, saved, resp = entry.get("id"), entry.get("saved"), entry.get("responsiveness")
    session = entry.get("session")
    if not isinstance(tab_id, str) or not _ID.match(tab_id):
        raise ValueError(
            f"drafts[{i}].id = {_short(tab_id)}: expected a draft id (32 hex digits, the server's)"
        )
    if not isinstance(session, str) or not _SESSION.match(session):
        raise ValueError(
            f"drafts[{i}].session = {_short(session)}: expected the SHA-256 of a browser session "
            "(64 hex digits; a draft written before drafts were bound to one)"
        )
    if isinstance(saved, bool) or not isinstance(saved, (int, float)) or not math.isfinite(saved):
        raise ValueError(f"drafts[{i}].saved = {_short(saved)}: expected unix seconds")
    if isinstance(resp, bool) or not isinstance(resp, (int, float)) or not (math.isfinite(resp) and resp > 0):
        raise ValueError(f"drafts[{i}].responsiveness = {_short(resp)}: expected a positive number")
    presets = []
    for key in ("loaded", "current"):
        text = entry.get(key)
        if not isinstance(text, str):
            raise ValueError(f"drafts[{i}].{key} = {_short(text)}: expected preset TOML text")
        presets.append(loads(text, path=f"drafts[{i}].{key}"))
    return tab_id, session, float(saved), Draft(presets[0], presets[1], float(resp), from_file=True)


class DraftHost(Protocol):
    """What the draft store uses of the app (server.Shared, a Protocol: the server imports this module)."""

    @property
    def options(self) -> AppOptions: ...


_STORES: weakref.WeakKeyDictionary[DraftHost, DraftStore] = weakref.WeakKeyDictionary()
_STORES_LOCK = threading.Lock()


def store_for(shared: DraftHost) -> DraftStore:
    """The draft store of one app (its `Shared`, whose options name the file); made on first use."""
    with _STORES_LOCK:
        store = _STORES.get(shared)
        if store is None:
            store = _STORES[shared] = DraftStore(path=shared.options.drafts_file)
        return store


def close_store(shared: DraftHost) -> None:
    """Write the app's pending drafts and stop its writer (the app's stop); no-op if none was made."""
    with _STORES_LOCK:
        store = _STORES.get(shared)
    if store is not None:
        store.close()


def install_identity(client: viser.ClientHandle, uuid: str) -> bool:
    """Ask the page for its tab id, remembered author and group (sent to the text control `uuid`)."""
    script = read_asset("identity.js").decode("utf-8")
    return frame_cap.run_script(client, f"({script})({json.dumps(uuid)});")


def parse_identity(text: str | bytes) -> tuple[str | None, str, str]:
    """(tab id or None, author, group) from what identity.js sent; anything else gives (None, "", "")."""
    try:
        data = json.loads(text)
    except (TypeError, ValueError):
        return None, "", ""
    if not isinstance(data, dict):
        return None, "", ""
    tab_id = data.get("id")
    tab_id = tab_id if isinstance(tab_id, str) and _ID.match(tab_id) else None
    author, group = data.get("author"), data.get("group")
    return (
        tab_id,
        author[:200] if isinstance(author, str) else "",
        group[:64] if isinstance(group, str) else "",
    )


def assign_id(client: viser.ClientHandle, tab_id: str) -> bool:
    """Give the page the draft id the server issued it (kept in the tab's sessionStorage)."""
    return frame_cap.run_script(
        client, "try { sessionStorage.setItem('eagle_tuner.tab', " + json.dumps(tab_id) + "); } catch (e) {}"
    )


def remember(client: viser.ClientHandle, author: str, group: str) -> bool:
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
