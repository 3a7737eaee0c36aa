"""Which GainSet was active on each vehicle, when, and who put it there: the page's push history.

Built from what this app knows: pushes made through it (`expect` before a push,
with the tab that made it) and every active set the vehicles announce (`observe`, from
`gains/active` and from queries). A set the app did not push is attributed to "elsewhere" (the
CLI or another tuner); the set a vehicle already ran when first seen says so. Entries are in the
order the sets became active; the same set made active again is a new entry. Thread-safe: Zenoh
callbacks and tab threads call it. A lab-wide audit log (link/audit.py, when present) is the
vehicle-side record; this one is what the page saw, which needs no support from the vehicle.

Model updates (the vehicle's ``set_model``, docs/protocol.md) are kept beside the sets
(`ModelEntry`): the ones this app sent (`expect_model` + `observe_model` with the ack), and the
changes of the model id a vehicle announces in its info (the CLI's ``--set-model``, a restart).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["HistoryEntry", "ModelEntry", "PushHistory", "FIRST_SEEN", "ELSEWHERE", "RESTARTED"]

FIRST_SEEN = "already active when first seen"
ELSEWHERE = "elsewhere (CLI or another tuner)"
RESTARTED = "the vehicle (restarted: back to its own model)"


@dataclass(frozen=True)
class HistoryEntry:
    since: float  #: Unix time (s) this app learned the set became active
    gainset: dict
    by: str  #: "tab 3", FIRST_SEEN or ELSEWHERE

    @property
    def id(self) -> str:
        return str(self.gainset.get("id", ""))

    @property
    def preset(self) -> str:
        return str(self.gainset.get("preset") or "")

    @property
    def author(self) -> str:
        return str(self.gainset.get("author") or "")


@dataclass(frozen=True)
class ModelEntry:
    """The vehicle's model changed from `previous_id` to `model_id` (seen at `since`, Unix s)."""

    since: float
    model_id: str
    previous_id: str
    source: str  #: what the vehicle (or this app's command) says the model came from
    by: str  #: "tab 3", ELSEWHERE or RESTARTED
    params: dict | None = None  #: core.params sections, when this app sent them


class PushHistory:
    """Per-vehicle history, oldest first, at most `limit` entries a vehicle."""

    def __init__(self, limit: int = 100, clock: Callable[[], float] = time.time) -> None:
        self._limit = int(limit)
        self._clock = clock
        self._lock = threading.Lock()
        self._entries: dict[str, list[HistoryEntry]] = {}
        self._pending: dict[tuple[str, str], str] = {}
        self._models: dict[str, list[ModelEntry]] = {}
        self._model_now: dict[str, str] = {}  # the last model id seen per vehicle
        self._model_pending: dict[tuple[str, str], tuple[str, dict | None]] = {}

    def expect(self, vehicle: str, gainset: dict, by: str) -> None:
        """A push of `gainset` by `by` is about to be sent: attribute its announcement to it."""
        with self._lock:
            self._pending[(vehicle, str(gainset.get("id", "")))] = by

    def done(self, vehicle: str, gainset: dict) -> None:
        """The push is over (applied, rejected or unreachable): drop an unused expectation."""
        with self._lock:
            self._pending.pop((vehicle, str(gainset.get("id", ""))), None)

    def observe(self, vehicle: str, gainset: dict | None) -> bool:
        """`gainset` is the vehicle's active set now; True if that is a change (a new entry)."""
        if not isinstance(gainset, dict) or not isinstance(gainset.get("id"), str):
            return False
        gid = gainset["id"]
        with self._lock:
            entries = self._entries.setdefault(vehicle, [])
            if entries and entries[-1].id == gid:
                return False
            by = self._pending.pop((vehicle, gid), None)
            if by is None:
                by = ELSEWHERE if entries else FIRST_SEEN
            entries.append(HistoryEntry(self._clock(), dict(gainset), by))
            del entries[: -self._limit]
            return True

    def seed(self, vehicle: str, gainset: dict | None) -> bool:
        """The vehicle's active set as a tab learned it by query: recorded only as the first entry.
        (Later changes come through `observe` in the order the link delivers them; a value a tab
        read a moment ago could otherwise land after a newer announcement.)"""
        with self._lock:
            if self._entries.get(vehicle):
                return False
        return self.observe(vehicle, gainset)

    def entries(self, vehicle: str) -> list[HistoryEntry]:
        with self._lock:
            return list(self._entries.get(vehicle, ()))

    # -- model updates ---------------------------------------------------------------------------
    def expect_model(self, vehicle: str, model_id: str, by: str, params: dict | None) -> None:
        """A ``set_model`` giving `model_id` is about to be sent by `by` with `params`."""
        with self._lock:
            self._model_pending[(vehicle, model_id)] = (by, params)

    def observe_model(
        self, vehicle: str, model_id: str, source: str = "", *, updates: int | None = None
    ) -> bool:
        """`model_id` is the vehicle's model now (from its info or a ``set_model`` ack); True if that
        is a change (a new entry). The first model seen of a vehicle is its baseline, not an entry."""
        if not isinstance(model_id, str) or not model_id:
            return False
        with self._lock:
            previous = self._model_now.get(vehicle)
            self._model_now[vehicle] = model_id
            pending = self._model_pending.pop((vehicle, model_id), None)
            if previous == model_id or (previous is None and pending is None):
                return False
            by, params = pending if pending is not None else (ELSEWHERE if updates != 0 else RESTARTED, None)
            entries = self._models.setdefault(vehicle, [])
            entries.append(ModelEntry(self._clock(), model_id, previous or "", source, by, params))
            del entries[: -self._limit]
            return True

    def model_done(self, vehicle: str, model_id: str) -> None:
        """The ``set_model`` is over: drop an unused expectation (refused or unanswered)."""
        with self._lock:
            self._model_pending.pop((vehicle, model_id), None)

    def models(self, vehicle: str) -> list[ModelEntry]:
        """The model updates seen on `vehicle`, oldest first."""
        with self._lock:
            return list(self._models.get(vehicle, ()))

    def sent_params(self) -> list[tuple[str, dict]]:
        """(model id, parameters) of every model update this app sent, newest first."""
        with self._lock:
            return [
                (e.model_id, e.params)
                for entries in self._models.values()
                for e in reversed(entries)
                if e.params is not None
            ]
