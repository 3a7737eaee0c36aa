"""The vehicle end of docs/protocol.md: a Zenoh node in front of an `Airframe`.

Declares, under ``<prefix>/<name>/``: the liveliness token ``alive``; queryables ``info``, ``gains``
and ``cmd`` (extension); publishers ``telemetry`` (one message per control sample) and
``gains/active`` (put at start and after every change).

Applying gains (the ``gains`` queryable), in this order:

0. more pushes than the rate limit allows (`RateLimits`: a burst of 10, then 2 per second, for all
   senders together: the vehicle cannot tell them apart) -> reject ``busy`` with ``retry_after_s``,
   before the payload is even read;
1. payload over MAX_PAYLOAD bytes -> reject ``schema`` unread; not UTF-8 JSON -> reject ``schema``
   (Zenoh itself drops any message over ``link.config.MAX_MESSAGE_BYTES`` before it is buffered);
2. ``core.gainset.validate(obj, VehicleRules(fs, k_limit, policy, armed, model))`` -> the protocol's
   codes, judged on the vehicle's OWN model (``model``), never on the set's matrices. This runs on
   Zenoh's query thread and holds no lock: the armed state and the model are read first, and
   checked again under the node's lock before the swap (validated again if either changed), so
   arming and applying never interleave and nothing waits for a validation;
3. the id equals the active id -> ``applied`` again with the same previous_id, nothing changes
   (a retry whose ack was lost; also when only the ``armed`` rule failed, since nothing would change);
4. otherwise hand the Controller to the airframe (packed on this thread, taken at the next sample
   boundary), answer ``applied``, put the set on ``gains/active`` (the answer first: the pusher's
   tuner would otherwise verify the announcement before it reads its ack).

Commands (``cmd``) have a limit of their own (a burst of 20, then 10 per second). Every handler
catches everything: a bad message is answered with a reject and never reaches the control loop,
which runs on the airframe's own thread and takes no lock a handler holds for more than a swap.

Announcements (``gains/active`` puts, ``gains`` and ``info`` replies) are signed with a sequence
(link/identity.py, ``E3``) under the node's lock, so their order is the order of the state.

The vehicle's model (`core.gainset.VehicleModel`) is, in this order: the ``model`` given to the
node, the airframe's own (`Airframe.model`, from its parameters), or the matrices of the initial
GainSet the vehicle was configured with. It changes only by `update_model` (the ``set_model``
command, or the vehicle's own CLI): refused while armed, logged, counted, and shown in VehicleInfo.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Any, Literal

import zenoh

from ..core import gainset as gs_mod
from ..core import presets
from ..core.design import is_controllable, is_observable
from ..core.params import ParameterError, Parameters
from ..protocol.messages import (
    MAX_KICK_DURATION,
    MAX_KICK_TORQUE,
    MAX_PAYLOAD,
    TELEMETRY_FIELDS,
    Command,
    Keys,
    MessageError,
    ack_message,
    check_vehicle_name,
    cmd_ack_message,
    decode,
    encode,
    info_message,
    parse_cmd,
    reject_message,
    telemetry_bytes,
)
from .airframe import Airframe, AirframeSample, FlightControllerUnreachable, SimulatedAirframe, Unsupported
from .audit import AuditLog, vehicle_event
from .config import LinkConfig, free_loopback_endpoint, open_session
from .identity import Signer

__all__ = ["VehicleNode", "VERSION", "ModelUpdateRefused", "RateLimits", "TokenBucket"]

VERSION = "eagle_tuner-link/1"
_JSON = "application/json"
log = logging.getLogger(__name__)
#: What the node publishes of an airframe's sample: each of its fields that is a telemetry field (the
#: protocol's table), seq renumbered by the decimation; the node adds vehicle and stamp.
_FORWARDED = tuple(
    f.name
    for f in fields(AirframeSample)
    if f.name in {r.name for r in TELEMETRY_FIELDS} and f.name not in ("seq", "vehicle", "stamp")
)


class ModelUpdateRefused(ValueError):
    """A model update the vehicle does not take: ``code`` is ``armed`` or ``value``."""

    def __init__(self, code: str, reason: str):
        self.code = code
        super().__init__(reason)


@dataclass(frozen=True)
class RateLimits:
    """How many pushes and commands a vehicle takes (all senders together), as token buckets:
    ``*_burst`` at once, then ``*_per_s`` per second. Beyond that: reject ``busy`` with
    ``retry_after_s``. A person pushes a few sets a minute and clicks a few commands a second; a
    flood of 300 pushes in 14 s (the attack run) gets its first 10 and then 2 a second."""

    push_per_s: float = 2.0
    push_burst: int = 10
    cmd_per_s: float = 10.0
    cmd_burst: int = 20

    def __post_init__(self) -> None:
        for name in ("push_per_s", "cmd_per_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v <= 1e6:
                raise ValueError(f"{name} = {v!r}: expected a rate in (0, 1e6] per s")
        for name in ("push_burst", "cmd_burst"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 1_000_000:
                raise ValueError(f"{name} = {v!r}: expected an integer in [1, 1000000]")


class TokenBucket:
    """``burst`` tokens, refilled at ``per_s``; `take` spends one. Thread-safe."""

    def __init__(self, per_s: float, burst: int, *, now: Callable[[], float] = time.monotonic) -> None:
        self.per_s, self.burst, self._now = float(per_s), int(burst), now
        self._tokens = float(burst)
        self._t = now()
        self._lock = threading.Lock()

    def take(self) -> float:
        """0.0 if a token was spent, else the seconds until one will be there (nothing spent)."""
        with self._lock:
            t = self._now()
            self._tokens = min(float(self.burst), self._tokens + (t - self._t) * self.per_s)
            self._t = t
            if self._tokens >= 1.0:
                self._tokens -= 1.0
                return 0.0
            return (1.0 - self._tokens) / self.per_s


class VehicleNode:
    """A vehicle on the link. In-process use (the app, tests)::

        node = VehicleNode.simulated("sim-1", link=LinkConfig(listen=("tcp/127.0.0.1:0",)))
        node.start()          # returns once the token, queryables and publishers are declared
        ...
        node.close()          # or: with VehicleNode.simulated(...) as node: ...

    ``initial`` is the GainSet dict the airframe starts with; it must pass the vehicle's own rules.
    """

    def __init__(
        self,
        airframe: Airframe,
        initial: dict,
        *,
        name: str = "sim-1",
        link: LinkConfig | None = None,
        policy: Literal["disarmed_only", "in_flight"] = "disarmed_only",
        k_limit: float = 1000.0,
        decimation: int = 1,
        model: gs_mod.VehicleModel | None = None,
        rate_limits: RateLimits | None = RateLimits(),
    ):
        """``rate_limits``: pushes and commands taken per second (`RateLimits`); None takes all
        (tests of ordering under many concurrent pushes)."""
        self.name = check_vehicle_name(name)
        if policy not in ("disarmed_only", "in_flight"):
            raise ValueError(f"policy = {policy!r}: expected 'disarmed_only' or 'in_flight'")
        if isinstance(decimation, bool) or not isinstance(decimation, int) or not 1 <= decimation <= 1000:
            raise ValueError(f"decimation = {decimation!r}: expected an integer in [1, 1000]")
        self.airframe = airframe
        # No fixed port by default: one user's vehicle must not take (or be found at) another's.
        self.link = link if link is not None else LinkConfig(listen=(free_loopback_endpoint(),))
        self.policy = policy
        self.k_limit = float(k_limit)
        self.decimation = decimation
        self.keys = Keys(self.link.prefix, self.name)
        if model is None:
            model = airframe.model
        if model is None:
            # The set the vehicle's operator configured it with, checked on its own terms first.
            c = gs_mod.validate(initial, self._static_rules())
            model = gs_mod.VehicleModel(c.Ad, c.Bd, c.Cd, c.fs, source="the configured initial GainSet")
        if abs(model.fs - airframe.fs) > 1e-9 * airframe.fs:
            raise ValueError(f"model.fs = {model.fs} Hz: expected the airframe's loop rate {airframe.fs} Hz")
        self._model = model
        self.model_log: list[dict] = []  #: every model update: time, origin, old and new model id
        controller = gs_mod.validate(initial, self._rules(armed=False))
        self._lock = threading.RLock()
        self._active = dict(initial)
        self._active_bytes = encode(initial)
        self._u_max: dict[str, tuple] = {controller.id: tuple(controller.u_max.tolist())}
        self._previous_id = ""
        self._t0 = time.monotonic()
        self.airframe.apply(controller)
        # Opened and declared by start(); the handlers and _on_sample run only after that.
        self._session: zenoh.Session | None = None
        self._entities: list = []
        self._telemetry_pub: zenoh.Publisher | None = None
        self._active_pub: zenoh.Publisher | None = None
        self.stats = {
            "applied": 0,
            "rejected": 0,
            "idempotent": 0,
            "published": 0,
            "publish_errors": 0,
            "handler_errors": 0,
            "model_updates": 0,
            "u_max_violations": 0,
            "busy": 0,
        }
        self.rejects: dict[str, int] = {}
        self.audit: AuditLog | None = None  #: recording pushes and commands (link/audit.py), or None
        self.rate_limits = rate_limits
        self._push_bucket = (
            None if rate_limits is None else TokenBucket(rate_limits.push_per_s, rate_limits.push_burst)
        )
        self._cmd_bucket = (
            None if rate_limits is None else TokenBucket(rate_limits.cmd_per_s, rate_limits.cmd_burst)
        )
        self._busy_logged = -1e9

    @classmethod
    def simulated(
        cls,
        name: str = "sim-1",
        *,
        preset: str = "eagle-2018",
        link: LinkConfig | None = None,
        policy: Literal["disarmed_only", "in_flight"] = "disarmed_only",
        k_limit: float = 1000.0,
        seed: int = 0,
        noise: bool = True,
        decimation: int = 1,
        rate_limits: RateLimits | None = RateLimits(),
    ) -> VehicleNode:
        """A node with a SimulatedAirframe flying ``preset``'s design (its params and its gains)."""
        p = presets.load(preset)
        d = p.design()
        initial = gs_mod.build(d, preset=p.meta.name, author="vehicle")
        return cls(
            SimulatedAirframe(p.params, fs=d.fs, seed=seed, noise=noise),
            initial,
            name=name,
            link=link,
            policy=policy,
            k_limit=k_limit,
            decimation=decimation,
            rate_limits=rate_limits,
        )

    # -- lifecycle ---------------------------------------------------------------------------------
    def start(self) -> VehicleNode:
        if self._session is not None:
            raise RuntimeError(f"vehicle {self.name!r} is already started")
        self._session = open_session(self.link)
        self._signer = Signer()  # a new key per session (link/identity.py)
        s, k = self._session, self.keys
        self._active_pub = s.declare_publisher(
            k.gains_active, encoding=_JSON, congestion_control=zenoh.CongestionControl.BLOCK
        )
        # Telemetry must never hold up the control loop: DROP under congestion (counted by the
        # receiver's seq gaps). Not `express`: an express message takes a whole tx batch of its own,
        # so a receiver stalled for a few ms (GIL, a busy core) overflows the queue of 4 batches and
        # samples are lost; batched, the same queue holds seconds of telemetry. On an idle link
        # Zenoh sends a batch at once, so latency is the same (benchmarks/bench_link.py).
        self._telemetry_pub = s.declare_publisher(
            k.telemetry, encoding=_JSON, congestion_control=zenoh.CongestionControl.DROP
        )
        self._signed_telemetry = self._signer.stream(self._telemetry_pub)  # one signature per few samples
        self._entities = [
            s.declare_queryable(k.info, self._guard(self._on_info), complete=True),
            s.declare_queryable(k.gains, self._guard(self._on_gains), complete=True),
            s.declare_queryable(k.cmd, self._guard(self._on_cmd), complete=True),
        ]
        with self._lock:
            self._announce_active()
        self.airframe.start(self._on_sample)
        # Liveliness last: a tuner that sees the vehicle alive can use every key at once.
        self._entities.append(s.liveliness().declare_token(k.alive))
        return self

    def close(self) -> None:
        try:
            self.airframe.stop()
            if self._session is not None:
                self._signed_telemetry.seal()  # the last samples stay believable (link/identity.py)
        finally:
            for e in reversed(self._entities):
                try:
                    e.undeclare()
                except Exception:
                    pass
            self._entities = []
            if self._session is not None:
                try:
                    self._session.close()
                finally:
                    self._session = None

    def __enter__(self) -> VehicleNode:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def session(self) -> zenoh.Session | None:
        return self._session

    @property
    def active(self) -> dict:
        """The active GainSet (a copy)."""
        with self._lock:
            return dict(self._active)

    @property
    def active_id(self) -> str:
        return self._active["id"]

    @property
    def vehicle_time(self) -> float:
        return time.monotonic() - self._t0

    # -- local control (CLI, app) -------------------------------------------------------------------
    def arm(self) -> None:
        with self._lock:
            self.airframe.arm()
        vehicle_event(self, "arm", self.active_id, "ok", source="local")

    def disarm(self) -> None:
        with self._lock:
            self.airframe.disarm()
        vehicle_event(self, "disarm", self.active_id, "ok", source="local")

    def set_reference(self, q_ref: Sequence[float]) -> None:
        with self._lock:
            self.airframe.set_reference(q_ref)

    # -- handlers ----------------------------------------------------------------------------------
    def _static_rules(self) -> gs_mod.VehicleRules:
        return gs_mod.VehicleRules(fs=self.airframe.fs, k_limit=self.k_limit, policy=self.policy)

    def _rules(self, *, armed: bool) -> gs_mod.VehicleRules:
        return gs_mod.VehicleRules(
            fs=self.airframe.fs, k_limit=self.k_limit, policy=self.policy, armed=armed, model=self._model
        )

    @property
    def model(self) -> gs_mod.VehicleModel:
        """The model pushed sets are judged on (module doc)."""
        return self._model

    def update_model(self, model: gs_mod.VehicleModel, *, origin: str = "local") -> dict:
        """Replace the vehicle's model: the explicit, logged action after a fit (never a push's side
        effect). Refused while armed. The active set keeps running; a set designed on the new model
        must be pushed next (re-sending the old one is then refused ``model``). Returns the log entry.
        """
        if not isinstance(model, gs_mod.VehicleModel):
            raise ModelUpdateRefused("value", "expected a core.gainset.VehicleModel")
        if abs(model.fs - self.airframe.fs) > 1e-9 * self.airframe.fs:
            raise ModelUpdateRefused(
                "value", f"model.fs = {model.fs} Hz, but the vehicle's loop runs at {self.airframe.fs} Hz"
            )
        with self._lock:
            if self.airframe.armed:
                raise ModelUpdateRefused(
                    "armed", "the vehicle is armed: the model changes only on the ground"
                )
            entry = {
                "t": self.vehicle_time,
                "wall": time.time(),
                "origin": origin,
                "source": model.source,
                "old_id": self._model.id,
                "new_id": model.id,
            }
            self._model = model
            self.model_log.append(entry)
            del self.model_log[:-100]
            self.stats["model_updates"] += 1
        vehicle_event(
            self, "model", model.id, "ok", source=origin, detail=f"from {entry['old_id']} ({model.source})"
        )
        log.warning(
            "%s: model updated by %s (%s): %s -> %s",
            self.name,
            origin,
            model.source,
            entry["old_id"],
            model.id,
        )
        return entry

    def _guard(self, handler: Callable[[zenoh.Query], None]) -> Callable[[zenoh.Query], None]:
        def run(query: zenoh.Query) -> None:
            try:
                handler(query)
            except FlightControllerUnreachable as e:
                # No answer at all: the tuner reports the vehicle unreachable, which it is.
                self.stats["fc_unreachable"] = self.stats.get("fc_unreachable", 0) + 1
                log.warning("%s: %s", self.name, e)
            except Exception as e:  # a handler bug must not leave a query unanswered
                self.stats["handler_errors"] += 1
                log.exception("%s: handler failed", self.name)
                try:
                    query.reply_err(
                        encode(reject_message(code="schema", reason=f"internal error: {type(e).__name__}")),
                        encoding=_JSON,
                    )
                except Exception:
                    pass

        return run

    def _reject(
        self, query: zenoh.Query, code: str, reason: str, gid: str = "", action: str = "push"
    ) -> None:
        vehicle_event(self, action, gid, "rejected", code=code, detail=reason)
        self.stats["rejected"] += 1
        self.rejects[code] = self.rejects.get(code, 0) + 1
        query.reply_err(encode(reject_message(code=code, reason=reason, id=gid)), encoding=_JSON)

    def _limited(self, query: zenoh.Query, bucket: TokenBucket | None, what: str) -> bool:
        """True (and answered ``busy``) when ``bucket`` has no token left: the cheapest refusal,
        before anything is read; not audited one by one (a flood would fill the disk), counted."""
        wait = bucket.take() if bucket is not None else 0.0
        if wait <= 0.0:
            return False
        self.stats["busy"] += 1
        self.rejects["busy"] = self.rejects.get("busy", 0) + 1
        now = time.monotonic()
        if now - self._busy_logged >= 10.0:
            self._busy_logged = now
            log.warning("%s: %s refused busy (rate limit); %d so far", self.name, what, self.stats["busy"])
        retry = round(max(wait, 0.001), 3)
        msg = reject_message(
            code="busy",
            reason=f"more {what} than this vehicle takes (rate limit): retry after {retry:g} s",
        )
        msg["retry_after_s"] = retry
        query.reply_err(encode(msg), encoding=_JSON)
        return True

    def _payload(self, query: zenoh.Query) -> tuple[Any, bytes]:
        """(decoded JSON, raw bytes), (None, b"") for a get without payload; MessageError if bad."""
        payload = query.payload
        if payload is None:
            return None, b""
        n = len(payload)
        if n > MAX_PAYLOAD:
            raise MessageError("payload", f"<{n} bytes>", f"at most {MAX_PAYLOAD} bytes")
        raw = payload.to_bytes()
        return decode(raw), raw

    def _announce_active(self) -> None:
        """Put the active set on ``gains/active``, signed with the next seq (under the node's lock)."""
        assert self._active_pub is not None, "start() declares it before anything announces"
        data = self._active_bytes
        self._active_pub.put(data, attachment=self._signer.announce("gains/active", data))

    def _on_info(self, query: zenoh.Query) -> None:
        a = self.airframe
        with self._lock:  # the state and its seq together (module doc)
            msg = info_message(
                vehicle=self.name,
                fs=a.fs,
                apply_policy=self.policy,
                k_limit=self.k_limit,
                kind=a.kind,
                version=VERSION,
                armed=a.armed,
                gains_id=self.active_id,
                q_ref=list(a.q_ref),
                missed=a.missed,
                decimation=self.decimation,
                uptime=self.vehicle_time,
                model_id=self._model.id,
                model_source=self._model.source,
                model_updates=self.stats["model_updates"],
                # The bounds parse_cmd checks a kick against, so a tuner offers only kicks we accept.
                max_kick_torque=MAX_KICK_TORQUE,
                max_kick_duration=MAX_KICK_DURATION,
                identity=self._signer.announcement(),
            )
            data = encode(msg)
            att = self._signer.announce("info", data)
        query.reply(self.keys.info, data, encoding=_JSON, attachment=att)

    def _on_gains(self, query: zenoh.Query) -> None:
        if query.payload is None:  # a plain get: the active set, signed with its seq
            with self._lock:
                data = self._active_bytes
                att = self._signer.announce("gains", data)
            return query.reply(self.keys.gains, data, encoding=_JSON, attachment=att)
        if self._limited(query, self._push_bucket, "pushes"):
            return None
        try:
            obj, _ = self._payload(query)
        except MessageError as e:
            return self._reject(query, "schema", str(e))
        # Validated on this thread without a lock (module doc, step 2), then swapped under it.
        with self._lock:
            armed, model = self.airframe.armed, self._model
        result = self._validate(obj, armed, model)
        with self._lock:
            if self.airframe.armed != armed or self._model is not model:  # changed meanwhile
                armed, model = self.airframe.armed, self._model
                result = self._validate(obj, armed, model)
            if isinstance(result, _Refusal):
                r = result
            else:
                r = None
                controller = result
                if controller is None or controller.id == self._active["id"]:
                    self.stats["idempotent"] += 1
                    gid = self._active["id"]
                    ack = ack_message(id=gid, previous_id=self._previous_id, t=self.vehicle_time)
                else:
                    try:
                        self.airframe.apply(controller)
                    except gs_mod.Rejected as rej:  # the flight controller's own check (airframe doc)
                        r = _Refusal(rej.code, rej.reason, rej.id or controller.id)
                    else:
                        self._u_max = {
                            self._active["id"]: self._u_max.get(self._active["id"], ()),
                            controller.id: tuple(controller.u_max.tolist()),
                        }
                        self._previous_id = self._active["id"]
                        self._active = dict(obj)
                        self.stats["applied"] += 1
                        gid = controller.id
                        ack = ack_message(id=gid, previous_id=self._previous_id, t=self.vehicle_time)
                        # The ack first, as soon as the set is handed over: the pusher's round trip
                        # waits neither for the re-encoding below nor for its own check of the
                        # announcement (both go down one link, in order). Still under the lock, so
                        # no other answer or announcement comes between.
                        query.reply(self.keys.gains, encode(ack), encoding=_JSON)
                        ack = None
                        # Re-encoded, not the bytes as received: a payload with duplicate keys would
                        # otherwise reach other parsers (which may keep the first) with numbers we
                        # never validated.
                        self._active_bytes = encode(obj)
                        self._announce_active()
        if r is not None:
            return self._reject(query, r.code, r.reason, r.id)
        vehicle_event(self, "push", gid, "applied", author=obj.get("author"))
        if ack is not None:
            query.reply(self.keys.gains, encode(ack), encoding=_JSON)

    def _validate(
        self, obj: Any, armed: bool, model: gs_mod.VehicleModel | None
    ) -> gs_mod.Controller | _Refusal | None:
        """The Controller of ``obj`` under these rules; None when only the armed rule failed on the
        active set (nothing would change); the reject's fields (`_Refusal`) otherwise."""
        rules = gs_mod.VehicleRules(
            fs=self.airframe.fs, k_limit=self.k_limit, policy=self.policy, armed=armed, model=model
        )
        try:
            return gs_mod.validate(obj, rules)
        except gs_mod.Rejected as r:
            if r.code == "armed" and r.id == self._active["id"]:
                return None
            # Its fields, not the exception: the frames its traceback (and context) hold would keep
            # the query alive, and Zenoh ends a get only when the last reference to its query goes.
            return _Refusal(r.code, r.reason, r.id)

    def _on_cmd(self, query: zenoh.Query) -> None:
        if self._limited(query, self._cmd_bucket, "commands"):
            return None
        try:
            obj, _ = self._payload(query)
            if obj is None:
                raise MessageError("payload", None, "an eagle.cmd/1 request")
            cmd = parse_cmd(obj)
        except MessageError as e:
            return self._reject(query, e.code, str(e), action="cmd")
        a = self.airframe
        entry = None
        if cmd.cmd == "set_model":  # the model is built before the lock (the costly part)
            try:
                built = self._model_from(cmd)
            except ModelUpdateRefused as e:
                return self._reject(query, e.code, str(e), action=cmd.cmd)
        with self._lock:
            try:
                if cmd.cmd == "arm":
                    a.arm()
                elif cmd.cmd == "disarm":
                    a.disarm()
                elif cmd.cmd == "set_ref":
                    assert cmd.q_ref is not None  # parse_cmd sets it for set_ref
                    a.set_reference(cmd.q_ref)
                elif cmd.cmd == "kick":
                    assert cmd.torque is not None and cmd.duration is not None  # parse_cmd sets both
                    a.kick(cmd.torque, cmd.duration)
                elif cmd.cmd == "reset":
                    a.reset()
                elif cmd.cmd == "set_model":
                    entry = self.update_model(built, origin=_origin(query))
            except Unsupported as e:
                return self._reject(query, "unsupported", str(e), action=cmd.cmd)
            except ModelUpdateRefused as e:
                return self._reject(query, e.code, str(e), action=cmd.cmd)
            reply = cmd_ack_message(cmd=cmd.cmd, armed=a.armed, q_ref=a.q_ref, t=self.vehicle_time)
            if entry is not None:
                reply.update(model_id=entry["new_id"], previous_model_id=entry["old_id"])
        vehicle_event(self, cmd.cmd, self.active_id, "ok", detail=f"armed={a.armed}")
        query.reply(self.keys.cmd, encode(reply), encoding=_JSON)

    def _model_from(self, cmd: Command) -> gs_mod.VehicleModel:
        """The ``set_model`` command's parameters -> the vehicle's new model (update_model takes it)."""
        assert cmd.params is not None  # parse_cmd sets it for set_model
        try:
            params = Parameters.from_dict(dict(cmd.params))
            model = gs_mod.VehicleModel.from_params(
                params, self.airframe.fs, source=f"set_model: {cmd.source or 'parameters'}"
            )
        except (ParameterError, ValueError, TypeError) as e:
            raise ModelUpdateRefused("value", str(e)[:200]) from None
        A = model.Ad
        if not (is_controllable(A, model.Bd) and is_observable(model.Cd, A)):
            raise ModelUpdateRefused("value", "params give an uncontrollable or unobservable model")
        return model

    def _on_sample(self, s: AirframeSample) -> None:
        """Called by the airframe's loop thread once per sample: publish, never raise, never block."""
        lim = self._u_max.get(s.gains_id)
        if lim and s.armed and any(abs(u) > m * (1 + 1e-9) for u, m in zip(s.u, lim, strict=False)):
            self.stats["u_max_violations"] += 1  # an airframe that breaks its contract: counted
        if s.seq % self.decimation:
            return
        try:
            sample = {k: getattr(s, k) for k in _FORWARDED}
            self._signed_telemetry.put(
                telemetry_bytes(**sample, vehicle=self.name, seq=s.seq // self.decimation, stamp=time.time()),
            )
            self.stats["published"] += 1
        except Exception:
            self.stats["publish_errors"] += 1


@dataclass(frozen=True)
class _Refusal:
    code: str
    reason: str
    id: str


def _origin(query: zenoh.Query) -> str:
    """Who sent a command, as far as Zenoh says (the session id it claims), for the model log."""
    try:
        zid = query.source_info.source_id if query.source_info is not None else None
    except Exception:
        zid = None
    return "cmd" if zid is None else f"cmd from {zid}"
