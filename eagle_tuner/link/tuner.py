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
streams, which then drop what that key did not sign (counted as spoofed). A ``gains/active`` put
that the known key did not sign is ignored too (counted in `spoofed_gains`).
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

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
)
from .audit import AUDITED_COMMANDS, AuditLog
from .config import DEFAULT_ENDPOINT, LinkConfig, build_config, is_connected, open_session, wait_connected
from .identity import Verifier, attachment_bytes, identity_of
from .stream import TelemetryStream

__all__ = ["TunerClient", "PushResult", "Unreachable", "CommandRejected"]

_JSON = "application/json"


class Unreachable(ConnectionError):
    """No vehicle of that name answered in time."""


class CommandRejected(ValueError):
    def __init__(self, code: str, reason: str):
        self.code = code
        self.reason = reason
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

    @property
    def exit_code(self) -> int:
        """The CLI's exit code: 0 applied, 1 rejected, 3 unreachable."""
        return {"applied": 0, "rejected": 1, "unreachable": 3}[self.status]


class TunerClient:
    """A tuner's session on the link. ``link`` defaults to connecting to tcp/127.0.0.1:7447.

    Keeps, from liveliness and ``gains/active``, the set of alive vehicles and each one's active
    GainSet, so several tuners (or app tabs) learn of each other's pushes.
    """

    def __init__(self, link: LinkConfig | None = None, *, audit: AuditLog | None = None, source: str = "api"):
        """``audit``: where push, revert and command results are recorded (link/audit.py);
        ``source``: who drives this client, recorded with each ("cli", "api"; a tab passes its own)."""
        self.link = link if link is not None else LinkConfig(connect=(DEFAULT_ENDPOINT,))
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
        self.spoofed_gains: dict[str, int] = {}  # name -> gains/active puts ignored (bad signature)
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

    def __exit__(self, *exc) -> None:
        self.close()

    def connected(self) -> bool:
        """True only when a peer or router is actually linked (not merely configured)."""
        return is_connected(self.session)

    def wait_connected(self, timeout: float = 5.0) -> bool:
        return wait_connected(self.session, timeout)

    # -- who is alive --------------------------------------------------------------------------------
    def _on_alive(self, sample) -> None:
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
        for st in streams:
            st.set_identity(*ident)

    def refresh_identity(self, name: str, *, timeout: float = 0.5) -> str:
        """Ask every ``info`` queryable of ``name`` for its announced key (blocking: not on Zenoh's thread)."""
        keys = Keys(self.prefix, check_vehicle_name(name))
        self._ident_last[name] = time.monotonic()
        found: set[str | None] = set()
        try:
            replies = self.session.get(
                keys.info,
                timeout=timeout,
                target=self._zenoh.QueryTarget.ALL,
                consolidation=self._zenoh.ConsolidationMode.NONE,  # two answers must both be seen
            )
            for reply in replies:
                if reply.ok is None:
                    continue
                try:
                    info = parse_info(reply.ok.payload.to_bytes())
                except MessageError:
                    continue
                if info.vehicle == name:
                    found.add(identity_of(dict(info.extra or {})))
        except Exception:  # a closed session, a link fault: nothing learnt
            return self.identity(name)
        if not found:
            ident: tuple[str, Verifier | None] = ("unknown", None)
        elif len(found) > 1:
            ident = ("conflict", None)
        else:
            key = next(iter(found))
            ident = ("unsigned", None) if key is None else ("verified", Verifier(key))
        self._set_identity(name, ident)
        return ident[0]

    def _refresh_identity_soon(self, name: str, *, min_interval: float = 0.0) -> None:
        """`refresh_identity` on a thread of its own (called from Zenoh's threads), one at a time per name."""
        with self._lock:
            if self._closed or name in self._ident_busy:
                return
            if time.monotonic() - self._ident_last.get(name, -1e9) < min_interval:
                return
            self._ident_busy.add(name)
            self._ident_last[name] = time.monotonic()

        def run():
            try:
                # An alive vehicle that did not answer (a busy machine, a link coming up) is asked
                # again: until then its stream keeps its samples and shows none.
                tries = 0
                while not self._closed:
                    state = self.refresh_identity(name, timeout=1.0)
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
        for reply in self.session.liveliness().get(self._all.alive, timeout=timeout):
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
    def _get(self, key: str, *, payload: bytes | None, timeout: float):
        """First reply (ok, bytes) or None if nobody answered within timeout."""
        kwargs: dict[str, Any] = {"timeout": timeout}
        if payload is not None:
            kwargs.update(payload=payload, encoding=_JSON)
        for reply in self.session.get(key, **kwargs):
            if reply.ok is not None:
                return True, reply.ok.payload.to_bytes()
            err = reply.err.payload.to_bytes()
            if err == b"Timeout":  # Zenoh's own reply when the queryable was too slow
                continue
            return False, err
        return None

    def info(self, name: str, *, timeout: float = 1.0) -> VehicleInfo:
        """The vehicle's VehicleInfo; `Unreachable` if nobody answers."""
        keys = Keys(self.prefix, check_vehicle_name(name))
        r = self._get(keys.info, payload=None, timeout=timeout)
        if r is None or not r[0]:
            raise Unreachable(f"vehicle {name!r} did not answer on {keys.info} within {timeout:g} s")
        return parse_info(r[1])

    def active_gains(self, name: str, *, timeout: float = 1.0, refresh: bool = True) -> dict | None:
        """The vehicle's active GainSet (asked afresh, or from the gains/active cache); None if unknown."""
        keys = Keys(self.prefix, check_vehicle_name(name))
        if refresh:
            with self._lock:
                gen = self._gen.get(name, 0)
            r = self._get(keys.gains, payload=None, timeout=timeout)
            if r is not None and r[0]:
                try:
                    gs = decode(r[1])
                except MessageError:
                    return None
                self._remember_active(name, gs, notify=False, unless_newer_since=gen)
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

    def _on_gains_active(self, sample) -> None:
        name = self._all.vehicle_of(str(sample.key_expr))
        if name is None:
            return
        with self._lock:
            state, verifier = self._idents.get(name, ("unknown", None))
        raw = sample.payload.to_bytes()
        # Only while the key is current: a restarted vehicle's first put (before its token, so before
        # we know its new key) must not be refused as a forgery.
        if (
            state == "verified"
            and verifier is not None
            and not verifier.verify(raw, attachment_bytes(sample))
        ):
            with self._lock:
                self.spoofed_gains[name] = self.spoofed_gains.get(name, 0) + 1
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

    def _audit(self, action: str, name: str, gid: str, result, gainset: Any, source: str | None) -> None:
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
        while attempts <= retries:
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
                if rest > 0 and attempts <= retries:
                    time.sleep(min(rest, max(0.0, end - time.monotonic()), 0.1))
                continue
            ok, body = r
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
            return PushResult(
                "rejected",
                verdict.id or gid,
                code=verdict.code,
                reason=verdict.reason,
                attempts=attempts,
                rtt=rtt,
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
        r = self._get(keys.cmd, payload=encode(cmd_message(cmd, **fields)), timeout=timeout)
        if r is None:
            if logged:
                self._audit(
                    cmd, name, gid, ("unreachable", "", f"no answer within {timeout:g} s"), None, audit_source
                )
            raise Unreachable(f"vehicle {name!r} did not answer on {keys.cmd} within {timeout:g} s")
        ok, body = r
        obj = decode(body)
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
            raise CommandRejected(str(obj.get("code")), str(obj.get("reason")))
        if logged:
            self._audit(cmd, name, gid, ("ok", "", f"armed={obj.get('armed')}"), None, audit_source)
        return obj

    def arm(self, name: str, **kw) -> dict:
        return self.command(name, "arm", **kw)

    def disarm(self, name: str, **kw) -> dict:
        return self.command(name, "disarm", **kw)

    def set_reference(self, name: str, q_ref, **kw) -> dict:
        """Attitude reference, a unit quaternion (w, x, y, z)."""
        return self.command(name, "set_ref", q_ref=[float(x) for x in q_ref], **kw)

    def kick(self, name: str, torque, duration: float, **kw) -> dict:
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


_CONFLICT_RECHECK_S = 2.0  # s between re-asks while two sessions claim one name
_IDENTITY_TRIES = 20  #: info queries for a vehicle that is alive but has not answered yet


def _login_of(lc: LinkConfig) -> str:
    """The usrpwd user this session logs in as (a lab group's login), "" without one."""
    try:
        return json.loads(build_config(lc).get_json("transport/auth/usrpwd/user")) or ""
    except Exception:
        return ""


def _safe(cb, *args) -> None:
    try:
        cb(*args)
    except Exception:  # a subscriber's bug must not kill Zenoh's callback thread
        logging.getLogger(__name__).exception("callback %r failed", cb)
