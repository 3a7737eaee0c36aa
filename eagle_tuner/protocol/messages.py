"""Key expressions and the JSON messages of docs/protocol.md, other than the GainSet itself.

The one owner of the protocol's message types: the link's both ends, the recorder, the fit and the
flight review all encode and decode ``eagle.telemetry/1`` here (one table of fields, `TELEMETRY_FIELDS`,
from which one encoder and one set of rules are derived, so what one side writes the others read
alike), so this module imports neither zenoh nor viser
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
import sys
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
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
    "telemetry_texts",
    "telemetry_table",
    "TelemetryCodec",
    "TelemetryField",
    "TELEMETRY_FIELDS",
    "COUNT_MAX",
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


# -- telemetry: the table --------------------------------------------------------------------------

#: A telemetry field's JSON type (JSON Schema's names); an "array" is a list of ``length`` numbers.
FieldType = Literal["string", "integer", "number", "boolean", "array"]
#: ``required``: every sample has it; ``extension``: a vehicle may send it, a receiver may ignore it;
#: ``recording``: what a recording adds beside the vehicle's fields (never sent by a vehicle).
Presence = Literal["required", "extension", "recording"]
#: A field's rule: (decoded object, key) -> the value, or a `MessageError` naming the key.
Rule = Callable[[Mapping[str, Any], str], Any]
#: The largest count (seq, missed): what an int64 array and an MCAP field hold.
COUNT_MAX = 2**63 - 1


@dataclass(frozen=True)
class TelemetryField:
    """One row of the telemetry table (`TELEMETRY_FIELDS`, read from `Telemetry`'s fields)."""

    name: str
    type: FieldType
    length: int | None  #: an array's number of entries; None otherwise
    unit: str  #: "" for a number without one (a quaternion's entries)
    bounds: tuple[float, float] | None  #: the closed range of a number; None: any finite one
    description: str
    presence: Presence
    rule: Rule = dataclasses.field(repr=False, compare=False)
    pattern: re.Pattern[str] | None = None  #: what a string matches (else: printable text)


def _meta(
    description: str,
    *,
    unit: str = "",
    bounds: tuple[float, float] | None = None,
    rule: Rule | None = None,
    pattern: re.Pattern[str] | None = None,
    recording: bool = False,
) -> dict[str, Any]:
    """The ``metadata`` of one of `Telemetry`'s fields: the rest of its row in the table (the name
    and the type are the field's; required unless it has a default, then an extension)."""
    return {
        "telemetry": {
            "description": description,
            "unit": unit,
            "bounds": bounds,
            "rule": rule,
            "pattern": pattern,
            "recording": recording,
        }
    }


def _vehicle_rule(o: Mapping[str, Any], key: str) -> str:
    return check_vehicle_name(o.get(key))


def _integer(o: Mapping[str, Any], key: str, lo: int, hi: int) -> int:
    v = o.get(key)
    if type(v) is not int or not lo <= v <= hi:
        span = "[0, 2^63)" if (lo, hi) == (0, COUNT_MAX) else f"[{lo}, {hi}]"
        raise MessageError(key, v, f"an integer in {span}")
    return v


def _clock(o: Mapping[str, Any], key: str) -> float:
    """The vehicle's clock in s (T_RANGE)."""
    v = o.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not T_RANGE[0] <= v <= T_RANGE[1]:
        raise MessageError(key, v, f"the vehicle's clock in s, in [{T_RANGE[0]:g}, {T_RANGE[1]:g}]")
    return float(v)


def _stamp(o: Mapping[str, Any], key: str) -> float:
    v = o.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not STAMP_RANGE[0] <= v <= STAMP_RANGE[1]:
        raise MessageError(key, v, f"a Unix time in s in [{STAMP_RANGE[0]:g}, {STAMP_RANGE[1]:g}]")
    return float(v)


def _ranged(o: Mapping[str, Any], key: str, lo: float, hi: float, unit: str) -> float:
    v = o.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
        raise MessageError(key, v, f"a number in [{lo:g}, {hi:g}]" + (f" {unit}" if unit else ""))
    return float(v)


def _number(o: Mapping[str, Any], key: str) -> float:
    return float(_num(o, key))


def _text(o: Mapping[str, Any], key: str) -> str:
    v = o.get(key)
    if not isinstance(v, str) or len(v) > _GAINS_ID_MAX or not _printable(v):
        raise MessageError(key, v, f"printable text of at most {_GAINS_ID_MAX} characters")
    return v


def _flag(o: Mapping[str, Any], key: str) -> bool:
    v = o.get(key)
    if not isinstance(v, bool):
        raise MessageError(key, v, "true or false")
    return v


def _lenient_flag(o: Mapping[str, Any], key: str) -> bool | None:
    """``saturated`` as receivers always read it: anything but true or false is not known (None)."""
    v = o.get(key)
    return v if isinstance(v, bool) else None


def _default_rule(
    kind: FieldType,
    length: int | None,
    bounds: tuple[float, float] | None,
    unit: str,
    pattern: re.Pattern[str] | None,
) -> Rule:
    """The rule of a field that names none, from its type, length and bounds."""
    if kind == "array":
        n = length or 0
        return lambda o, k: _vec(o, k, n)
    if kind == "boolean":
        return _flag
    if kind == "string":
        if pattern is None:
            return _text
        rx = pattern

        def _match(o: Mapping[str, Any], k: str) -> str:
            v = o.get(k)
            if not isinstance(v, str) or not rx.match(v):
                raise MessageError(k, v, f"text matching {rx.pattern}")
            return v

        return _match
    if kind == "integer":
        lo, hi = (int(b) for b in bounds or (0, COUNT_MAX))
        return lambda o, k: _integer(o, k, lo, hi)
    if bounds is None:
        return _number
    blo, bhi = bounds
    return lambda o, k: _ranged(o, k, blo, bhi, unit)


_NONE = type(None)
_PY_TYPES: dict[Any, FieldType] = {str: "string", bool: "boolean", int: "integer", float: "number"}
_JSON_PY: dict[str, Any] = {"string": str, "boolean": bool, "integer": int, "number": float}


def _json_type(hint: Any, where: str) -> tuple[FieldType, int | None, bool]:
    """(JSON type, array length, optional) of a field's annotation."""
    args = typing.get_args(hint)
    optional = False
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and _NONE in args:
        rest = [a for a in args if a is not _NONE]
        if len(rest) == 1:
            hint, optional = rest[0], True
            args = typing.get_args(hint)
    if hint in _PY_TYPES:
        return _PY_TYPES[hint], None, optional
    if typing.get_origin(hint) is tuple and args and all(a is float for a in args):
        return "array", len(args), optional
    raise TypeError(
        f"{where}: {hint!r}: expected str, bool, int, float or a tuple of floats (or with | None)"
    )


def telemetry_table(cls: type) -> tuple[TelemetryField, ...]:
    """The rows of a telemetry dataclass (`Telemetry`, or one extended by a test): each field's name,
    its JSON type and array length from its annotation, the rest from its ``metadata`` (`_meta`)."""
    hints = typing.get_type_hints(cls)
    rows = []
    for f in dataclasses.fields(cls):
        where = f"{cls.__name__}.{f.name}"
        meta = f.metadata.get("telemetry")
        if meta is None:
            raise TypeError(f"{where}: expected a row of the telemetry table (metadata=_meta(...))")
        kind, length, optional = _json_type(hints[f.name], where)
        has_default = f.default is not dataclasses.MISSING
        presence: Presence = "recording" if meta["recording"] else "extension" if has_default else "required"
        if presence == "extension" and (f.default is not None or not optional):
            raise TypeError(f"{where}: an extension field is optional: expected '| None = None'")
        rule = meta["rule"] or _default_rule(kind, length, meta["bounds"], meta["unit"], meta["pattern"])
        rows.append(
            TelemetryField(
                name=f.name,
                type=kind,
                length=length,
                unit=meta["unit"],
                bounds=meta["bounds"],
                description=meta["description"],
                presence=presence,
                rule=rule,
                pattern=meta["pattern"],
            )
        )
    return tuple(rows)


# -- telemetry -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Telemetry:
    """One control sample as the tuner receives it. ``recv`` is the receiver's Unix time (s).

    Its fields are the protocol's table of telemetry fields (`TELEMETRY_FIELDS`): each one's name,
    type, length, unit, bounds and rule. The codec (message, rules, the compiled fast path, the
    bulk template), the recording's JSON Schema (schemas.py), the node's forwarding of an
    airframe's sample, the recorder, the importer and the table of docs/protocol.md are derived
    from it, so a new field is one line here (tests/test_protocol_table.py adds one).
    """

    vehicle: str = field(metadata=_meta("the vehicle's name", rule=_vehicle_rule, pattern=VEHICLE_RE))
    seq: int = field(
        metadata=_meta(
            "sample counter: +1 per published sample (a gap is lost samples)", bounds=(0, COUNT_MAX)
        )
    )
    t: float = field(metadata=_meta("the vehicle's clock", unit="s", bounds=T_RANGE, rule=_clock))
    q: tuple[float, float, float, float] = field(metadata=_meta("attitude quaternion (w, x, y, z)"))
    w: tuple[float, float, float] = field(metadata=_meta("body rates", unit="rad/s"))
    n_hat: tuple[float, float, float] = field(
        metadata=_meta("estimated motor-speed deviations from hover", unit="rps")
    )
    u: tuple[float, float, float] = field(
        metadata=_meta("command after saturation (differential throttle; 1 = full)", unit="throttle")
    )
    q_ref: tuple[float, float, float, float] = field(metadata=_meta("reference quaternion (w, x, y, z)"))
    gains_id: str = field(metadata=_meta("id of the GainSet this sample ran on"))
    armed: bool = field(metadata=_meta("the attitude loop is closed (motors on)"))
    thrust: float = field(metadata=_meta("the hover throttle held (0 disarmed)", unit="throttle"))
    stamp: float | None = field(
        default=None,
        metadata=_meta(
            "the vehicle's Unix wall clock at publication", unit="s", bounds=STAMP_RANGE, rule=_stamp
        ),
    )
    missed: int | None = field(
        default=None,
        metadata=_meta("control deadlines the vehicle's loop missed so far", bounds=(0, COUNT_MAX)),
    )
    saturated: bool | None = field(
        default=None, metadata=_meta("the command was limited this sample", rule=_lenient_flag)
    )
    recv: float = field(
        default=0.0, metadata=_meta("the tuner's Unix time at reception", unit="s", recording=True)
    )

    @property
    def latency(self) -> float | None:
        """recv - stamp (s): meaningful when both clocks agree (same machine, or NTP)."""
        return None if self.stamp is None or not self.recv else self.recv - self.stamp

    def message(self, *, recv: bool = True) -> dict:
        """This sample as an ``eagle.telemetry/1`` object; with ``recv`` (s) when asked (the
        recorder keeps the reception time beside the vehicle's fields)."""
        values = dict(self.__dict__)
        if not recv:
            values["recv"] = None
        return _CODEC.message(**values)


def _r(v: Iterable[float]) -> list[float]:
    return [float(x) for x in v]


_CONVERT: dict[str, Callable[[Any], Any]] = {
    "string": lambda v: v,
    "integer": int,
    "number": float,
    "boolean": bool,
    "array": _r,
}
#: How the bulk template writes each type (see `TelemetryCodec.template`).
_TEMPLATE_FORMAT = {"string": "%s", "integer": "%d", "number": "%r", "boolean": "%s"}
#: A vector whose float sum is this large goes the slow way: only there can int literals summed
#: exactly (the rules' sum) and as floats (msgspec's) disagree on finiteness.
_VEC_SUM_MAX = 1e300
_FLOAT_MAX = sys.float_info.max
_new_object = object.__new__

T = typing.TypeVar("T")


class TelemetryCodec(typing.Generic[T]):
    """Everything the protocol does with a telemetry sample, derived from one table (the fields of
    ``cls``, `telemetry_table`): the message builder, the rules, the compiled fast path and the
    bulk template. The module's functions are those of ``TelemetryCodec(Telemetry)``."""

    def __init__(self, cls: type[T]) -> None:
        self.cls = cls
        self.fields = telemetry_table(cls)
        rows = self.fields
        self.names = tuple(r.name for r in rows)
        self.required = tuple(r for r in rows if r.presence == "required")
        self.vectors = {r.name: r.length or 0 for r in rows if r.type == "array"}
        self.rules: dict[str, Rule] = {r.name: r.rule for r in self.required}
        self._required_rules = tuple(self.rules.items())
        self._extension_rules = tuple((r.name, r.rule) for r in rows if r.presence == "extension")
        self._out = tuple((r.name, _CONVERT[r.type], r.presence == "required") for r in rows)
        sent = [r for r in rows if r.presence != "recording"]
        self._sent = tuple(r.name for r in sent)
        self._recv = "recv" in self.names
        # the fast path's checks beyond the types (`fast`), by kind
        self._ranges = tuple(
            (r.name, *(r.bounds or (-_FLOAT_MAX, _FLOAT_MAX)))
            for r in sent
            if r.type in ("integer", "number")
        )
        self._vector_names = tuple(r.name for r in sent if r.type == "array")
        self._patterns = tuple(
            (r.name, r.pattern) for r in sent if r.type == "string" and r.pattern is not None
        )
        self._texts = tuple(r.name for r in sent if r.type == "string" and r.pattern is None)
        self.template = self.template_of(r.name for r in self.required)
        self.wire = self._wire_struct(sent)
        self._decoder: msgspec.json.Decoder[Any] = msgspec.json.Decoder(self.wire)
        #: An ``eagle.telemetry/1`` object from the fields as keywords (hot path: one per sample, so
        #: no validation here); an optional field given None is left out.
        self.message: Callable[..., dict[str, Any]] = self._compile_message()
        #: ``(payload, recv)`` -> a sample when it is a well-formed one this path can judge, else
        #: None (`_compile_fast`).
        self.fast: Callable[[bytes, float], T | None] = self._compile_fast(sent)

    @staticmethod
    def _wire_struct(sent: list[TelemetryField]) -> type:
        """What a vehicle of this protocol sends, as msgspec decodes it in one compiled pass: the
        types only. It is the fast path of `parse`, never its judge (see `fast`)."""
        fields: list[tuple] = [("schema", str)]
        for r in sent:
            py: Any = (
                _JSON_PY[r.type] if r.type != "array" else tuple.__class_getitem__((float,) * (r.length or 0))
            )
            if r.presence == "required":
                fields.append((r.name, py))
            else:
                fields.append((r.name, py | None, None))
        return msgspec.defstruct("_TelemetryWire", fields, forbid_unknown_fields=True)

    # The message builder and the fast path are compiled from the table, as `dataclasses` compiles
    # an __init__: one line per field, as fast as the hand-written functions they replace (a loop
    # over the table cost ~2.5x per message, benchmarks/bench_link.py's hot path).
    def _compile_message(self) -> Callable[..., dict[str, Any]]:
        required = [n for n, _, req in self._out if req]
        optional = [n for n, _, req in self._out if not req]
        env: dict[str, Any] = {"TELEMETRY": TELEMETRY}
        items = ['"schema": TELEMETRY']
        lines = []
        for r in self.fields:
            env[f"_c_{r.name}"] = _CONVERT[r.type]
            value = f"[float(x) for x in {r.name}]" if r.type == "array" else f"_c_{r.name}({r.name})"
            if r.type == "string":
                value = r.name
            if r.presence == "required":
                items.append(f"{r.name!r}: {value}")
            else:
                lines.append(f"    if {r.name} is not None:\n        msg[{r.name!r}] = {value}")
        args = ", ".join([*required, *(f"{n}=None" for n in optional)])
        src = f"def telemetry_message(*, {args}):\n    msg = {{{', '.join(items)}}}\n"
        src += "".join(line + "\n" for line in lines) + "    return msg\n"
        exec(src, env)  # noqa: S102 - the source is built from the table's identifiers only
        fn = env["telemetry_message"]
        fn.__module__ = __name__
        fn.__doc__ = f"An ``{TELEMETRY}`` object of {self.cls.__name__}'s fields (`TelemetryCodec`)."
        return typing.cast(Callable[..., dict[str, Any]], fn)

    def _compile_fast(self, sent: list[TelemetryField]) -> Callable[[bytes, float], T | None]:
        """Accepts only what the rules (`by_rules`) accept, giving the same values: msgspec checks
        the types (bool is not a number, an int no float, no NaN/Infinity literal, UTF-8, no
        trailing bytes, no number beyond the float range; duplicate keys: the last, as json.loads),
        the lines below the rest from the table (bounds, patterns, printable text). Anything else
        (an unknown field, a null vector, a value out of range) returns None and the rules
        themselves judge it, so every refusal names the same field as before."""
        env: dict[str, Any] = {
            "_decode": self._decoder.decode,
            "_errors": (msgspec.DecodeError, RecursionError),  # ValidationError is a DecodeError
            "TELEMETRY": TELEMETRY,
            "_new": _new_object,
            "_cls": self.cls,
            "_printable": _printable,
            "_TEXT_MAX": _GAINS_ID_MAX,
            "_VEC": _VEC_SUM_MAX,
        }
        body = [
            "    try:",
            "        m = _decode(payload)",
            "    except _errors:",
            "        return None",
            "    if m.schema != TELEMETRY:",
            "        return None",
        ]
        for r in sent:
            n = r.name
            body.append(f"    {n} = m.{n}")
            guard = "" if r.presence == "required" else f"{n} is not None and "
            if r.type in ("integer", "number"):
                env[f"_lo_{n}"], env[f"_hi_{n}"] = r.bounds or (-_FLOAT_MAX, _FLOAT_MAX)
                test = f"not _lo_{n} <= {n} <= _hi_{n}"
            elif r.type == "array":
                test = f"not -_VEC < sum({n}) < _VEC"
            elif r.type == "string" and r.pattern is not None:
                env[f"_rx_{n}"] = r.pattern.match
                test = f"not _rx_{n}({n})"
            elif r.type == "string":
                test = f"(len({n}) > _TEXT_MAX or not _printable({n}))"
            else:
                continue  # a boolean: its type is all there is to check
            body.append(f"    if {guard}{test}:\n        return None")
        # A frozen dataclass's __init__ sets each field through object.__setattr__; this sets them at
        # once (the same fields, the same values; tests/test_protocol_fastpath.py compares the two).
        values = [f"{r.name}={r.name}" for r in sent]
        if self._recv:
            values.append("recv=recv")
        body += ["    tm = _new(_cls)", f"    tm.__dict__.update({', '.join(values)})", "    return tm"]
        src = "def fast_telemetry(payload, recv):\n" + "\n".join(body) + "\n"
        exec(src, env)  # noqa: S102 - the source is built from the table's identifiers only
        fn = env["fast_telemetry"]
        fn.__module__ = __name__
        fn.__doc__ = self._compile_fast.__doc__
        return typing.cast(Callable[[bytes, float], "T | None"], fn)

    def template_of(self, names: Iterable[str]) -> str:
        """The messages of these fields (in the table's order) as a %-template: strings as JSON text,
        booleans as ``true``/``false``, numbers finite (%r of a float is its JSON text)."""
        want = set(names)
        parts = [f'"schema":"{TELEMETRY}"']
        for r in self.fields:
            if r.name in want:
                fmt = (
                    "[" + ",".join(["%r"] * (r.length or 0)) + "]"
                    if r.type == "array"
                    else _TEMPLATE_FORMAT[r.type]
                )
                parts.append(f'"{r.name}":{fmt}')
        return "{" + ",".join(parts) + "}"

    def texts(self, columns: Mapping[str, Any]) -> list[str]:
        """One message text per record from columns (field -> one value per record; an array's
        column has one row of its length per record; a numpy array is read by ``tolist``): every
        required field and the optional ones given. ~3x faster than a dict and json.dumps each."""
        unknown = sorted(set(columns) - set(self.names))
        missing = [r.name for r in self.required if r.name not in columns]
        if unknown or missing:
            raise ValueError(f"columns: {unknown or missing}: expected every required field of {TELEMETRY}")
        flat: list[Iterable[Any]] = []
        for r in self.fields:
            if r.name not in columns:
                continue
            col = columns[r.name]
            col = col.tolist() if hasattr(col, "tolist") else list(col)
            if r.type == "array":
                flat.extend(zip(*col, strict=True) if col else [()] * (r.length or 0))
            elif r.type == "string":
                text = {v: json.dumps(v, ensure_ascii=False) for v in set(col)}
                flat.append([text[v] for v in col])
            elif r.type == "boolean":
                flat.append(["true" if v else "false" for v in col])
            else:
                flat.append(col)
        template = self.template_of(columns)
        return [template % args for args in zip(*flat, strict=True)]

    def by_rules(self, payload: bytes, recv: float) -> T:
        """`parse` by the rules alone (json.loads and each field's rule): the judge of the fast path."""
        o = _obj(decode(payload), TELEMETRY)
        values = {k: rule(o, k) for k, rule in self._required_rules}
        for k, rule in self._extension_rules:
            values[k] = None if o.get(k) is None else rule(o, k)
        if self._recv:
            values["recv"] = recv
        return self.cls(**values)

    def parse(self, payload: bytes, *, recv: float = 0.0) -> T:
        """Validate and convert a payload: the fast path when it takes it, else the rules."""
        if type(payload) is bytes and len(payload) <= MAX_PAYLOAD:
            tm = self.fast(payload, recv)
            if tm is not None:
                return tm
        return self.by_rules(payload, recv)

    def fields_of(self, obj: Any, fields: tuple[str, ...]) -> dict[str, Any]:
        """The named required fields of one decoded object, by the rules (`telemetry_fields`)."""
        o = _obj(obj, TELEMETRY)
        out: dict[str, Any] = {}
        for k in fields:
            rule = self.rules.get(k)
            if rule is None:
                raise ValueError(f"fields = {k!r}: expected one of {', '.join(self.rules)}")
            if k not in o:
                raise MessageError(k, None, f"present ({TELEMETRY})")
            out[k] = rule(o, k)
        return out


_CODEC = TelemetryCodec(Telemetry)
#: The protocol's table of telemetry fields (`Telemetry`'s fields; docs/protocol.md shows it).
TELEMETRY_FIELDS = _CODEC.fields
#: The vector fields of ``eagle.telemetry/1`` and their lengths (from the table).
TELEMETRY_VECTORS = _CODEC.vectors
#: The one statement of each required field's rule (parse_telemetry for the wire, telemetry_fields
#: for recordings), from the table. tests/test_protocol.py checks each rule against a bad value.
_TELEMETRY_RULES = _CODEC.rules
#: The required fields in the table's order as a %-template, for writers of many messages at once
#: (``eagle-tuner import`` through `telemetry_texts`). Arguments: vehicle and gains_id as JSON
#: strings, seq, t, q (4), w (3), n_hat (3), u (3), q_ref (4), armed as ``true``/``false``, thrust.
TELEMETRY_TEMPLATE = _CODEC.template
_TelemetryWire = _CODEC.wire
_fast_telemetry = _CODEC.fast
_rules_telemetry = _CODEC.by_rules


#: An ``eagle.telemetry/1`` object from the table's fields as keywords (hot path: one per sample,
#: so no validation here; compiled from the table, `TelemetryCodec`). ``recv`` (tuner Unix time at
#: reception, s) is what a recording adds; a vehicle never sends it.
telemetry_message: Callable[..., dict[str, Any]] = _CODEC.message


def telemetry_bytes(**fields: Any) -> bytes:
    """`telemetry_message` as a payload (compact JSON; NaN/inf refused)."""
    return encode(_CODEC.message(**fields))


def telemetry_texts(columns: Mapping[str, Any]) -> list[str]:
    """Many messages at once from columns (`TelemetryCodec.texts`; ``eagle-tuner import``)."""
    return _CODEC.texts(columns)


def parse_telemetry(payload: bytes, *, recv: float = 0.0) -> Telemetry:
    """Validate and convert a telemetry payload; `MessageError` names the first bad field.

    A well-formed sample takes the compiled fast path (`_fast_telemetry`: one msgspec pass, ~5x
    cheaper); whatever it does not accept goes through the rules, which refuse or accept it exactly
    as they always did."""
    if type(payload) is bytes and len(payload) <= MAX_PAYLOAD:
        tm = _fast_telemetry(payload, recv)
        if tm is not None:
            return tm
    return _rules_telemetry(payload, recv)


def telemetry_fields(obj: Any, fields: tuple[str, ...]) -> dict[str, Any]:
    """The named fields of one decoded ``eagle.telemetry/1`` object, by parse_telemetry's rules.

    For readers of recordings (fit, review) that need some fields of many messages: ``fields`` are
    required (a missing one is a `MessageError` naming it), the others are not looked at. Vectors
    come back as tuples of floats, seq as an int, armed as a bool.
    """
    return _CODEC.fields_of(obj, fields)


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
