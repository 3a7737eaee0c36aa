"""Key expressions and the JSON messages of docs/protocol.md, other than the GainSet itself.

The one owner of the protocol's message types: the link's both ends, the recorder, the fit and the
flight review all encode and decode ``eagle.telemetry/1`` here (one encoder and one set of rules, so
what one side writes the others read alike), so this module imports neither zenoh nor viser
(tests/test_architecture.py) and of the package only core.errors (the error base).
The GainSet's schema, id and every validation rule live in `eagle_tuner.core.gainset`; this module
only wraps its verdicts into ``eagle.ack/1`` / ``eagle.reject/1`` replies. Everything here is pure:
builders return JSON-ready dicts or bytes, parsers take bytes and return frozen dataclasses or raise
`MessageError` (a `ValueError` with the field, the value and what was expected).

Extensions of this project (all documented in docs/protocol.md, all optional for a receiver):
- Telemetry may carry ``"stamp"`` (the vehicle's Unix wall clock at publication, s, for latency),
  ``"missed"`` (deadlines the vehicle's loop missed so far) and ``"saturated"`` (bool).
- ``<prefix>/<vehicle>/cmd``: a queryable taking ``eagle.cmd/1`` requests (arm, disarm, set_ref,
  kick, reset, set_model) and answering ``eagle.cmd_ack/1`` or an ``eagle.reject/1`` with codes of CMD_CODES.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import typing
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Literal, NoReturn, overload

import msgspec

from ..core.errors import FieldError, shown

__all__ = [
    "MessageError",
    "MAX_PAYLOAD",
    "VEHICLE_RE",
    "VEHICLE_KINDS",
    "Keys",
    "check_vehicle_name",
    "TELEMETRY",
    "INFO",
    "ACK",
    "REJECT",
    "CMD",
    "CMD_ACK",
    "CMD_CODES",
    "CMD_NAMES",
    "Telemetry",
    "VehicleInfo",
    "Ack",
    "Reject",
    "Command",
    "encode",
    "decode",
    "telemetry_message",
    "telemetry_bytes",
    "parse_telemetry",
    "telemetry_fields",
    "TELEMETRY_VECTORS",
    "TELEMETRY_TEMPLATE",
    "STAMP_RANGE",
    "T_RANGE",
    "T_RATE_MAX",
    "T_SLACK_S",
    "ClockCheck",
    "info_message",
    "parse_info",
    "ack_message",
    "reject_message",
    "parse_push_reply",
    "retry_after",
    "MAX_RETRY_AFTER_S",
    "cmd_message",
    "parse_cmd",
    "cmd_ack_message",
]

TELEMETRY = "eagle.telemetry/1"
INFO = "eagle.info/1"
ACK = "eagle.ack/1"
REJECT = "eagle.reject/1"
CMD = "eagle.cmd/1"
CMD_ACK = "eagle.cmd_ack/1"
CMD_NAMES = ("arm", "disarm", "set_ref", "kick", "reset", "set_model")
#: reject codes of the cmd extension: `schema` (unparseable / wrong fields), `value` (a number out of
#: range), `unsupported` (this airframe cannot do it, e.g. `kick` on hardware), `armed`, `busy` (the
#: vehicle's command rate limit; the reject carries `retry_after_s`).
CMD_CODES = ("schema", "value", "unsupported", "armed", "busy")

#: Largest payload a vehicle reads (a GainSet is ~3-8 KiB): anything bigger is rejected unread.
MAX_PAYLOAD = 256 * 1024
VEHICLE_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


class MessageError(FieldError, ValueError):
    """A message that does not follow the protocol: the field, the value and what was expected.

    The value came from the network: the message shows it bounded (`core.errors.shown`: deep
    lists, 5000-digit integers and lone surrogates are all received)."""

    _show = staticmethod(shown)

    def __init__(self, field: str, value: Any, expected: str, *, code: str = "schema"):
        self.code = code
        super().__init__(field, value, expected)


def check_vehicle_name(name: Any) -> str:
    """A vehicle name is one key chunk of [A-Za-z0-9_-], 1 to 64 characters (protocol)."""
    if not isinstance(name, str) or not VEHICLE_RE.match(name):
        raise MessageError("vehicle", name, "1 to 64 characters of [A-Za-z0-9_-]")
    return name


@dataclass(frozen=True)
class Keys:
    """The key expressions of one vehicle (or of all, with ``vehicle='*'``)."""

    prefix: str
    vehicle: str

    def __post_init__(self) -> None:
        if self.vehicle != "*":
            check_vehicle_name(self.vehicle)

    def _k(self, leaf: str) -> str:
        return f"{self.prefix}/{self.vehicle}/{leaf}"

    @property
    def alive(self) -> str:
        return self._k("alive")

    @property
    def info(self) -> str:
        return self._k("info")

    @property
    def telemetry(self) -> str:
        return self._k("telemetry")

    @property
    def gains(self) -> str:
        return self._k("gains")

    @property
    def gains_active(self) -> str:
        return self._k("gains/active")

    @property
    def cmd(self) -> str:
        return self._k("cmd")

    @property
    def eagle_log(self) -> str:
        """The MCAP topic of an imported firmware log's records (``eagle-tuner import``; never on the wire)."""
        return self._k("eagle_log")

    def vehicle_of(self, key: str) -> str | None:
        """The vehicle chunk of a key under this prefix, or None."""
        head = self.prefix + "/"
        if not key.startswith(head):
            return None
        rest = key[len(head) :].split("/", 1)[0]
        return rest if VEHICLE_RE.match(rest) else None


# -- bytes <-> JSON --------------------------------------------------------------------------------


def encode(obj: Mapping[str, Any]) -> bytes:
    """Compact UTF-8 JSON, the one encoding of the wire and of recordings (link/recorder.py).

    NaN/inf are not JSON and are refused (ValueError); so is a lone surrogate (UnicodeEncodeError, a
    ValueError): it is not text, every receiver of this protocol refuses it (docs/protocol.md), and
    written as JSON's ``"\\ud800"`` escape it would reach decoders that refuse it too.
    """
    return json.dumps(obj, separators=(",", ":"), allow_nan=False, ensure_ascii=False).encode("utf-8")


_JSON_DECODER = msgspec.json.Decoder()
#: A payload with more brackets than this is decoded by json.loads alone (see `decode`).
_FAST_NESTING = 256


def _reject_constant(name: str) -> NoReturn:
    raise ValueError(f"{name} is not JSON")


def decode(
    payload: bytes | bytearray | memoryview | None, *, field: str = "payload", max_bytes: int = MAX_PAYLOAD
) -> Any:
    """Parse a payload as strict JSON (no NaN/Infinity), refusing anything over ``max_bytes`` unread.

    The compiled pass (msgspec) first, ~4x faster on a GainSet: where it accepts a payload it gives
    what json.loads gives (tests/test_protocol_fastpath.py). Everything it refuses (NaN, 1e400, a
    lone surrogate escape, bad UTF-8, trailing bytes) is judged by `_loads`, the json.loads of old, so
    every value and every refusal stays as it was. Deep nesting goes there too: both stop at Python's
    recursion limit, but a few levels apart.
    """
    if payload is None:
        raise MessageError(field, None, "a JSON payload")
    n = len(payload)
    if n > max_bytes:
        raise MessageError(field, f"<{n} bytes>", f"at most {max_bytes} bytes")
    data = payload if isinstance(payload, (bytes, bytearray)) else bytes(payload)
    if data.count(b"[") + data.count(b"{") <= _FAST_NESTING:
        try:
            return _JSON_DECODER.decode(data)
        except (msgspec.DecodeError, RecursionError):
            pass
    return _loads(data, field=field)


def _loads(payload: bytes | bytearray, *, field: str = "payload") -> Any:
    """`decode` by json.loads alone: the judge of its compiled pass."""
    try:
        text = bytes(payload).decode("utf-8")
        return json.loads(text, parse_constant=_reject_constant)
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise MessageError(
            field, f"<{len(payload)} bytes>", f"UTF-8 JSON ({type(e).__name__}: {str(e)[:60]})"
        ) from None


def _obj(obj: Any, schema: str) -> Mapping[str, Any]:
    if not isinstance(obj, Mapping):
        raise MessageError("payload", type(obj).__name__, "a JSON object")
    if obj.get("schema") != schema:
        raise MessageError("schema", obj.get("schema"), repr(schema))
    return obj


def _num(obj: Mapping[str, Any], key: str, *, integer: bool = False) -> float:
    v = obj.get(key)
    if (
        isinstance(v, bool)
        or not isinstance(v, (int, float))
        or (integer and not isinstance(v, int))
        or not _finite(v)
    ):
        raise MessageError(key, v, "an integer" if integer else "a finite number")
    return v


def _finite(v: float) -> bool:
    """math.isfinite that also says False for an integer beyond the float range (10**400 is JSON)."""
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


_NUMBER_TYPES = (int, float)


@overload
def _vec(obj: Mapping[str, Any], key: str, n: Literal[3]) -> tuple[float, float, float]: ...
@overload
def _vec(obj: Mapping[str, Any], key: str, n: Literal[4]) -> tuple[float, float, float, float]: ...
@overload
def _vec(obj: Mapping[str, Any], key: str, n: int) -> tuple[float, ...]: ...
def _vec(obj: Mapping[str, Any], key: str, n: int) -> tuple[float, ...]:
    # Hot path (8 vehicles x 238 Hz at one tuner): exact type checks (bool is not a number here) and one
    # isfinite on the sum (a non-finite entry makes it non-finite; JSON has no NaN, but 1e400 is inf).
    v = obj.get(key)
    if type(v) is not list or len(v) != n:
        raise MessageError(key, v, f"a list of {n} finite numbers")
    for x in v:
        if type(x) not in _NUMBER_TYPES:
            raise MessageError(key, v, f"a list of {n} finite numbers")
    if not _finite(sum(v)):
        raise MessageError(key, v, f"a list of {n} finite numbers")
    return tuple(map(float, v))


def _str(obj: Mapping[str, Any], key: str) -> str:
    v = obj.get(key)
    if not isinstance(v, str):
        raise MessageError(key, v, "a string")
    return v


def _printable(v: str) -> bool:
    """UTF-8 encodable (no lone surrogate from a JSON "\\ud800" escape) and free of control characters."""
    try:
        v.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return v.isprintable() or not v


#: Telemetry ``stamp`` (Unix time, s) outside this range is refused: an MCAP time is an unsigned
#: 64-bit count of ns, 0 to about 1.8e10 s (the year 2554). 0 is allowed (a clock without RTC).
STAMP_RANGE = (0.0, 1.8e10)
_GAINS_ID_MAX = 64

#: The vehicle's clock ``t`` (s; telemetry, and the ack of a push) outside this range is refused:
#: from 0 (a clock started at boot) to the same end as a stamp (a Unix time fits too, and so does
#: what MCAP's uint64 ns hold). Past it a review's arithmetic overflowed (t = 1e308: its timeline's
#: ends in 0.01 s steps are beyond the float range) while the protocol believed it.
T_RANGE = STAMP_RANGE
#: Per vehicle, where the stream is read (`ClockCheck`): ``t`` advances at most T_RATE_MAX s per
#: s of the receiver's clock since the stream's first sample (or the vehicle's restart), plus
#: T_SLACK_S (delivery jitter: that first sample may itself have arrived late); further is refused.
T_RATE_MAX = 2.0
T_SLACK_S = 5.0


# -- telemetry -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Telemetry:
    """One control sample as the tuner receives it. ``recv`` is the receiver's Unix time (s)."""

    vehicle: str
    seq: int
    t: float
    q: tuple[float, float, float, float]
    w: tuple[float, float, float]
    n_hat: tuple[float, float, float]
    u: tuple[float, float, float]
    q_ref: tuple[float, float, float, float]
    gains_id: str
    armed: bool
    thrust: float
    stamp: float | None = None
    missed: int | None = None
    saturated: bool | None = None
    recv: float = 0.0

    @property
    def latency(self) -> float | None:
        """recv - stamp (s): meaningful when both clocks agree (same machine, or NTP)."""
        return None if self.stamp is None or not self.recv else self.recv - self.stamp

    def message(self, *, recv: bool = True) -> dict:
        """This sample as an ``eagle.telemetry/1`` object; with ``recv`` (s) when asked and known
        (the recorder keeps the reception time beside the vehicle's fields)."""
        return telemetry_message(
            vehicle=self.vehicle,
            seq=self.seq,
            t=self.t,
            q=self.q,
            w=self.w,
            n_hat=self.n_hat,
            u=self.u,
            q_ref=self.q_ref,
            gains_id=self.gains_id,
            armed=self.armed,
            thrust=self.thrust,
            stamp=self.stamp,
            missed=self.missed,
            saturated=self.saturated,
            recv=self.recv if recv else None,
        )


def _r(v: Iterable[float]) -> list[float]:
    return [float(x) for x in v]


#: The vector fields of ``eagle.telemetry/1`` and their lengths: q and q_ref (w, x, y, z), w body
#: rates rad/s, n_hat motor-speed deviations rps, u the command after saturation.
TELEMETRY_VECTORS = {"q": 4, "w": 3, "n_hat": 3, "u": 3, "q_ref": 4}


def telemetry_message(
    *,
    vehicle: str,
    seq: int,
    t: float,
    q: Iterable[float],
    w: Iterable[float],
    n_hat: Iterable[float],
    u: Iterable[float],
    q_ref: Iterable[float],
    gains_id: str,
    armed: bool,
    thrust: float,
    stamp: float | None = None,
    missed: int | None = None,
    saturated: bool | None = None,
    recv: float | None = None,
) -> dict:
    """An ``eagle.telemetry/1`` object (hot path: one per sample, so no validation here).

    ``recv`` (tuner Unix time at reception, s) is what a recording adds; a vehicle never sends it.
    """
    msg: dict[str, Any] = {
        "schema": TELEMETRY,
        "vehicle": vehicle,
        "seq": int(seq),
        "t": float(t),
        "q": _r(q),
        "w": _r(w),
        "n_hat": _r(n_hat),
        "u": _r(u),
        "q_ref": _r(q_ref),
        "gains_id": gains_id,
        "armed": bool(armed),
        "thrust": float(thrust),
    }
    if stamp is not None:
        msg["stamp"] = float(stamp)
    if missed is not None:
        msg["missed"] = int(missed)
    if saturated is not None:
        msg["saturated"] = bool(saturated)
    if recv is not None:
        msg["recv"] = float(recv)
    return msg


def telemetry_bytes(**fields: Any) -> bytes:
    """`telemetry_message` as a payload (compact JSON; NaN/inf refused)."""
    return encode(telemetry_message(**fields))


#: `telemetry_message`'s fields in its order as a %-template, for writers of many messages at once
#: (``eagle-tuner import``: ~3x faster than a dict and json.dumps per record). Arguments: vehicle
#: and gains_id as JSON strings, seq, t, q (4), w (3), n_hat (3), u (3), q_ref (4), armed as
#: ``true``/``false``, thrust; every number finite (%r of a float is its JSON text).
#: tests/test_protocol.py checks it against telemetry_message.
TELEMETRY_TEMPLATE = (
    '{"schema":"eagle.telemetry/1","vehicle":%s,"seq":%d,"t":%r,"q":[%r,%r,%r,%r],"w":[%r,%r,%r],'
    '"n_hat":[%r,%r,%r],"u":[%r,%r,%r],"q_ref":[%r,%r,%r,%r],"gains_id":%s,"armed":%s,"thrust":%r}'
)


def _count(o: Mapping[str, Any], key: str) -> int:
    """A non-negative integer below 2^63 (seq, missed): what an int64 array and an MCAP field hold."""
    v = o.get(key)
    if type(v) is not int or not 0 <= v < 2**63:
        raise MessageError(key, v, "an integer in [0, 2^63)")
    return v


def _stamp(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not STAMP_RANGE[0] <= v <= STAMP_RANGE[1]:
        raise MessageError("stamp", v, f"a Unix time in s in [{STAMP_RANGE[0]:g}, {STAMP_RANGE[1]:g}]")
    return float(v)


def _clock(o: Mapping[str, Any], key: str) -> float:
    """The vehicle's clock in s (T_RANGE)."""
    v = o.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not T_RANGE[0] <= v <= T_RANGE[1]:
        raise MessageError(key, v, f"the vehicle's clock in s, in [{T_RANGE[0]:g}, {T_RANGE[1]:g}]")
    return float(v)


class ClockCheck:
    """One vehicle's ``t``, sample after sample, against the receiver's clock (T_RATE_MAX, T_SLACK_S).

    The first sample anchors the clock: (its t, its arrival). A later sample's t may be at most
    T_RATE_MAX x (its arrival - the anchor's) + T_SLACK_S past the anchor's t, so no sample, and no
    run of samples each a little ahead, moves a vehicle's clock faster than T_RATE_MAX times real
    time. A t going back (below the last one believed) is what a restarted vehicle sends: believed,
    and it anchors the clock anew. `check(t, recv)` (recv: arrival, receiver's Unix s) says why a
    sample is refused, None when it is believed. `t` is in T_RANGE already (the message rules).
    Not thread-safe: the caller keeps its stream's order.
    """

    __slots__ = ("_anchor", "_recv", "_last")

    def __init__(self) -> None:
        self._anchor: float | None = None
        self._recv = 0.0
        self._last = 0.0

    def check(self, t: float, recv: float) -> str | None:
        if self._anchor is None or t < self._last:
            self._anchor, self._recv, self._last = t, recv, t
            return None
        elapsed = max(0.0, recv - self._recv)  # a receiver clock set back counts as no time
        limit = T_RATE_MAX * elapsed + T_SLACK_S
        if t - self._anchor > limit:
            return (
                f"t = {t!r}: {t - self._anchor:.4g} s after the vehicle's clock read {self._anchor!r} s, "
                f"{elapsed:.3g} s ago by the receiver's; expected at most {limit:.4g} s "
                f"({T_RATE_MAX:g} x {elapsed:.3g} s + {T_SLACK_S:g} s)"
            )
        self._last = t
        return None


def _gains_id(o: Mapping[str, Any]) -> str:
    v = o.get("gains_id")
    if not isinstance(v, str) or len(v) > _GAINS_ID_MAX or not _printable(v):
        raise MessageError("gains_id", v, f"printable text of at most {_GAINS_ID_MAX} characters")
    return v


def _armed(o: Mapping[str, Any]) -> bool:
    armed = o.get("armed")
    if not isinstance(armed, bool):
        raise MessageError("armed", armed, "true or false")
    return armed


def _vector_rule(key: str, n: int) -> Callable[[Mapping[str, Any]], tuple[float, ...]]:
    return lambda o: _vec(o, key, n)


#: The one statement of each required telemetry field's rule (parse_telemetry for the wire,
#: telemetry_fields for recordings); vector lengths from TELEMETRY_VECTORS. tests/test_protocol.py
#: checks the table against the recording's JSON Schema and each rule against a bad value.
_TELEMETRY_RULES: dict[str, Callable[[Mapping[str, Any]], Any]] = {
    "vehicle": lambda o: check_vehicle_name(o.get("vehicle")),
    "seq": lambda o: _count(o, "seq"),
    "t": lambda o: _clock(o, "t"),
    **{k: _vector_rule(k, n) for k, n in TELEMETRY_VECTORS.items()},
    "gains_id": _gains_id,
    "armed": _armed,
    "thrust": lambda o: float(_num(o, "thrust")),
}
_RULES = tuple(_TELEMETRY_RULES.items())


def _wire_struct() -> type:
    """What a vehicle of this protocol sends, as msgspec decodes it in one compiled pass: the types
    only. It is the fast path of `parse_telemetry`, never its judge (see there). Derived from
    `Telemetry`'s fields (the schema field first, the receiver's `recv` left out), so a new
    telemetry field is added in one place."""
    hints = typing.get_type_hints(Telemetry)
    fields: list[tuple] = [("schema", str)]
    for f in dataclasses.fields(Telemetry):
        if f.name == "recv":
            continue
        if f.default is dataclasses.MISSING:
            fields.append((f.name, hints[f.name]))
        else:
            fields.append((f.name, hints[f.name], f.default))
    return msgspec.defstruct("_TelemetryWire", fields, forbid_unknown_fields=True)


_TelemetryWire = _wire_struct()
_WIRE: msgspec.json.Decoder[Any] = msgspec.json.Decoder(_TelemetryWire)
_INT63 = 2**63
#: A vector whose float sum is this large goes the slow way: only there can int literals summed
#: exactly (the rules' sum) and as floats (msgspec's) disagree on finiteness.
_VEC_SUM_MAX = 1e300
_new_telemetry = object.__new__


def _fast_telemetry(payload: bytes, recv: float) -> Telemetry | None:
    """``payload`` as `Telemetry` when it is a well-formed sample this path can judge, else None.

    Accepts only what the rules (`_TELEMETRY_RULES`) accept, giving the same values: msgspec checks
    the types (bool is not a number, an int no float, no NaN/Infinity literal, UTF-8, no trailing
    bytes, no number beyond the float range; duplicate keys: the last, as json.loads), the lines
    below the rest. Anything else (an unknown field, a null vector, a value out of range) returns
    None and the rules themselves judge it, so every refusal names the same field as before.
    """
    try:
        m = _WIRE.decode(payload)
    except (msgspec.DecodeError, RecursionError):  # ValidationError is a DecodeError
        return None
    if m.schema != TELEMETRY or not VEHICLE_RE.match(m.vehicle):
        return None
    if not 0 <= m.seq < _INT63 or not T_RANGE[0] <= m.t <= T_RANGE[1]:
        return None
    q, w, n_hat, u, q_ref = m.q, m.w, m.n_hat, m.u, m.q_ref
    for v in (q, w, n_hat, u, q_ref):
        if not -_VEC_SUM_MAX < sum(v) < _VEC_SUM_MAX:
            return None
    thrust = m.thrust
    if not -math.inf < thrust < math.inf:
        return None
    gid = m.gains_id
    if len(gid) > _GAINS_ID_MAX or not _printable(gid):
        return None
    stamp, missed = m.stamp, m.missed
    if stamp is not None and not STAMP_RANGE[0] <= stamp <= STAMP_RANGE[1]:
        return None
    if missed is not None and not 0 <= missed < _INT63:
        return None
    # A frozen dataclass's __init__ sets each field through object.__setattr__; this sets them at once
    # (the same fields, the same values; tests/test_protocol_fastpath.py compares the two ways).
    tm = _new_telemetry(Telemetry)
    tm.__dict__.update(
        vehicle=m.vehicle,
        seq=m.seq,
        t=m.t,
        q=q,
        w=w,
        n_hat=n_hat,
        u=u,
        q_ref=q_ref,
        gains_id=gid,
        armed=m.armed,
        thrust=thrust,
        stamp=stamp,
        missed=missed,
        saturated=m.saturated,
        recv=recv,
    )
    return tm


def parse_telemetry(payload: bytes, *, recv: float = 0.0) -> Telemetry:
    """Validate and convert a telemetry payload; `MessageError` names the first bad field.

    A well-formed sample takes the compiled fast path (`_fast_telemetry`: one msgspec pass, ~5x
    cheaper); whatever it does not accept goes through the rules below, which refuse or accept it
    exactly as they always did."""
    if type(payload) is bytes and len(payload) <= MAX_PAYLOAD:
        tm = _fast_telemetry(payload, recv)
        if tm is not None:
            return tm
    return _rules_telemetry(payload, recv)


def _rules_telemetry(payload: bytes, recv: float) -> Telemetry:
    """`parse_telemetry` by the rules alone (`_TELEMETRY_RULES`, json.loads): the judge of the fast path."""
    o = _obj(decode(payload), TELEMETRY)
    fields = {k: rule(o) for k, rule in _RULES}
    stamp = o.get("stamp")
    missed = o.get("missed")
    sat = o.get("saturated")
    return Telemetry(
        **fields,
        stamp=_stamp(stamp) if stamp is not None else None,
        missed=_count(o, "missed") if missed is not None else None,
        saturated=sat if isinstance(sat, bool) else None,
        recv=recv,
    )


def telemetry_fields(obj: Any, fields: tuple[str, ...]) -> dict[str, Any]:
    """The named fields of one decoded ``eagle.telemetry/1`` object, by parse_telemetry's rules.

    For readers of recordings (fit, review) that need some fields of many messages: ``fields`` are
    required (a missing one is a `MessageError` naming it), the others are not looked at. Vectors
    come back as tuples of floats, seq as an int, armed as a bool.
    """
    o = _obj(obj, TELEMETRY)
    out: dict[str, Any] = {}
    for k in fields:
        rule = _TELEMETRY_RULES.get(k)
        if rule is None:
            raise ValueError(f"fields = {k!r}: expected one of {', '.join(_TELEMETRY_RULES)}")
        if k not in o:
            raise MessageError(k, None, f"present ({TELEMETRY})")
        out[k] = rule(o)
    return out


# -- vehicle info ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class VehicleInfo:
    vehicle: str
    fs: float
    apply_policy: Literal["disarmed_only", "in_flight"]
    k_limit: float
    kind: Literal["simulated", "hardware", "hardware-in-the-loop"]
    version: str
    extra: Mapping[str, Any] | None = None  #: fields beyond the protocol's (armed, missed, ...)


_INFO_FIELDS = ("schema", "vehicle", "fs", "apply_policy", "k_limit", "kind", "version")
#: What a vehicle is: our simulation, hardware, or a flight controller flying a simulated airframe.
VEHICLE_KINDS = ("simulated", "hardware", "hardware-in-the-loop")


def info_message(
    *, vehicle: str, fs: float, apply_policy: str, k_limit: float, kind: str, version: str, **extra: Any
) -> dict:
    return {
        "schema": INFO,
        "vehicle": vehicle,
        "fs": float(fs),
        "apply_policy": apply_policy,
        "k_limit": float(k_limit),
        "kind": kind,
        "version": version,
        **extra,
    }


def parse_info(payload: bytes) -> VehicleInfo:
    o = _obj(decode(payload), INFO)
    policy = o.get("apply_policy")
    if policy not in ("disarmed_only", "in_flight"):
        raise MessageError("apply_policy", policy, "'disarmed_only' or 'in_flight'")
    kind = o.get("kind")
    if kind not in VEHICLE_KINDS:
        raise MessageError("kind", kind, "'simulated', 'hardware' or 'hardware-in-the-loop'")
    return VehicleInfo(
        vehicle=check_vehicle_name(o.get("vehicle")),
        fs=float(_num(o, "fs")),
        apply_policy=policy,
        k_limit=float(_num(o, "k_limit")),
        kind=kind,
        version=_str(o, "version"),
        extra={k: v for k, v in o.items() if k not in _INFO_FIELDS},
    )


# -- push replies ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Ack:
    id: str
    previous_id: str
    t: float


@dataclass(frozen=True)
class Reject:
    id: str
    code: str
    reason: str
    retry_after_s: float | None = None  #: with code ``busy``: when the vehicle takes one again (s)


def ack_message(*, id: str, previous_id: str, t: float) -> dict:
    return {"schema": ACK, "status": "applied", "id": id, "previous_id": previous_id, "t": float(t)}


def reject_message(*, code: str, reason: str, id: str = "") -> dict:
    return {"schema": REJECT, "id": id, "code": code, "reason": reason}


def parse_push_reply(payload: bytes, *, ok: bool) -> Ack | Reject:
    """An ``ok`` reply must be an ack, an error reply a reject (protocol: exactly one of the two)."""
    if ok:
        o = _obj(decode(payload), ACK)
        if o.get("status") != "applied":
            raise MessageError("status", o.get("status"), "'applied'")
        return Ack(
            id=_str(o, "id"),
            previous_id=_str(o, "previous_id") if o.get("previous_id") is not None else "",
            t=_clock(o, "t"),
        )
    o = _obj(decode(payload), REJECT)
    rid = o.get("id")
    return Reject(
        id=rid if isinstance(rid, str) else "",
        code=_str(o, "code"),
        reason=_str(o, "reason"),
        retry_after_s=retry_after(o),
    )


#: The longest ``retry_after_s`` a tuner waits for; a larger one is read as this.
MAX_RETRY_AFTER_S = 60.0


def retry_after(o: Mapping[str, Any]) -> float | None:
    """A reject's ``retry_after_s`` (s) if it is a number in [0, MAX_RETRY_AFTER_S] (larger: the
    maximum), else None: a vehicle cannot make a tuner wait longer, or wait on garbage."""
    v = o.get("retry_after_s")
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not _finite(v) or v < 0:
        return None
    return float(min(v, MAX_RETRY_AFTER_S))


# -- commands (extension) --------------------------------------------------------------------------


@dataclass(frozen=True)
class Command:
    cmd: Literal["arm", "disarm", "set_ref", "kick", "reset", "set_model"]
    q_ref: tuple[float, float, float, float] | None = None
    torque: tuple[float, float, float] | None = None
    duration: float | None = None
    params: Mapping[str, Any] | None = None  #: set_model: core.params sections (SI units)
    source: str = ""  #: set_model: what the new parameters come from (a fit, a preset), for the log


#: Largest tilt of a reference the vehicle accepts (rad): a tuning rig, not aerobatics.
MAX_REF_TILT = math.radians(60.0)
MAX_KICK_TORQUE = 2.0  # N m
MAX_KICK_DURATION = 1.0  # s


def cmd_message(cmd: str, **fields: Any) -> dict:
    return {"schema": CMD, "cmd": cmd, **fields}


def parse_cmd(payload: bytes | Mapping[str, Any]) -> Command:
    """Validate an ``eagle.cmd/1`` request (bytes or decoded). `MessageError.code` is `schema` or `value`."""
    # Decoded JSON that is not an object (a string, a number, a list) is refused by _obj like any
    # other bad payload; only bytes are decoded here.
    o = _obj(decode(payload) if isinstance(payload, (bytes, bytearray, memoryview)) else payload, CMD)
    cmd = o.get("cmd")
    if cmd not in CMD_NAMES:
        raise MessageError("cmd", cmd, f"one of {', '.join(CMD_NAMES)}")
    if cmd == "set_ref":
        q = _vec(o, "q_ref", 4)
        norm = math.sqrt(sum(x * x for x in q))
        if abs(norm - 1.0) > 1e-3:
            raise MessageError(
                "q_ref", list(q), "a unit quaternion (w, x, y, z), |q| = 1 within 1e-3", code="value"
            )
        w, x, y, z = (c / norm for c in q)
        if w < 0:  # q and -q are one rotation; keep w >= 0 like the reduced state (2.12)
            w, x, y, z = -w, -x, -y, -z
        q = (w, x, y, z)
        tilt = 2.0 * math.acos(min(1.0, math.sqrt(q[0] ** 2 + q[3] ** 2)))
        if tilt > MAX_REF_TILT:
            raise MessageError(
                "q_ref", list(q), f"a tilt of at most {math.degrees(MAX_REF_TILT):.0f} degrees", code="value"
            )
        return Command(cmd=cmd, q_ref=q)
    if cmd == "kick":
        torque = _vec(o, "torque", 3)
        if max(abs(x) for x in torque) > MAX_KICK_TORQUE:
            raise MessageError("torque", list(torque), f"|entries| <= {MAX_KICK_TORQUE} N m", code="value")
        duration = float(_num(o, "duration"))
        if not 0.0 < duration <= MAX_KICK_DURATION:
            raise MessageError(
                "duration", duration, f"a duration in (0, {MAX_KICK_DURATION}] s", code="value"
            )
        return Command(cmd=cmd, torque=torque, duration=duration)
    if cmd == "set_model":
        params = o.get("params")
        if not isinstance(params, Mapping) or not all(isinstance(v, Mapping) for v in params.values()):
            raise MessageError(
                "params", params, "an object of parameter sections (airframe, propeller, motor)"
            )
        source = o.get("source", "")
        if not isinstance(source, str) or len(source) > 200 or not _printable(source):
            raise MessageError("source", source, "printable text of at most 200 characters")
        return Command(cmd=cmd, params=params, source=source)
    return Command(cmd=cmd)


def cmd_ack_message(*, cmd: str, armed: bool, q_ref: Iterable[float], t: float) -> dict:
    return {"schema": CMD_ACK, "cmd": cmd, "armed": bool(armed), "q_ref": _r(q_ref), "t": float(t)}
