"""The vehicle end of docs/protocol.md: a Zenoh node in front of an `Airframe`.

Declares, under ``<prefix>/<name>/``: the liveliness token ``alive``; queryables ``info``, ``gains``
and ``cmd`` (extension); publishers ``telemetry`` (one message per control sample) and
``gains/active`` (put at start and after every change).

Applying gains (the ``gains`` queryable), in this order, all under one lock so that arming and
applying never interleave:

1. payload over MAX_PAYLOAD bytes -> reject ``schema`` unread; not UTF-8 JSON -> reject ``schema``
   (Zenoh itself drops any message over ``link.config.MAX_MESSAGE_BYTES`` before it is buffered);
2. ``core.gainset.validate(obj, VehicleRules(fs, k_limit, policy, armed, model))`` -> the protocol's
   codes, judged on the vehicle's OWN model (``model``), never on the set's matrices;
3. the id equals the active id -> ``applied`` again with the same previous_id, nothing changes
   (a retry whose ack was lost; also when only the ``armed`` rule failed, since nothing would change);
4. otherwise hand the Controller to the airframe (taken at the next sample boundary), put the set on
   ``gains/active``, answer ``applied``.

Every handler catches everything: a bad message is answered with a reject and never reaches the
control loop, which runs on the airframe's own thread and only reads what the lock hands it.

The vehicle's model (`core.gainset.VehicleModel`) is, in this order: the ``model`` given to the
node, the airframe's own (`Airframe.model`, from its parameters), or the matrices of the initial
GainSet the vehicle was configured with. It changes only by `update_model` (the ``set_model``
command, or the vehicle's own CLI): refused while armed, logged, counted, and shown in VehicleInfo.
"""

from __future__ import annotations

import logging
import threading
import time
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
from .audit import vehicle_event
from .config import DEFAULT_ENDPOINT, LinkConfig, open_session
from .identity import Signer

__all__ = ["VehicleNode", "VERSION", "ModelUpdateRefused"]

VERSION = "eagle_tuner-link/1"
_JSON = "application/json"
log = logging.getLogger(__name__)


class ModelUpdateRefused(ValueError):
    """A model update the vehicle does not take: ``code`` is ``armed`` or ``value``."""

    def __init__(self, code: str, reason: str):
        self.code = code
        super().__init__(reason)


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
    ):
        self.name = check_vehicle_name(name)
        if policy not in ("disarmed_only", "in_flight"):
            raise ValueError(f"policy = {policy!r}: expected 'disarmed_only' or 'in_flight'")
        if isinstance(decimation, bool) or not isinstance(decimation, int) or not 1 <= decimation <= 1000:
            raise ValueError(f"decimation = {decimation!r}: expected an integer in [1, 1000]")
        self.airframe = airframe
        self.link = link if link is not None else LinkConfig(listen=(DEFAULT_ENDPOINT,))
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
        }
        self.rejects: dict[str, int] = {}
        self.audit = None  #: an AuditLog (link/audit.py) recording pushes and commands, or None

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
        self._signer.put(self._active_pub, self._active_bytes)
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

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def session(self):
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

    def set_reference(self, q_ref) -> None:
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

    def _guard(self, handler):
        def run(query):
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

    def _reject(self, query, code: str, reason: str, gid: str = "", action: str = "push") -> None:
        vehicle_event(self, action, gid, "rejected", code=code, detail=reason)
        self.stats["rejected"] += 1
        self.rejects[code] = self.rejects.get(code, 0) + 1
        query.reply_err(encode(reject_message(code=code, reason=reason, id=gid)), encoding=_JSON)

    def _payload(self, query) -> tuple[Any, bytes]:
        """(decoded JSON, raw bytes), (None, b"") for a get without payload; MessageError if bad."""
        payload = query.payload
        if payload is None:
            return None, b""
        n = len(payload)
        if n > MAX_PAYLOAD:
            raise MessageError("payload", f"<{n} bytes>", f"at most {MAX_PAYLOAD} bytes")
        raw = payload.to_bytes()
        return decode(raw), raw

    def _on_info(self, query) -> None:
        a = self.airframe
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
        query.reply(self.keys.info, encode(msg), encoding=_JSON)

    def _on_gains(self, query) -> None:
        try:
            obj, _ = self._payload(query)
        except MessageError as e:
            return self._reject(query, "schema", str(e))
        if obj is None:  # a plain get: the active set
            with self._lock:
                data = self._active_bytes
            return query.reply(self.keys.gains, data, encoding=_JSON)
        with self._lock:
            try:
                controller = gs_mod.validate(obj, self._rules(armed=self.airframe.armed))
            except gs_mod.Rejected as r:
                if r.code == "armed" and r.id == self._active["id"]:
                    controller = None  # everything but the armed rule passed, and nothing would change
                else:
                    return self._reject(query, r.code, r.reason, r.id)
            if controller is None or controller.id == self._active["id"]:
                self.stats["idempotent"] += 1
                vehicle_event(self, "push", self._active["id"], "applied", author=obj.get("author"))
                ack = ack_message(id=self._active["id"], previous_id=self._previous_id, t=self.vehicle_time)
                return query.reply(self.keys.gains, encode(ack), encoding=_JSON)
            try:
                self.airframe.apply(controller)
            except gs_mod.Rejected as r:  # the flight controller's own check (airframe module doc)
                return self._reject(query, r.code, r.reason, r.id or controller.id)
            self._u_max = {
                self._active["id"]: self._u_max.get(self._active["id"], ()),
                controller.id: tuple(controller.u_max.tolist()),
            }
            self._previous_id = self._active["id"]
            self._active = dict(obj)
            # Re-encoded, not the bytes as received: a payload with duplicate keys would otherwise
            # reach other parsers (which may keep the first) with numbers we never validated.
            self._active_bytes = encode(obj)
            self.stats["applied"] += 1
            vehicle_event(self, "push", controller.id, "applied", author=obj.get("author"))
            ack = ack_message(id=controller.id, previous_id=self._previous_id, t=self.vehicle_time)
            assert self._active_pub is not None, "start() declares it before the queryables"
            self._signer.put(self._active_pub, self._active_bytes)
        query.reply(self.keys.gains, encode(ack), encoding=_JSON)

    def _on_cmd(self, query) -> None:
        try:
            obj, _ = self._payload(query)
            if obj is None:
                raise MessageError("payload", None, "an eagle.cmd/1 request")
            cmd = parse_cmd(obj)
        except MessageError as e:
            return self._reject(query, e.code, str(e), action="cmd")
        a = self.airframe
        with self._lock:
            try:
                if cmd.cmd == "arm":
                    a.arm()
                elif cmd.cmd == "disarm":
                    a.disarm()
                elif cmd.cmd == "set_ref":
                    a.set_reference(cmd.q_ref)
                elif cmd.cmd == "kick":
                    assert cmd.torque is not None and cmd.duration is not None  # parse_cmd sets both
                    a.kick(cmd.torque, cmd.duration)
                elif cmd.cmd == "reset":
                    a.reset()
                elif cmd.cmd == "set_model":
                    entry = self._set_model_from(cmd, query)
            except Unsupported as e:
                return self._reject(query, "unsupported", str(e), action=cmd.cmd)
            except ModelUpdateRefused as e:
                return self._reject(query, e.code, str(e), action=cmd.cmd)
            reply = cmd_ack_message(cmd=cmd.cmd, armed=a.armed, q_ref=a.q_ref, t=self.vehicle_time)
            if cmd.cmd == "set_model":
                reply.update(model_id=entry["new_id"], previous_model_id=entry["old_id"])
        vehicle_event(self, cmd.cmd, self.active_id, "ok", detail=f"armed={a.armed}")
        query.reply(self.keys.cmd, encode(reply), encoding=_JSON)

    def _set_model_from(self, cmd, query) -> dict:
        """The ``set_model`` command: parameters -> the vehicle's new model (update_model)."""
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
        origin = "cmd"
        try:
            zid = query.source_info.source_id if query.source_info is not None else None
            if zid is not None:
                origin = f"cmd from {zid}"
        except Exception:
            pass
        return self.update_model(model, origin=origin)

    def _on_sample(self, s: AirframeSample) -> None:
        """Called by the airframe's loop thread once per sample: publish, never raise, never block."""
        lim = self._u_max.get(s.gains_id)
        if lim and s.armed and any(abs(u) > m * (1 + 1e-9) for u, m in zip(s.u, lim, strict=False)):
            self.stats["u_max_violations"] += 1  # an airframe that breaks its contract: counted
        if s.seq % self.decimation:
            return
        try:
            self._signed_telemetry.put(
                telemetry_bytes(
                    vehicle=self.name,
                    seq=s.seq // self.decimation,
                    t=s.t,
                    q=s.q,
                    w=s.w,
                    n_hat=s.n_hat,
                    u=s.u,
                    q_ref=s.q_ref,
                    gains_id=s.gains_id,
                    armed=s.armed,
                    thrust=s.thrust,
                    stamp=time.time(),
                    missed=s.missed,
                    saturated=s.saturated,
                ),
            )
            self.stats["published"] += 1
        except Exception:
            self.stats["publish_errors"] += 1
