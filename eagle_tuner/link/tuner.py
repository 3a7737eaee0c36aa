"""The tuner end of docs/protocol.md: `TunerClient`, used by the app and the CLI.

Push semantics: `push(name, gainset, timeout=T, retries=R)` sends the same bytes (so the same id)
up to R + 1 times within T seconds in total, each attempt waiting T / (R + 1) for the reply. The
vehicle's idempotency (re-sending the active id is `applied` again) makes a retry after a lost ack
safe. The outcome is exactly one of

- ``applied``: the vehicle acked (``id``, ``previous_id`` as the vehicle reported them);
- ``rejected``: the vehicle's reject, with its ``code`` and ``reason`` (never retried: it would
  be rejected again);
- ``unreachable``: no vehicle answered within T (not alive, killed mid-push, link down).

Last known good: before a push is applied the client remembers the set that was active on the
vehicle; `revert(name)` pushes that one back (a stack, so repeated reverts walk back in history).

Callbacks (`on_gains_changed`, `on_vehicles_changed`) run on Zenoh's threads: keep them quick and
thread-safe (post to your own queue).

Identity (link/identity.py): for every vehicle that comes alive the client asks ``info`` (all
answers, not one) for the key the vehicle announced, and hands it to that vehicle's telemetry
streams, which then drop what that key did not sign (counted as spoofed).

Announcements (``gains/active`` puts, the replies of ``gains`` and ``info``: what the page shows as
the active set, the arm state and the model) are believed only from the verified key and only
when their signed seq is newer than the last one believed of that kind (``active`` for the first
two, ``info``): anything else is ignored and counted in `spoofed_gains` / `spoofed_info`, a
replayed old ``gains/active`` included. Until the key is known, ``gains/active`` puts wait (the
last `STASH` per vehicle) and are judged once it is; a vehicle that announces no key (the base
protocol) is believed as before, as its telemetry is. When a vehicle comes back with a new key its
active set is asked afresh, so a put missed meanwhile is not missed for good.

``busy`` (the vehicle's rate limit): a push or command waits the reject's ``retry_after_s`` and
tries again while its timeout allows (not counted as a retry); otherwise it is the answer.
"""

from __future__ import annotations

import collections
import json
import logging
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any, Literal, TypeAlias

import zenoh

from ..protocol.messages import (
    Ack,
    Keys,
    MessageError,
    VehicleInfo,
    check_vehicle_name,
    cmd_message,
    decode,
    encode,
    parse_info,
    parse_push_reply,
    retry_after,
)
from . import registry
from .audit import AUDITED_COMMANDS, AuditLog
from .config import LinkConfig, build_config, is_connected, open_session, wait_connected
from .identity import Verifier, attachment_bytes, identity_of
from .stream import TelemetryStream

__all__ = ["TunerClient", "PushResult", "Unreachable", "CommandRejected", "STASH"]

STASH = 8  #: gains/active puts kept per vehicle while its key is not known yet

#: (info, announced key, payload, attachment) of one well-formed info reply
_Found: TypeAlias = tuple[VehicleInfo, str | None, bytes, bytes | None]

_JSON = "application/json"


class Unreachable(ConnectionError):
    """No vehicle of that name answered in time."""


class CommandRejected(ValueError):
    def __init__(self, code: str, reason: str, retry_after_s: float | None = None):
        self.code = code
        self.reason = reason
        self.retry_after_s = retry_after_s  #: with code ``busy``: s until the vehicle takes one
        super().__init__(f"{code}: {reason}")


@dataclass(frozen=True)
class PushResult:
    status: Literal["applied", "rejected", "unreachable"]
    id: str
    code: str = ""
    reason: str = ""
    previous_id: str = ""
    attempts: int = 0
    rtt: float | None = None  #: s, send to reply of the answered attempt
    retry_after_s: float | None = None  #: with code ``busy``: s until the vehicle takes one again

    @property
    def exit_code(self) -> int:
        """The CLI's exit code: 0 applied, 1 rejected, 3 unreachable."""
        return {"applied": 0, "rejected": 1, "unreachable": 3}[self.status]


class TunerClient:
    """A tuner's session on the link. ``link`` defaults to connecting to the vehicles this user runs
    on this machine (link/registry.py).

    Keeps, from liveliness and ``gains/active``, the set of alive vehicles and each one's active
    GainSet, so several tuners (or app tabs) learn of each other's pushes.
    """

    def __init__(self, link: LinkConfig | None = None, *, audit: AuditLog | None = None, source: str = "api"):
        """``audit``: where push, revert and command results are recorded (link/audit.py);
        ``source``: who drives this client, recorded with each ("cli", "api"; a tab passes its own)."""
        if link is None:
            link = LinkConfig(connect=registry.endpoints("vehicle"))
        self.link = link
        self.prefix = self.link.prefix
        self._all = Keys(self.prefix, "*")
        self._lock = threading.Lock()
        self._alive: set[str] = set()
        self._active: dict[str, dict] = {}
        self._gen: dict[str, int] = {}  # bumped on every cache update, to order acks against gains/active
        self._history: dict[str, list[dict]] = {}
        self._gains_cbs: list[Callable[[str, dict], None]] = []
        self._vehicle_cbs: list[Callable[[str, bool], None]] = []
        self._streams: list[TelemetryStream] = []
        self._idents: dict[str, tuple[str, Verifier | None]] = {}  # name -> (state, verifier)
        self._ident_busy: set[str] = set()  # names with a refresh running
        self._ident_last: dict[str, float] = {}  # name -> monotonic time of the last refresh
        self.spoofed_gains: dict[str, int] = {}  #: name -> active-set announcements ignored (module doc)
        self.spoofed_info: dict[str, int] = {}  #: name -> info replies ignored (module doc)
        self._ann: dict[tuple[str, str], tuple[str, int]] = {}  # (name, kind) -> (key, last seq believed)
        self._infos: dict[str, VehicleInfo] = {}  # name -> the newest info believed
        self._stash: dict[str, collections.deque] = {}  # name -> gains/active puts awaiting its key
        self._asked: dict[str, int] = {}  # name -> info questions asked (epochs)
        self._settled: dict[str, int] = {}  # name -> epoch of the answers the identity comes from
        self._closed = False
        self._closing = threading.Event()
        self._ident_threads: list[threading.Thread] = []
        self._alive_event = threading.Condition(self._lock)
        self.session = open_session(self.link)
        self._zenoh = zenoh
        self.audit = audit
        self.source = source
        self.login = _login_of(self.link)
        self._entities = [
            self.session.liveliness().declare_subscriber(self._all.alive, self._on_alive, history=True),
            self.session.declare_subscriber(self._all.gains_active, self._on_gains_active),
        ]

    # -- lifecycle -----------------------------------------------------------------------------------
    def close(self) -> None:
        self._closed = True
        self._closing.set()
        with self._lock:
            pending = list(self._ident_threads)
        for t in pending:  # a thread inside a Zenoh get when the interpreter exits aborts the process
            t.join(timeout=2.0)
        for st in list(self._streams):
            st.close()  # removes itself from _streams
        for e in self._entities:
            try:
                e.undeclare()
            except Exception:
                pass
        self._entities = []
        try:
            self.session.close()
        except Exception:
            pass

    def __enter__(self) -> TunerClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def connected(self) -> bool:
        """True only when a peer or router is actually linked (not merely configured)."""
        return is_connected(self.session)

    def wait_connected(self, timeout: float = 5.0) -> bool:
        return wait_connected(self.session, timeout)

    def wait_links(self, count: int, timeout: float) -> int:
        """Wait up to ``timeout`` s until ``count`` peers or routers are linked; how many are."""
        end = time.monotonic() + timeout
        while True:
            info = self.session.info
            n = len(list(info.peers_zid())) + len(list(info.routers_zid()))
            if n >= count or time.monotonic() >= end or self._closed:
                return n
            time.sleep(0.02)

    # -- who is alive --------------------------------------------------------------------------------
    def _on_alive(self, sample: zenoh.Sample) -> None:
        name = self._all.vehicle_of(str(sample.key_expr))
        if name is None:
            return
        up = sample.kind == self._zenoh.SampleKind.PUT
        with self._lock:
            changed = (name in self._alive) != up
            (self._alive.add if up else self._alive.discard)(name)
            self._alive_event.notify_all()
            cbs = list(self._vehicle_cbs)
        if up:
            with self._lock:  # only where it is used: one-shot tools (push, vehicles) start no thread
                wanted = name in self._idents or any(st.name == name for st in self._streams)
            if wanted:
                self._refresh_identity_soon(name)  # a (re)started vehicle: a new session, a new key
        else:
            # Keep the key for the samples still in flight from the session that left; what it did
            # not sign now counts as unverified, not spoofed (a restarted vehicle has a new key).
            with self._lock:
                state, verifier = self._idents.get(name, ("unknown", None))
            if state == "verified":
                self._set_identity(name, ("ended", verifier))
        if changed:
            for cb in cbs:
                _safe(cb, name, up)

    # -- identity (module doc) -----------------------------------------------------------------------
    def identity(self, name: str) -> str:
        """``verified``, ``ended`` (its token left), ``unsigned``, ``conflict`` or ``unknown`` (link/stream.py)."""
        with self._lock:
            return self._idents.get(name, ("unknown", None))[0]

    def _set_identity(self, name: str, ident: tuple[str, Verifier | None]) -> None:
        with self._lock:
            self._idents[name] = ident
            streams = [st for st in self._streams if st.name == name]
            stash = self._stash.pop(name, None) if ident[0] in ("verified", "unsigned") else None
        for st in streams:
            st.set_identity(*ident)
        for raw, att in stash or ():  # judged now that the key is known
            self._judge_active_put(name, raw, att)

    def _ask_info(self, name: str, timeout: float) -> _Replies:
        """A get on ``name``'s info asking every queryable (two answers must both be seen); sent
        now, its replies gathered as they come (`_Replies.wait`)."""
        keys = Keys(self.prefix, check_vehicle_name(name))
        out = _Replies()
        with self._lock:  # answers of an older question must not undo those of a newer one
            out.epoch = self._asked[name] = self._asked.get(name, 0) + 1
        self.session.get(
            keys.info,
            handler=out.handler(),
            timeout=timeout,
            target=self._zenoh.QueryTarget.ALL,
            consolidation=self._zenoh.ConsolidationMode.NONE,
        )
        return out

    @staticmethod
    def _collect_info(name: str, replies: Iterable[zenoh.Reply]) -> list[_Found]:
        """(info, announced key, payload, attachment) of each well-formed reply for ``name``."""
        found: list[_Found] = []
        for reply in replies:
            if reply.ok is None:
                continue
            data = reply.ok.payload.to_bytes()
            try:
                info = parse_info(data)
            except MessageError:
                continue
            if info.vehicle == name:
                found.append((info, identity_of(dict(info.extra or {})), data, attachment_bytes(reply.ok)))
        return found

    def _settle_identity(self, name: str, found: list[_Found], epoch: int = 0) -> tuple[str, Verifier | None]:
        """The identity the info replies ``found`` give (one key: verified, none: unsigned, two:
        conflict), set for ``name``'s streams; no reply changes nothing."""
        keys = {key for _, key, _, _ in found}
        with self._lock:
            stale = epoch < self._settled.get(name, 0)
            if found and not stale:
                self._settled[name] = epoch
        if not found or stale:
            # Nothing learnt, or learnt before what is known now (the answers of a question asked
            # before another one that was already settled): what is known stays.
            with self._lock:
                return self._idents.get(name, ("unknown", None))
        ident: tuple[str, Verifier | None]
        if len(keys) > 1:
            ident = ("conflict", None)
        else:
            key = next(iter(keys))
            ident = ("unsigned", None) if key is None else ("verified", Verifier(key))
        self._set_identity(name, ident)
        return ident

    def refresh_identity(self, name: str, *, timeout: float = 0.5) -> str:
        """Ask every ``info`` queryable of ``name`` for its announced key (blocking: not on Zenoh's thread)."""
        self._ident_last[name] = time.monotonic()
        try:
            asked = self._ask_info(name, timeout)
            found = self._collect_info(name, asked.wait(timeout))
        except Exception:  # a closed session, a link fault: nothing learnt
            return self.identity(name)
        return self._settle_identity(name, found, asked.epoch)[0]

    def _newer(self, name: str, kind: str, key: str, seq: int) -> bool:
        """True (and remembered) when ``seq`` is newer than the last ``kind`` announcement believed
        from ``name`` under ``key`` (a new key is a new vehicle session: its counter starts again)."""
        with self._lock:
            last = self._ann.get((name, kind))
            if last is not None and last[0] == key and seq <= last[1]:
                return False
            self._ann[(name, kind)] = (key, seq)
            return True

    def _count(self, counter: dict[str, int], name: str) -> None:
        with self._lock:
            counter[name] = counter.get(name, 0) + 1

    def _refresh_identity_soon(self, name: str, *, min_interval: float = 0.0) -> None:
        """`refresh_identity` on a thread of its own (called from Zenoh's threads), one at a time per name."""
        with self._lock:
            if self._closed or name in self._ident_busy:
                return
            if time.monotonic() - self._ident_last.get(name, -1e9) < min_interval:
                return
            self._ident_busy.add(name)
            self._ident_last[name] = time.monotonic()

        def run() -> None:
            try:
                # An alive vehicle that did not answer (a busy machine, a link coming up) is asked
                # again: until then its stream keeps its samples and shows none.
                tries = 0
                while not self._closed:
                    before = self._idents.get(name, ("unknown", None))[1]
                    state = self.refresh_identity(name, timeout=1.0)
                    now = self._idents.get(name, ("unknown", None))[1]
                    if state == "verified" and now != before and self._gains_cbs:
                        # A new key: its first gains/active may have come before we knew it.
                        self.active_gains(name, timeout=1.0, notify=True)
                    with self._lock:
                        alive = name in self._alive
                    if not alive:
                        break
                    if state == "conflict":
                        # Two sessions claimed the name (a second app or vehicle on the machine):
                        # nothing is believed until one leaves, so ask again until it resolves
                        # rather than stay blind for good once the impostor is gone.
                        if self._closing.wait(_CONFLICT_RECHECK_S):
                            break
                        continue
                    tries += 1
                    if state != "unknown" or tries >= _IDENTITY_TRIES or self._closing.wait(0.5):
                        break
            finally:
                with self._lock:
                    self._ident_busy.discard(name)

        t = threading.Thread(target=run, name=f"identity-{name}", daemon=True)
        with self._lock:
            self._ident_threads = [x for x in self._ident_threads if x.is_alive()] + [t]
        t.start()

    def vehicles(self) -> list[str]:
        """Names of the vehicles whose liveliness token is present, sorted."""
        with self._lock:
            return sorted(self._alive)

    def query_vehicles(self, timeout: float = 1.0) -> list[str]:
        """A fresh liveliness query (for one-shot tools that just opened their session)."""
        names = set()
        replies = _Replies()
        self.session.liveliness().get(self._all.alive, handler=replies.handler(), timeout=timeout)
        for reply in replies.wait(timeout):
            if reply.ok is not None:
                n = self._all.vehicle_of(str(reply.ok.key_expr))
                if n:
                    names.add(n)
        return sorted(names)

    def wait_for_vehicle(self, name: str, timeout: float = 5.0, *, alive: bool = True) -> bool:
        """Wait until ``name`` is alive (or, with ``alive=False``, gone). True if it happened."""
        end = time.monotonic() + timeout
        with self._lock:
            while (name in self._alive) != alive:
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self._alive_event.wait(left)
            return True

    def on_vehicles_changed(self, callback: Callable[[str, bool], None]) -> None:
        """``callback(name, alive)`` on every change (Zenoh's thread)."""
        with self._lock:
            self._vehicle_cbs.append(callback)

    # -- queries -------------------------------------------------------------------------------------
    def _get(
        self,
        key: str,
        *,
        payload: bytes | None,
        timeout: float,
        accept: Callable[[bytes, bytes | None], bool] | None = None,
    ) -> tuple[bool, bytes, bytes | None] | None:
        """First reply (ok, bytes, attachment) or None if nobody answered within timeout.

        ``accept(bytes, attachment)``: an ok reply it refuses is skipped (the get then asks every
        queryable, so that the vehicle's own answer is among them)."""
        # Consolidation NONE: each reply is handed over as it arrives. Zenoh's default (latest per
        # key) holds every reply until the query ends, i.e. until the vehicle's handler has also
        # announced the change and returned: a push's ack would wait for work done after it.
        kwargs: dict[str, Any] = {"timeout": timeout, "consolidation": self._zenoh.ConsolidationMode.NONE}
        if payload is not None:
            kwargs.update(payload=payload, encoding=_JSON)
        if accept is not None:
            kwargs.update(target=self._zenoh.QueryTarget.ALL)
        replies = _Replies()
        self.session.get(key, handler=replies.handler(), **kwargs)
        for reply in replies.each(timeout):
            if reply.ok is not None:
                data, att = reply.ok.payload.to_bytes(), attachment_bytes(reply.ok)
                if accept is not None and not accept(data, att):
                    continue
                return True, data, att
            assert reply.err is not None  # a reply is either ok or err
            err = reply.err.payload.to_bytes()
            if err == b"Timeout":  # Zenoh's own reply when the queryable was too slow
                continue
            return False, err, None
        return None

    def info(self, name: str, *, timeout: float = 1.0) -> VehicleInfo:
        """The vehicle's VehicleInfo: the newest one signed by its key (module doc); `Unreachable`
        if nobody answers, or nobody with the vehicle's key."""
        asked = self._ask_info(name, timeout)
        return self._info_from(name, self._collect_info(name, asked.wait(timeout)), timeout, asked.epoch)

    def infos(self, names: Iterable[str], *, timeout: float = 1.0) -> dict[str, VehicleInfo | Exception]:
        """`info` of every name at once: all the gets are sent before any answer is awaited, so
        300 names take one timeout, not 300. Each value is the info or the exception `info` raises."""
        pending: dict[str, _Replies | Exception] = {}
        end = time.monotonic() + timeout
        for name in names:
            try:
                pending[name] = self._ask_info(name, timeout)
            except Exception as e:  # a bad name: its own answer
                pending[name] = e
        out: dict[str, VehicleInfo | Exception] = {}
        for name, replies in pending.items():
            if isinstance(replies, Exception):
                out[name] = replies
                continue
            try:
                found = self._collect_info(name, replies.wait(max(0.0, end - time.monotonic())))
                out[name] = self._info_from(name, found, timeout, replies.epoch)
            except (Unreachable, MessageError) as e:
                out[name] = e
        return out

    def _info_from(self, name: str, found: list[_Found], timeout: float, epoch: int = 0) -> VehicleInfo:
        keys = Keys(self.prefix, check_vehicle_name(name))
        if not found:
            raise Unreachable(
                f"vehicle {name!r} did not answer on {keys.info} (waited at most {timeout:.3g} s)"
            )
        with self._lock:
            state, verifier = self._idents.get(name, ("unknown", None))
        if state != "verified":  # not known yet (or ended, contested): the replies say who it is
            state, verifier = self._settle_identity(name, found, epoch)
        elif verifier is not None and not any(key == verifier.key for _, key, _, _ in found):
            # Only other keys answered: a restart, or an impostor while the vehicle was slow. Not
            # decided here but by the identity refresh, as for a failed telemetry signature.
            self._refresh_identity_soon(name, min_interval=1.0)
            raise Unreachable(f"vehicle {name!r}: no answer on {keys.info} signed by its key")
        if state == "unsigned":
            return found[0][0]
        if state == "conflict" or verifier is None:
            raise Unreachable(
                f"vehicle {name!r}: two sessions answer on {keys.info} with different keys: neither is believed"
            )
        best = None
        for info, _, data, att in found:
            seq = verifier.announcement("info", data, att)
            if seq is None:
                self._count(self.spoofed_info, name)
            elif best is None or seq > best[0]:
                best = (seq, info)
        if best is None:
            raise Unreachable(f"vehicle {name!r}: no answer on {keys.info} signed by its key")
        if self._newer(name, "info", verifier.key, best[0]):
            with self._lock:
                self._infos[name] = best[1]
            return best[1]
        with self._lock:  # an older answer than one already believed: the newer one stands
            return self._infos.get(name, best[1])

    def _active_verifier(self, name: str, timeout: float) -> tuple[str, Verifier | None]:
        """The identity to judge ``name``'s active set by, asked first when not known yet."""
        with self._lock:
            ident = self._idents.get(name, ("unknown", None))
        if ident[0] in ("unknown", "ended"):
            self.refresh_identity(name, timeout=timeout)
            with self._lock:
                ident = self._idents.get(name, ("unknown", None))
        return ident

    def active_gains(
        self, name: str, *, timeout: float = 1.0, refresh: bool = True, notify: bool = False
    ) -> dict | None:
        """The vehicle's active GainSet (asked afresh, or from the gains/active cache); None if unknown.
        Asked afresh, only an answer signed by the vehicle's key with a newer seq is believed (module
        doc); ``notify``: tell `on_gains_changed` if it differs from what was known."""
        keys = Keys(self.prefix, check_vehicle_name(name))
        if refresh:
            with self._lock:
                gen = self._gen.get(name, 0)
            state, verifier = self._active_verifier(name, min(timeout, 0.5))
            if state == "conflict":
                return None
            accept = None
            if state == "verified" and verifier is not None:
                v = verifier

                def accept(data: bytes, att: bytes | None) -> bool:
                    ok = v.announcement("gains", data, att) is not None
                    if not ok:
                        self._count(self.spoofed_gains, name)
                    return ok

            r = self._get(keys.gains, payload=None, timeout=timeout, accept=accept)
            if r is not None and r[0]:
                try:
                    gs = decode(r[1])
                except MessageError:
                    return None
                if accept is not None and verifier is not None:
                    seq = verifier.announcement("gains", r[1], r[2])
                    assert seq is not None  # accept() checked it
                    if not self._newer(name, "active", verifier.key, seq):
                        with self._lock:  # a gains/active newer than this answer came first
                            return self._active.get(name)
                self._remember_active(name, gs, notify=notify, unless_newer_since=gen)
                return gs
            if r is None:
                return None
        with self._lock:
            return self._active.get(name)

    # -- gains ---------------------------------------------------------------------------------------
    def _remember_active(
        self, name: str, gs: Any, *, notify: bool, unless_newer_since: int | None = None
    ) -> None:
        """Cache ``gs`` as the vehicle's active set. ``unless_newer_since``: a generation taken before a
        push; if gains/active brought anything since, that is at least as new as our ack, so keep it."""
        if not isinstance(gs, dict) or not isinstance(gs.get("id"), str):
            return
        with self._lock:
            if unless_newer_since is not None and self._gen.get(name, 0) != unless_newer_since:
                return
            self._gen[name] = self._gen.get(name, 0) + 1
            old = self._active.get(name)
            self._active[name] = gs
            cbs = list(self._gains_cbs) if (old is None or old.get("id") != gs["id"]) and notify else []
        for cb in cbs:
            _safe(cb, name, gs)

    def _on_gains_active(self, sample: zenoh.Sample) -> None:
        name = self._all.vehicle_of(str(sample.key_expr))
        if name is None:
            return
        try:
            raw = sample.payload.to_bytes()
        except Exception:
            return
        self._judge_active_put(name, raw, attachment_bytes(sample))

    def _judge_active_put(self, name: str, raw: bytes, att: bytes | None) -> None:
        """A ``gains/active`` put: believed, refused, or kept until the key is known (module doc)."""
        with self._lock:
            state, verifier = self._idents.get(name, ("unknown", None))
            if state in ("unknown", "ended"):
                # A restarted vehicle's first put comes before its token, so before we know its
                # new key: kept, and judged by that key once it is known.
                self._stash.setdefault(name, collections.deque(maxlen=STASH)).append((raw, att))
                wanted = bool(self._gains_cbs) or name in self._idents
        if state in ("unknown", "ended"):
            if wanted:
                self._refresh_identity_soon(name)
            return
        if state == "conflict":
            self._count(self.spoofed_gains, name)
            return
        if state == "verified" and verifier is not None:
            seq = verifier.announcement("gains/active", raw, att)
            if seq is None or not self._newer(name, "active", verifier.key, seq):
                self._count(self.spoofed_gains, name)  # a forgery, or a replay of an older one
                if seq is None:
                    self._refresh_identity_soon(name, min_interval=1.0)  # or a restart unseen
                return
        try:
            gs = decode(raw)
        except MessageError:
            return
        self._remember_active(name, gs, notify=True)

    def on_gains_changed(self, callback: Callable[[str, dict], None]) -> None:
        """``callback(name, gainset)`` whenever a vehicle publishes a new active set (Zenoh's thread)."""
        with self._lock:
            self._gains_cbs.append(callback)

    def push(
        self,
        name: str,
        gainset: dict,
        *,
        timeout: float = 2.0,
        retries: int = 2,
        source: str | None = None,
        _record: bool = True,
    ) -> PushResult:
        """Send ``gainset`` and wait for the verdict (module doc). Never raises for the vehicle's answer.
        The result is recorded on `audit` (``source`` defaults to the client's)."""
        result = self._push(name, gainset, timeout=timeout, retries=retries, _record=_record)
        self._audit("push" if _record else "revert", name, result.id, result, gainset, source)
        return result

    def _audit(
        self,
        action: str,
        name: str,
        gid: str,
        result: PushResult | tuple[str, str, str],
        gainset: Any,  # whatever the caller pushed (a dict when well formed): only its author is read
        source: str | None,
    ) -> None:
        if self.audit is None:
            return
        author = gainset.get("author", "") if isinstance(gainset, dict) else ""
        status, code, detail = (
            (
                result.status,
                result.code,
                result.reason or (f"previous {result.previous_id}" if result.previous_id else ""),
            )
            if isinstance(result, PushResult)
            else result
        )
        try:
            self.audit.record(
                side="tuner",
                action=action,
                vehicle=name,
                gainset_id=gid,
                result=status,
                code=code,
                login=self.login,
                author=author,
                source=source or self.source,
                detail=detail,
            )
        except Exception:  # the audit must never fail the push it records
            logging.getLogger(__name__).exception("audit record failed")

    def _push(self, name: str, gainset: dict, *, timeout: float, retries: int, _record: bool) -> PushResult:
        keys = Keys(self.prefix, check_vehicle_name(name))
        if not isinstance(gainset, dict):
            raise TypeError(f"gainset = {type(gainset).__name__}: expected a GainSet dict")
        if isinstance(retries, bool) or not isinstance(retries, int) or not 0 <= retries <= 100:
            raise ValueError(f"retries = {retries!r}: expected an integer in [0, 100]")
        if not (isinstance(timeout, (int, float)) and 0 < timeout <= 600):
            raise ValueError(f"timeout = {timeout!r}: expected seconds in (0, 600]")
        try:
            payload = encode(gainset)
        except (TypeError, ValueError) as e:
            raise ValueError(f"gainset: not JSON-serialisable ({e})") from None
        gid = gainset.get("id", "") if isinstance(gainset.get("id"), str) else ""
        before = None
        if _record:
            with self._lock:
                before = self._active.get(name)
            if before is None:  # a late joiner missed gains/active: ask once
                before = self.active_gains(name, timeout=min(0.5, timeout))
        with self._lock:
            gen = self._gen.get(name, 0)
        end = time.monotonic() + timeout
        per_try = timeout / (retries + 1)
        attempts = 0
        busy = 0  # answers `busy` waited out: not retries (module doc)
        while attempts - busy <= retries:
            left = end - time.monotonic()
            if left <= 0:
                break
            attempts += 1
            t0 = time.perf_counter()
            r = self._get(keys.gains, payload=payload, timeout=min(per_try, left))
            rtt = time.perf_counter() - t0
            if r is None:
                # No queryable matched (get returns at once) or the attempt timed out: the vehicle may
                # be reconnecting; wait out the rest of this attempt's slot before trying again.
                rest = per_try - rtt
                if rest > 0 and attempts - busy <= retries:
                    time.sleep(min(rest, max(0.0, end - time.monotonic()), 0.1))
                continue
            ok, body, _ = r
            try:
                verdict = parse_push_reply(body, ok=ok)
            except MessageError as e:
                return PushResult(
                    "rejected",
                    gid,
                    code="schema",
                    reason=f"unreadable reply from the vehicle: {e}",
                    attempts=attempts,
                    rtt=rtt,
                )
            if isinstance(verdict, Ack):
                if _record and before is not None and before.get("id") != verdict.id:
                    with self._lock:
                        self._history.setdefault(name, []).append(before)
                # Not blindly: another tuner's later push may already have arrived on gains/active.
                self._remember_active(name, gainset, notify=True, unless_newer_since=gen)
                return PushResult(
                    "applied", verdict.id, previous_id=verdict.previous_id, attempts=attempts, rtt=rtt
                )
            wait = verdict.retry_after_s if verdict.code == "busy" else None
            if wait is not None and time.monotonic() + wait < end:
                busy += 1
                time.sleep(wait)
                continue
            return PushResult(
                "rejected",
                verdict.id or gid,
                code=verdict.code,
                reason=verdict.reason,
                attempts=attempts,
                rtt=rtt,
                retry_after_s=wait,
            )
        return PushResult(
            "unreachable",
            gid,
            reason=f"vehicle {name!r} did not answer within {timeout:g} s",
            attempts=attempts,
        )

    def last_known_good(self, name: str) -> dict | None:
        """The set that was active before this client's last applied push (what `revert` sends)."""
        with self._lock:
            hist = self._history.get(name)
            return hist[-1] if hist else None

    def revert(
        self, name: str, *, timeout: float = 2.0, retries: int = 2, source: str | None = None
    ) -> PushResult:
        """Push the last known good set back; ``rejected`` with code ``none`` if there is none."""
        good = self.last_known_good(name)
        if good is None:
            r = PushResult("rejected", "", code="none", reason=f"no earlier GainSet known for {name!r}")
            self._audit("revert", name, "", r, None, source)
            return r
        result = self.push(name, good, timeout=timeout, retries=retries, source=source, _record=False)
        if result.status == "applied":
            with self._lock:
                hist = self._history.get(name)
                if hist and hist[-1] is good:
                    hist.pop()
        return result

    # -- commands (extension) ------------------------------------------------------------------------
    def command(
        self, name: str, cmd: str, *, timeout: float = 1.0, audit_source: str | None = None, **fields: Any
    ) -> dict:
        """Send an ``eagle.cmd/1``; returns the ``eagle.cmd_ack/1``; raises CommandRejected / Unreachable.
        arm, disarm, reset, kick, set_model are recorded on `audit` (``audit_source`` names the tab;
        not ``source``, which is a field of set_model); set_ref, a stream, is not."""
        keys = Keys(self.prefix, check_vehicle_name(name))
        logged = cmd in AUDITED_COMMANDS
        with self._lock:
            gid = (self._active.get(name) or {}).get("id", "")
        payload = encode(cmd_message(cmd, **fields))
        end = time.monotonic() + timeout
        while True:
            r = self._get(keys.cmd, payload=payload, timeout=max(0.01, end - time.monotonic()))
            if r is None or r[0]:
                break
            try:
                wait = retry_after(decode(r[1])) if b'"busy"' in r[1] else None
            except MessageError:
                wait = None
            if wait is None or time.monotonic() + wait >= end:
                break
            time.sleep(wait)  # the vehicle's rate limit: wait as it says, while the timeout allows
        if r is None:
            if logged:
                self._audit(
                    cmd, name, gid, ("unreachable", "", f"no answer within {timeout:g} s"), None, audit_source
                )
            raise Unreachable(f"vehicle {name!r} did not answer on {keys.cmd} within {timeout:g} s")
        ok, body, _ = r
        obj = decode(body)
        if not isinstance(obj, dict):
            raise CommandRejected("schema", f"unreadable reply from the vehicle: {type(obj).__name__}")
        if not ok:
            if logged:
                self._audit(
                    cmd,
                    name,
                    gid,
                    ("rejected", str(obj.get("code")), str(obj.get("reason"))),
                    None,
                    audit_source,
                )
            raise CommandRejected(str(obj.get("code")), str(obj.get("reason")), retry_after(obj))
        if logged:
            self._audit(cmd, name, gid, ("ok", "", f"armed={obj.get('armed')}"), None, audit_source)
        return obj

    def arm(self, name: str, **kw: Any) -> dict:
        return self.command(name, "arm", **kw)

    def disarm(self, name: str, **kw: Any) -> dict:
        return self.command(name, "disarm", **kw)

    def set_reference(self, name: str, q_ref: Iterable[float], **kw: Any) -> dict:
        """Attitude reference, a unit quaternion (w, x, y, z)."""
        return self.command(name, "set_ref", q_ref=[float(x) for x in q_ref], **kw)

    def kick(self, name: str, torque: Iterable[float], duration: float, **kw: Any) -> dict:
        return self.command(name, "kick", torque=[float(x) for x in torque], duration=float(duration), **kw)

    # -- telemetry -----------------------------------------------------------------------------------
    def subscribe_telemetry(self, name: str, *, capacity: int = 4096) -> TelemetryStream:
        """A `TelemetryStream` fed by a subscriber on ``<prefix>/<name>/telemetry`` (close it when done)."""
        keys = Keys(self.prefix, check_vehicle_name(name))
        stream = TelemetryStream(name, capacity=capacity)
        # A failed signature may mean the vehicle restarted unseen: look again, at most once a second.
        stream.on_spoof(lambda: self._refresh_identity_soon(name, min_interval=1.0))
        with self._lock:
            self._streams.append(stream)
            known = self._idents.get(name)
        if known is not None:
            stream.set_identity(*known)
        if known is None or known[0] != "verified":
            # On a thread: this may be called from a Zenoh callback, where a blocking get could stall
            # the session. Until it answers (ms) the stream counts samples as unverified.
            self._refresh_identity_soon(name)
        stream.listen(
            lambda cb: self.session.declare_subscriber(keys.telemetry, cb),
            on_close=lambda: self._streams.remove(stream) if stream in self._streams else None,
        )
        return stream


class _Replies:
    """The replies of one get, gathered by a callback instead of Zenoh's default channel.

    The default handler is a channel of 256 replies, and a get answered more often than that never
    ended here (zenoh-python 1.10.2: the iteration blocked past the timeout; 300 liveliness tokens
    were enough). A callback never blocks the sender; at most `MAX_REPLIES` are kept."""

    def __init__(self) -> None:
        self.items: list[zenoh.Reply] = []
        self.extra = 0  #: replies beyond MAX_REPLIES, dropped
        self.epoch = 0  #: the order of this question among the client's info questions to a name
        self._done = threading.Event()
        self._arrived = threading.Condition(threading.Lock())

    def handler(self) -> zenoh.handlers.Callback[zenoh.Reply]:
        def add(reply: zenoh.Reply) -> None:
            with self._arrived:
                if len(self.items) < MAX_REPLIES:
                    self.items.append(reply)
                else:
                    self.extra += 1
                self._arrived.notify_all()

        def done() -> None:
            with self._arrived:
                self._done.set()
                self._arrived.notify_all()

        # indirect=False: run on Zenoh's own thread, no Python thread per get (300 gets: 0.4 s
        # instead of 1.6 s here); `add` only appends.
        return zenoh.handlers.Callback(add, done, indirect=False)

    def wait(self, timeout: float) -> list[zenoh.Reply]:
        """The replies once the get ended (every queryable answered, or its timeout), at most
        ``timeout`` (+ a margin for Zenoh's own timeout reply) from now."""
        self._done.wait(timeout + 0.5)
        return list(self.items)

    def each(self, timeout: float) -> Iterator[zenoh.Reply]:
        """The replies one by one as they arrive (a caller may stop at the one it wanted), until the
        get ended or ``timeout`` (+ the margin of `wait`) from now."""
        end = time.monotonic() + timeout + 0.5
        seen = 0
        while True:
            with self._arrived:
                while len(self.items) == seen and not self._done.is_set():
                    left = end - time.monotonic()
                    if left <= 0:
                        return
                    self._arrived.wait(left)
                fresh = self.items[seen:]
                ended = self._done.is_set()
            seen += len(fresh)
            yield from fresh
            if ended and seen == len(self.items):
                return


MAX_REPLIES = 4096  #: replies kept per get (module doc of `_Replies`)
_CONFLICT_RECHECK_S = 2.0  # s between re-asks while two sessions claim one name
_IDENTITY_TRIES = 20  #: info queries for a vehicle that is alive but has not answered yet


def _login_of(lc: LinkConfig) -> str:
    """The usrpwd user this session logs in as (a lab group's login), "" without one."""
    try:
        return json.loads(build_config(lc).get_json("transport/auth/usrpwd/user")) or ""
    except Exception:
        return ""


def _safe(cb: Callable[..., object], *args: object) -> None:

    try:
        cb(*args)
    except Exception:  # a subscriber's bug must not kill Zenoh's callback thread
        logging.getLogger(__name__).exception("callback %r failed", cb)
