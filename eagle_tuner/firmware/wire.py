"""The serial protocol between a flight controller and its companion computer, in Python: the same
bytes as eagle_tuner/firmware/c/eagle_link.c (docs/firmware.md, "Serial protocol").

A frame is ``COBS(type, version, payload, CRC-16/CCITT-FALSE little-endian) 0x00``; decoded it is at
most `FRAME_MAX` bytes. The gain-set bytes (`gain_bytes`) carry the set's protocol id as 8 opaque
bytes; the controller checks the SHA-256 prefix of what it received (`wire_id`) against the one
announced in BEGIN and echoes what it computed in RESULT. Pure functions and one bounded
`Deframer`; no I/O.
"""

from __future__ import annotations

import binascii
import hashlib
import math
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..core import gainset as gs_mod
from ..core.errors import FieldError

__all__ = [
    "FRAME_MAX",
    "ENCODED_MAX",
    "CHUNK_MAX",
    "BLOB_SIZE",
    "VERSION",
    "Msg",
    "CODES",
    "WireError",
    "crc16",
    "cobs_encode",
    "cobs_decode",
    "frame",
    "Deframer",
    "gain_bytes",
    "wire_id",
    "model_id",
    "hello",
    "begin",
    "chunk",
    "commit",
    "arm",
    "disarm",
    "reference",
    "Info",
    "ChunkAck",
    "Result",
    "CmdAck",
    "State",
    "WireErrorReply",
    "parse",
    "reject_reason",
    "STATE_FRAME_BYTES",
]

FRAME_MAX = 256  #: decoded bytes of a frame: type, version, payload, CRC
ENCODED_MAX = FRAME_MAX + 2  #: COBS bytes of the largest frame, without its zero delimiter
CHUNK_MAX = 200  #: gain-set bytes per CHUNK
BLOB_SIZE = 1992  #: the gain-set bytes (version 1)
VERSION = 1  #: every message type is at version 1


class Msg:
    """Message types (companion -> controller below 0x80, controller -> companion above)."""

    HELLO, BEGIN, CHUNK, COMMIT, ARM, DISARM, REFERENCE = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
    INFO, CHUNK_ACK, RESULT, CMD_ACK, STATE, ERROR = 0x81, 0x82, 0x83, 0x84, 0x85, 0x8F


#: The controller's reject codes (eagle_fc.h): number -> the protocol's name (docs/protocol.md).
CODES = {
    1: "schema",
    2: "shape",
    3: "non_finite",
    4: "integrity",
    5: "rate",
    6: "limit",
    7: "model",
    8: "unstable",
    9: "observer_unstable",
    10: "armed",
    11: "busy",
    12: "sensors",
}


class WireError(FieldError, ValueError):
    """Bytes that are not a valid message: the field, the value and what was expected."""


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (polynomial 0x1021, initial 0xFFFF, no reflection), as eagle_crc16."""
    return binascii.crc_hqx(data, 0xFFFF)


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: no zero byte in the result (length + len / 254 + 1)."""
    out = bytearray()
    for block in data.split(b"\0"):
        while len(block) >= 254:
            out += b"\xff" + block[:254]
            block = block[254:]
        out += bytes([len(block) + 1]) + block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """The inverse of `cobs_encode`; WireError if ``data`` is not valid COBS."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        i += 1
        if code == 0 or i + code - 1 > n:
            raise WireError("cobs", code, "a code byte that stays inside the frame")
        block = data[i : i + code - 1]
        if 0 in block:
            raise WireError("cobs", "a zero byte", "no zero inside a frame")
        out += block
        i += code - 1
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def frame(msg_type: int, payload: bytes = b"", version: int = VERSION) -> bytes:
    """The bytes on the line for one message, delimiter included."""
    raw = bytes([msg_type, version]) + payload
    if len(raw) + 2 > FRAME_MAX:
        raise WireError("payload", len(payload), f"at most {FRAME_MAX - 4} bytes")
    return cobs_encode(raw + struct.pack("<H", crc16(raw))) + b"\0"


class Deframer:
    """Bytes in, (type, version, payload) out: bounded (a frame longer than `ENCODED_MAX` is dropped
    whole up to the next zero byte) and resynchronising (a bad frame costs only itself).

    Counters: ``frames``, ``crc_errors``, ``cobs_errors``, ``overflows``, ``bytes``.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._overflow = False
        self.frames = self.crc_errors = self.cobs_errors = self.overflows = self.bytes = 0

    def feed(self, data: bytes) -> Iterator[tuple[int, int, bytes]]:
        """Yield every complete, CRC-correct frame in ``data`` (with what came before)."""
        self.bytes += len(data)
        parts = data.split(b"\0")
        for i, part in enumerate(parts):
            if not self._overflow:
                if len(self._buf) + len(part) > ENCODED_MAX:
                    self._overflow = True
                    self._buf.clear()
                else:
                    self._buf += part
            if i == len(parts) - 1:
                break  # no delimiter after the last part: it waits for more bytes
            if self._overflow:
                self.overflows += 1
            elif self._buf:
                got = self._decode(bytes(self._buf))
                if got is not None:
                    yield got
            self._buf.clear()
            self._overflow = False

    def _decode(self, enc: bytes) -> tuple[int, int, bytes] | None:
        try:
            raw = cobs_decode(enc)
        except WireError:
            self.cobs_errors += 1
            return None
        if len(raw) < 4:
            self.cobs_errors += 1
            return None
        if crc16(raw[:-2]) != struct.unpack_from("<H", raw, len(raw) - 2)[0]:
            self.crc_errors += 1
            return None
        self.frames += 1
        return raw[0], raw[1], raw[2:-2]


# -- the gain-set bytes ---------------------------------------------------------------------------


def _f64(a: npt.ArrayLike, n: int) -> bytes:
    v = np.asarray(a, dtype="<f8").reshape(-1)
    if v.size != n:
        raise WireError("matrix", list(np.shape(a)), f"{n} entries")
    return v.tobytes()


def gain_bytes(c: gs_mod.Controller) -> bytes:
    """The 1992 gain-set bytes of a Controller (docs/firmware.md, "Gain-set bytes").

    Parameters
    ----------
    c : Controller
        fs (Hz), Ad 9x9, Bd 9x3, Cd 6x9 (the companion's model), K 3x9, L 9x6, observer,
        u_max (3,) (fractions of full throttle), id (16 hex digits), allow_in_flight.

    Returns
    -------
    bytes
        version 1, 9, 3, 6, observer (1 predictor, 2 current), flags, 0, 0, fs f64, the id's 8
        bytes, Ad, Bd, Cd, K, L, u_max as little-endian float64, row-major.
    """
    try:
        gid = bytes.fromhex(c.id)
    except ValueError:
        gid = b""
    if len(gid) != 8:
        raise WireError("id", c.id, "16 hex digits")
    obs = {"predictor": 1, "current": 2}.get(c.observer)
    if obs is None:
        raise WireError("observer", c.observer, "'predictor' or 'current'")
    head = struct.pack("<BBBBBBBBd", 1, 9, 3, 6, obs, 1 if c.allow_in_flight else 0, 0, 0, float(c.fs))
    body = b"".join(
        _f64(getattr(c, k), n)
        for k, n in (("Ad", 81), ("Bd", 27), ("Cd", 54), ("K", 27), ("L", 54), ("u_max", 3))
    )
    out = head + gid + body
    assert len(out) == BLOB_SIZE, len(out)
    return out


def wire_id(blob: bytes) -> str:
    """The first 8 bytes of SHA-256 over the gain-set bytes, as 16 hex digits (what RESULT echoes)."""
    return hashlib.sha256(blob).digest()[:8].hex()


def model_id(model: gs_mod.VehicleModel) -> str:
    """What a flight controller reports as its model id: SHA-256 of Ad, Bd, Cd as little-endian
    float64 (row-major, in that order), first 8 bytes as 16 hex digits."""
    body = b"".join(np.asarray(getattr(model, k), dtype="<f8").tobytes() for k in ("Ad", "Bd", "Cd"))
    return hashlib.sha256(body).digest()[:8].hex()


# -- companion -> controller ---------------------------------------------------------------------


def hello() -> bytes:
    """HELLO: ask for INFO."""
    return frame(Msg.HELLO)


def begin(token: int, total: int, claimed: bytes) -> bytes:
    """BEGIN: token u16, total u16, the gain-set bytes' SHA-256 prefix (8 bytes)."""
    return frame(Msg.BEGIN, struct.pack("<HH", token & 0xFFFF, total) + bytes(claimed[:8]))


def chunk(token: int, offset: int, data: bytes) -> bytes:
    """CHUNK: token u16, offset u16, 1..CHUNK_MAX bytes."""
    return frame(Msg.CHUNK, struct.pack("<HH", token & 0xFFFF, offset) + data)


def commit(token: int) -> bytes:
    """COMMIT: token u16 (check what arrived, then apply or reject it)."""
    return frame(Msg.COMMIT, struct.pack("<H", token & 0xFFFF))


def arm(token: int) -> bytes:
    """ARM: token u16."""
    return frame(Msg.ARM, struct.pack("<H", token & 0xFFFF))


def disarm(token: int) -> bytes:
    """DISARM: token u16."""
    return frame(Msg.DISARM, struct.pack("<H", token & 0xFFFF))


def reference(token: int, q: Iterable[float]) -> bytes:
    """REFERENCE: token u16, q_ref (w, x, y, z) float64 x 4, unit."""
    return frame(Msg.REFERENCE, struct.pack("<H4d", token & 0xFFFF, *(float(x) for x in q)))


# -- controller -> companion ---------------------------------------------------------------------


@dataclass(frozen=True)
class Info:
    """INFO: what the controller is and has done (counters since power-up)."""

    protocol: int
    real_bytes: int  #: 4: a float build, 8: double
    policy_in_flight: bool
    armed: bool
    fs: float  #: Hz
    k_limit: float
    u_limit: float
    model_tol: float
    model_id: str
    gains_id: str
    wire_id: str  #: 0000000000000000: the built-in set
    blob_size: int
    chunk_max: int
    frames_ok: int
    frame_errors: int
    overflows: int
    state_dropped: int
    applied: int
    rejected: int
    sensor_faults: int
    missed: int


@dataclass(frozen=True)
class ChunkAck:
    token: int
    next: int  #: bytes received in order so far; 0xFFFF: no upload of that token (begin again)


@dataclass(frozen=True)
class Result:
    """RESULT of an upload: applied (swapped in at a sample boundary) or rejected with a code."""

    token: int
    applied: bool
    code: str  #: "" when applied, else a CODES name
    detail: int
    value: float
    wire_id: str  #: what the controller computed over the bytes it received
    gains_id: str  #: the set's protocol id as carried in them
    previous_id: str
    retry_after_s: float


@dataclass(frozen=True)
class CmdAck:
    token: int
    cmd: int
    code: str  #: "" when done, else a CODES name ("busy", "sensors", "schema")
    armed: bool


@dataclass(frozen=True)
class State:
    """One control sample as the controller streams it (units as in eagle.telemetry/1)."""

    seq: int
    t: float  #: s, the controller's clock
    q: tuple  #: attitude (w, x, y, z) the step used
    w: tuple  #: rad/s
    n_hat: tuple  #: rev/s
    u: tuple  #: fraction of full throttle, after saturation
    q_ref: tuple
    gains_id: str
    armed: bool
    saturated: bool
    sensor_fault: bool
    uploading: bool
    thrust: float
    missed: int


@dataclass(frozen=True)
class WireErrorReply:
    """ERROR: the controller could not take a message (unknown type, version or length)."""

    msg_type: int
    version: int
    code: str


STATE_FRAME_BYTES = len(frame(Msg.STATE, bytes(95)))  #: the line's bytes per sample (worst case)


def _hex(b: bytes) -> str:
    return bytes(b).hex()


def _tuple(values: Iterable[float]) -> tuple:
    return tuple(float(x) for x in values)


_SIZES = {Msg.INFO: 96, Msg.CHUNK_ACK: 4, Msg.RESULT: 39, Msg.CMD_ACK: 5, Msg.STATE: 95, Msg.ERROR: 3}


def parse(
    msg_type: int, version: int, p: bytes
) -> State | ChunkAck | Result | CmdAck | WireErrorReply | Info:
    """A controller's message as its dataclass; WireError for another version, type or length."""
    if version != VERSION:
        raise WireError("version", version, f"{VERSION} for type 0x{msg_type:02x}")
    size = _SIZES.get(msg_type)
    if size is None:
        raise WireError("type", f"0x{msg_type:02x}", "a controller -> companion message")
    if len(p) != size:
        raise WireError("length", len(p), f"{size} bytes for type 0x{msg_type:02x}")
    if msg_type == Msg.STATE:
        seq, t = struct.unpack_from("<Id", p, 0)
        f = struct.unpack_from("<17f", p, 12)
        flags = p[88]
        (thrust,) = struct.unpack_from("<f", p, 89)
        (missed,) = struct.unpack_from("<H", p, 93)
        return State(
            seq=seq,
            t=t,
            q=_tuple(f[0:4]),
            w=_tuple(f[4:7]),
            n_hat=_tuple(f[7:10]),
            u=_tuple(f[10:13]),
            q_ref=_tuple(f[13:17]),
            gains_id=_hex(p[80:88]),
            armed=bool(flags & 1),
            saturated=bool(flags & 2),
            sensor_fault=bool(flags & 4),
            uploading=bool(flags & 8),
            thrust=float(thrust),
            missed=missed,
        )
    if msg_type == Msg.CHUNK_ACK:
        return ChunkAck(*struct.unpack("<HH", p))
    if msg_type == Msg.RESULT:
        token, status, code, detail, value = struct.unpack_from("<HBBBd", p, 0)
        (retry,) = struct.unpack_from("<H", p, 37)
        return Result(
            token=token,
            applied=status == 1,
            code="" if status == 1 else CODES.get(code, f"code {code}"),
            detail=detail,
            value=value,
            wire_id=_hex(p[13:21]),
            gains_id=_hex(p[21:29]),
            previous_id=_hex(p[29:37]),
            retry_after_s=retry / 1000.0,
        )
    if msg_type == Msg.CMD_ACK:
        token, cmd, status, armed = struct.unpack("<HBBB", p)
        return CmdAck(token, cmd, "" if status == 0 else CODES.get(status, f"code {status}"), bool(armed))
    if msg_type == Msg.ERROR:
        return WireErrorReply(p[0], p[1], CODES.get(p[2], f"code {p[2]}"))
    proto, real, pol, armed_ = p[0], p[1], p[2], p[3]
    fs, k_limit, u_limit, tol = struct.unpack_from("<4d", p, 4)
    blob, cmax = struct.unpack_from("<HH", p, 60)
    counts = struct.unpack_from("<8I", p, 64)
    return Info(
        protocol=proto,
        real_bytes=real,
        policy_in_flight=bool(pol),
        armed=bool(armed_),
        fs=fs,
        k_limit=k_limit,
        u_limit=u_limit,
        model_tol=tol,
        model_id=_hex(p[36:44]),
        gains_id=_hex(p[44:52]),
        wire_id=_hex(p[52:60]),
        blob_size=blob,
        chunk_max=cmax,
        frames_ok=counts[0],
        frame_errors=counts[1],
        overflows=counts[2],
        state_dropped=counts[3],
        applied=counts[4],
        rejected=counts[5],
        sensor_faults=counts[6],
        missed=counts[7],
    )


_MATRICES = ("Ad", "Bd", "Cd")
_LIMITS = ("u_max entries must be positive", "u_max", "|K|", "|L|")


def reject_reason(r: Result, *, u_limit: float = gs_mod.U_LIMIT, k_limit: float = 1000.0) -> str:
    """One sentence for a rejected RESULT, naming what the flight controller found."""
    v, code = r.value, r.code
    fc = "the flight controller"
    if code == "integrity":
        return f"{fc} computed {r.wire_id} over the bytes it received, not the id announced: the set arrived damaged"
    if code == "schema":
        what = {
            0: f"gain-set bytes of version {v:g}",
            1: "an observer code or flag it does not know",
            2: "a COMMIT for an upload it does not have",
            3: f"a COMMIT after {v:g} of {BLOB_SIZE} bytes",
        }
        return f"{fc} got {what.get(r.detail, 'a malformed upload')}"
    if code == "shape":
        return f"{fc} expects {BLOB_SIZE} gain-set bytes of a 9-state, 3-input, 6-output set"
    if code == "non_finite":
        return f"{fc} found a non-finite number in the set"
    if code == "rate":
        return f"fs = {v:g} Hz, but {fc}'s loop runs at another rate"
    if code == "limit":
        if r.detail == 0:
            return f"{fc}: {_LIMITS[0]} (got {v:g})"
        if r.detail == 1:
            return (
                f"u_max reaches {v:.4g}, beyond {fc}'s physical limit {u_limit:g} (fraction of full throttle)"
            )
        return f"{_LIMITS[min(r.detail, 3)]} reaches {v:.4g}, beyond {fc}'s bound {k_limit:g}"
    if code == "model":
        m = _MATRICES[min(r.detail, 2)]
        return (
            f"{m} differs from {fc}'s own model by {v:.3g} (relative Frobenius norm), beyond its "
            "tolerance: the flight controller's model changes only with its firmware"
        )
    if code in ("unstable", "observer_unstable"):
        matrix = "Ad - Bd K" if code == "unstable" else "the estimator error dynamics"
        if r.detail == 1 or not math.isfinite(v) or v < 0:
            return f"{fc} could not compute the eigenvalues of {matrix}: stability not shown"
        return f"spectral radius of {matrix} on {fc}'s own model is {v:.6f} (must be < 1)"
    if code == "armed":
        why = "its policy is disarmed_only" if r.detail == 0 else "the set does not allow_in_flight"
        return f"{fc} is armed and {why}"
    if code == "busy":
        return f"{fc} is busy with the previous set; retry after {r.retry_after_s:g} s"
    return f"{fc} refused the set ({code})"
