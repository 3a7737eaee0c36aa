"""MCAP recording of telemetry and gain changes, readable by Foxglove Studio and PlotJuggler.

Channels use the Zenoh keys as topics (`protocol.Keys`: ``eagle/sim-1/telemetry``,
``eagle/sim-1/gains/active``),
message encoding ``json`` and a JSON Schema per message type (schema encoding ``jsonschema``),
which is what both viewers need to plot fields by name.

Crash safety: MCAP writes messages into chunks and an index at the end. A chunk is finished and
written (and the file fsync'ed) at least every ``flush_interval`` s (default 0.5 s), so a process
killed mid-flight loses at most that much; the truncated file's finished chunks are still read by
stream readers and ``mcap recover``. `close()` writes the summary (index) for fast seeking.
Not thread-safe: one thread writes (the telemetry CLI's consumer loop).

Bad input is never fatal: a message whose times do not fit MCAP's unsigned 64-bit nanoseconds, or
that the protocol's encoder refuses (a non-finite number, a lone surrogate), or whose vehicle is not
a key chunk, is counted in ``skipped``
(with the first reason in ``last_skip``) and left out; the file stays valid.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from typing import Any

from mcap.writer import CompressionType, Writer

from ..core.errors import FieldError
from ..protocol.messages import TELEMETRY, Keys, MessageError, Telemetry, encode
from ..protocol.schemas import GAINS_SCHEMA, TELEMETRY_SCHEMA

__all__ = ["Recorder", "RecordError", "TELEMETRY_SCHEMA", "GAINS_SCHEMA"]

_NS_MAX = 2**64 - 1  # MCAP log_time / publish_time: uint64 nanoseconds


class RecordError(FieldError, ValueError):
    """One message that cannot be recorded: the field, the value and what was expected."""

    _show = staticmethod(lambda value: ascii(value)[:60])


def _ns(field: str, seconds: float) -> int:
    """Unix seconds as MCAP nanoseconds, or RecordError (1e12 s or -5 s do not fit a uint64)."""
    try:
        ns = int(seconds * 1e9)
    except (OverflowError, ValueError, TypeError):
        raise RecordError(field, seconds, "a finite time in s") from None
    if not 0 <= ns <= _NS_MAX:
        raise RecordError(field, seconds, f"a time in [0, {_NS_MAX / 1e9:.4g}] s")
    return ns


def _json_bytes(obj: Any) -> bytes:
    """The protocol's encoding of a message (`protocol.messages.encode`, what goes on the wire)."""
    try:
        return encode(obj)
    except (ValueError, TypeError, RecursionError) as e:
        raise RecordError("message", type(obj).__name__, f"strict JSON ({type(e).__name__})") from None


class Recorder:
    """``with Recorder("flight.mcap", prefix="eagle") as rec: rec.write_telemetry(tm)``."""

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        prefix: str = "eagle",
        flush_interval: float = 0.5,
        metadata: Mapping[str, str] | None = None,
    ):
        if not 0.01 <= flush_interval <= 1.0:
            raise ValueError(
                f"flush_interval = {flush_interval!r}: expected (0.01, 1] s (a crash loses at most 1 s)"
            )
        self.path = os.fspath(path)
        try:
            self._file = open(self.path, "wb")
        except OSError as e:
            raise ValueError(
                f"record = {self.path!r}: expected a writable file path ({e.strerror})"
            ) from None
        self.prefix = prefix
        self.flush_interval = flush_interval
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="eagle_tuner")
        if metadata:
            self._writer.add_metadata("eagle_tuner", {str(k): str(v) for k, v in metadata.items()})
        self._schemas = {
            "telemetry": self._writer.register_schema(
                TELEMETRY, "jsonschema", json.dumps(TELEMETRY_SCHEMA).encode()
            ),
            "gains": self._writer.register_schema(
                "eagle.gains/1", "jsonschema", json.dumps(GAINS_SCHEMA).encode()
            ),
        }
        self._channels: dict[str, int] = {}
        self._keys: dict[str, Keys] = {}  # vehicle -> its keys (one name check per vehicle, not per sample)
        self._seq: dict[int, int] = {}
        self._last_flush = time.monotonic()
        self.messages = 0
        self.skipped = 0
        self.last_skip = ""
        self.flushes = 0
        self._closed = False

    def _channel(self, topic: str, kind: str) -> int:
        ch = self._channels.get(topic)
        if ch is None:
            ch = self._writer.register_channel(topic, "json", self._schemas[kind])
            self._channels[topic] = ch
        return ch

    def _keys_of(self, vehicle: str) -> Keys:
        """The protocol's keys of a vehicle (MessageError for a name that is not one key chunk)."""
        keys = self._keys.get(vehicle)
        if keys is None:
            keys = self._keys[vehicle] = Keys(self.prefix, vehicle)
        return keys

    def _add(self, topic: str, kind: str, data: bytes, log_ns: int, pub_ns: int) -> None:
        ch = self._channel(topic, kind)
        seq = self._seq.get(ch, 0)
        self._seq[ch] = seq + 1
        self._writer.add_message(ch, log_time=log_ns, data=data, publish_time=pub_ns, sequence=seq)
        self.messages += 1
        self.tick()

    def _skip(self, e: Exception) -> bool:
        self.skipped += 1
        if not self.last_skip:
            self.last_skip = str(e)[:200]
        self.tick()
        return False

    def write_telemetry(self, tm: Telemetry) -> bool:
        """Record one sample; False (counted in ``skipped``) if it cannot be recorded (module doc)."""
        try:
            log_ns = _ns("recv", tm.recv or time.time())
            pub_ns = _ns("stamp", tm.stamp) if tm.stamp is not None else log_ns
            data = _json_bytes(tm.message())
            topic = self._keys_of(tm.vehicle).telemetry
        except (RecordError, MessageError) as e:
            return self._skip(e)
        self._add(topic, "telemetry", data, log_ns, pub_ns)
        return True

    def write_gains(self, vehicle: str, gainset: Mapping[str, Any], *, t: float | None = None) -> bool:
        """Record an active GainSet; False (counted in ``skipped``) if it cannot be recorded."""
        try:
            ns = _ns("t", time.time() if t is None else t)
            data = _json_bytes(dict(gainset))
            topic = self._keys_of(vehicle).gains_active
        except (RecordError, MessageError) as e:
            return self._skip(e)
        self._add(topic, "gains", data, ns, ns)
        return True

    def tick(self) -> None:
        """Flush if ``flush_interval`` passed since the last flush; call it also when nothing arrives."""
        if not self._closed and time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def flush(self) -> None:
        self._writer.flush()  # finishes the chunk in progress and writes it
        self._file.flush()
        os.fsync(self._file.fileno())
        self._last_flush = time.monotonic()
        self.flushes += 1

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
