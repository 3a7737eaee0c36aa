"""A tab's unsaved tuning, kept across a reload of the page and a restart of the app (issue 12 item 13).

Each browser tab has an id of its own that survives a reload (web_assets/identity.js keeps it
in the tab's sessionStorage and sends it once per page load, with the author and lab group the
browser last saved with). After every change a tab stores (loaded preset, current preset,
responsiveness) under that id here; a page that reconnects with the id gets them back. The store
keeps at most `LIMIT` drafts (the oldest goes first) in the app's memory and, when the app was
given a file (`eagle-tuner app` does by default: `default_path`), in that file too: a tab left
open while the app restarts reconnects to its own tuning instead of the preset's values.

The file (JSON, written whole to a temporary file and renamed, so a crash leaves the old one):
``{"format": "eagle_tuner.drafts/1", "drafts": [{"id", "saved" (unix s), "loaded", "current"
(preset TOML, core.presets.dumps), "responsiveness"}]}``, oldest first. Writes follow a change
by at most `WRITE_DELAY_S` (many changes a second cost one write) and `close()` writes what is
pending. A file that cannot be read is moved aside (``<name>.unreadable-<unix s>``, logged) and
the app starts with no drafts; an entry that no longer loads (a preset rule changed) is skipped
and logged. Drafts older than `MAX_AGE_S` are not loaded. Save as keeps a design for good.
"""

from __future__ import annotations

import json
import logging
import math
import os
import tempfile
import threading
import time
import weakref
from collections import OrderedDict
from dataclasses import dataclass, replace
from pathlib import Path

from ..core.presets import Preset, dumps, loads
from . import frame_cap
from .assets import read_asset

__all__ = [
    "Draft",
    "DraftStore",
    "default_path",
    "check_file",
    "store_for",
    "close_store",
    "install_identity",
    "parse_identity",
    "remember",
]

log = logging.getLogger(__name__)

LIMIT = 256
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


def default_path(port: int) -> Path:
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


class DraftStore:
    """The drafts of one app, by browser tab id; kept in `path` too when given (module doc)."""

    def __init__(self, limit: int = LIMIT, *, path: str | os.PathLike | None = None):
        self._lock = threading.Lock()
        self._drafts: OrderedDict[str, tuple[Draft, float]] = OrderedDict()  # id -> (draft, saved)
        self._limit = limit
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

    def put(self, tab_id: str, draft: Draft) -> None:
        with self._lock:
            self._drafts[tab_id] = (replace(draft, from_file=False), time.time())
            self._drafts.move_to_end(tab_id)
            while len(self._drafts) > self._limit:
                self._drafts.popitem(last=False)
        if self.path is not None:
            self._dirty.set()  # the writer serializes it (a slider drag pays nothing here)

    def get(self, tab_id: str) -> Draft | None:
        with self._lock:
            got = self._drafts.get(tab_id)
            return None if got is None else got[0]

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
                tab_id, saved, draft = _entry(entry, i)
            except (ValueError, TypeError) as e:  # PresetError is a ValueError
                skipped += 1
                log.warning("drafts file %s: drafts[%d] skipped: %s", self.path, i, e)
                continue
            if now - saved <= MAX_AGE_S:
                self._drafts[tab_id] = (draft, saved)
                self._drafts.move_to_end(tab_id)
                self._texts[tab_id] = (draft, entry["loaded"], entry["current"])
        while len(self._drafts) > self._limit:
            self._drafts.popitem(last=False)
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
            items = [(tab_id, d, saved) for tab_id, (d, saved) in self._drafts.items()]
        texts, entries = {}, []
        for tab_id, d, saved in items:
            cached = self._texts.get(tab_id)
            if cached is None or cached[0] is not d:
                cached = (d, dumps(d.loaded), dumps(d.current))
            texts[tab_id] = cached
            entries.append(
                {
                    "id": tab_id,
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


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:59] + "…"


def _entry(entry, i: int) -> tuple[str, float, Draft]:
    """(tab id, saved, Draft) of one entry of the file; ValueError naming the field otherwise."""
    if not isinstance(entry, dict):
        raise ValueError(f"drafts[{i}] = {_short(entry)}: expected an object")
    tab_id, saved, resp = entry.get("id"), entry.get("saved"), entry.get("responsiveness")
    if not isinstance(tab_id, str) or not 0 < len(tab_id) <= 100:
        raise ValueError(f"drafts[{i}].id = {_short(tab_id)}: expected a tab id (1-100 characters)")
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
    return tab_id, float(saved), Draft(presets[0], presets[1], float(resp), from_file=True)


_STORES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_STORES_LOCK = threading.Lock()


def store_for(shared) -> DraftStore:
    """The draft store of one app (its `Shared`, whose options name the file); made on first use."""
    with _STORES_LOCK:
        store = _STORES.get(shared)
        if store is None:
            store = _STORES[shared] = DraftStore(path=shared.options.drafts_file)
        return store


def close_store(shared) -> None:
    """Write the app's pending drafts and stop its writer (the app's stop); no-op if none was made."""
    with _STORES_LOCK:
        store = _STORES.get(shared)
    if store is not None:
        store.close()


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
