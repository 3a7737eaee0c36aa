"""The audit log: every push, revert, arm, disarm, reset, kick and model update, on either side of the link.

One record type, `AuditRecord` (frozen), one line of JSON each in an append-only file (JSON lines,
opened with O_APPEND: concurrent writers never interleave within a line, and nothing is ever
rewritten), plus the last ``capacity`` records in memory for the page (`AuditLog.recent`).

Fields: ``time`` (unix s), ``side`` ("tuner" | "vehicle"), ``action``, ``vehicle``, ``gainset_id``,
``result`` ("applied" | "rejected" | "unreachable" | "ok"), ``code`` (the reject code), ``login``
(the session's lab login, i.e. the group, tuner side: `eagle-tuner lab init`), ``author`` (the
GainSet's own claim), ``source`` ("cli", "tab:<n>", "api" on the tuner; "link" or "local" on the
vehicle), ``detail`` (reason, previous id). Text from the network is cut to 200 characters and made
valid UTF-8 before it is stored.

Where the files go: `default_path` -- ``$EAGLE_TUNER_AUDIT/<role>.jsonl`` if set, else
``$XDG_DATA_HOME/eagle_tuner/audit/<role>.jsonl`` (``~/.local/share/...``); the CLI's
``--audit FILE`` overrides, ``--no-audit`` turns it off. The vehicle cannot tell who sent a query
(Zenoh does not say), so its records carry the set's claimed author and no login; the router's
access control (docs/lab/) is what guarantees that only the vehicle's group could have sent it.
"""

from __future__ import annotations

import collections
import json
import logging
import os
import threading
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Protocol

__all__ = ["AuditRecord", "AuditLog", "default_path", "vehicle_event", "AUDITED_COMMANDS"]

log = logging.getLogger(__name__)

#: commands that change what the vehicle does; ``set_ref`` is a stream from the Fly tab, not logged
AUDITED_COMMANDS = frozenset({"arm", "disarm", "reset", "kick", "model", "set_model"})
_TEXT_MAX = 200


def _text(value: Any) -> str:
    """Valid UTF-8, at most 200 characters: network text never breaks the log or the page showing it."""
    s = value if isinstance(value, str) else ("" if value is None else str(value))
    s = s.encode("utf-8", "replace").decode("utf-8")  # lone surrogates become '?'
    return s if len(s) <= _TEXT_MAX else s[: _TEXT_MAX - 1] + "…"


@dataclass(frozen=True)
class AuditRecord:
    time: float  #: unix s
    side: str  #: "tuner" or "vehicle"
    action: str  #: push, revert, arm, disarm, reset, kick, model
    vehicle: str
    gainset_id: str = ""
    result: str = ""  #: applied, rejected, unreachable, ok
    code: str = ""  #: the reject code, when rejected
    login: str = ""  #: the tuner session's lab login (its group); "" without one
    author: str = ""  #: the GainSet's author field (a claim)
    source: str = ""  #: cli, tab:<n>, api (tuner); link, local (vehicle)
    detail: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.time, (int, float)) or isinstance(self.time, bool):
            raise ValueError(f"time = {self.time!r}: expected unix seconds")
        for f in fields(self):
            if f.name != "time":
                object.__setattr__(self, f.name, _text(getattr(self, f.name)))

    def to_json(self) -> str:
        return json.dumps(asdict(self), ensure_ascii=False, separators=(",", ":"))

    @classmethod
    def from_dict(cls, obj: Any) -> AuditRecord:
        if not isinstance(obj, dict):
            raise ValueError(f"audit record = {type(obj).__name__}: expected an object")
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in obj.items() if k in names})


def default_path(role: str) -> Path:
    """``$EAGLE_TUNER_AUDIT/<role>.jsonl``, else under the user's data dir (module doc)."""
    env = os.environ.get("EAGLE_TUNER_AUDIT")
    if env:
        return Path(env) / f"{role}.jsonl"
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "eagle_tuner" / "audit" / f"{role}.jsonl"


class AuditLog:
    """Append-only JSON-lines log with the last ``capacity`` records in memory. Thread-safe.

    ``path=None`` keeps records in memory only. Opening an existing file loads its last
    ``capacity`` records (lines that are not records are skipped and counted in ``skipped``), so
    the page's history survives a restart. A write that fails (disk full) is logged and counted in
    ``write_errors``; it never fails the push it records.
    """

    def __init__(self, path: str | os.PathLike | None = None, *, capacity: int = 1000):
        if isinstance(capacity, bool) or not isinstance(capacity, int) or not 1 <= capacity <= 1_000_000:
            raise ValueError(f"capacity = {capacity!r}: expected an integer in [1, 1000000]")
        self.path = None if path is None else Path(path)
        self._recent: collections.deque[AuditRecord] = collections.deque(maxlen=capacity)
        self._lock = threading.Lock()
        self._fd: int | None = None
        self.skipped = 0
        self.write_errors = 0
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if self.path.exists():
                self._load_tail(capacity)
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)

    def _load_tail(self, capacity: int) -> None:
        assert self.path is not None
        with open(self.path, encoding="utf-8", errors="replace") as f:
            tail = collections.deque(f, maxlen=capacity)
        for line in tail:
            try:
                self._recent.append(AuditRecord.from_dict(json.loads(line)))
            except (ValueError, TypeError):
                self.skipped += 1

    def append(self, record: AuditRecord) -> AuditRecord:
        data = (record.to_json() + "\n").encode("utf-8")
        with self._lock:
            self._recent.append(record)
            if self._fd is not None:
                try:
                    os.write(self._fd, data)  # one write per line: O_APPEND keeps lines whole
                except OSError as e:
                    self.write_errors += 1
                    log.error("audit log %s: write failed (%s)", self.path, e)
        return record

    def record(self, **kw: Any) -> AuditRecord:
        """Build an `AuditRecord` (``time`` defaults to now) and append it."""
        kw.setdefault("time", time.time())
        return self.append(AuditRecord(**kw))

    def recent(
        self, *, vehicle: str | None = None, action: str | None = None, limit: int | None = None
    ) -> list[AuditRecord]:
        """The records in memory, oldest first, optionally of one vehicle / one action, the last ``limit``."""
        with self._lock:
            out = [
                r
                for r in self._recent
                if (vehicle is None or r.vehicle == vehicle) and (action is None or r.action == action)
            ]
        return out if limit is None else out[-limit:] if limit > 0 else []

    def close(self) -> None:
        with self._lock:
            fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)

    def __enter__(self) -> AuditLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class AuditedNode(Protocol):
    """What `vehicle_event` reads of a vehicle node (link.vehicle.VehicleNode)."""

    name: str
    audit: AuditLog | None


def vehicle_event(node: AuditedNode, action: str, gainset_id: str, result: str, **kw: Any) -> None:
    """The vehicle side's one-line hook: record on ``node.audit`` if it has one; never raises."""
    audit = getattr(node, "audit", None)
    if audit is None or (action not in AUDITED_COMMANDS and action not in ("push", "model", "cmd")):
        return
    if action == "set_model" and result == "ok":
        return  # update_model records it as "model", with the old and new model ids
    try:
        kw.setdefault("source", "link")
        audit.record(
            side="vehicle", action=action, vehicle=node.name, gainset_id=gainset_id, result=result, **kw
        )
    except Exception:  # the audit must never take the vehicle's handler down
        log.exception("audit record failed")
