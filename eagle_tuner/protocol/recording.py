"""``eagle.telemetry/1`` read back from an MCAP recording: the one reader of the fit and the review.

The link's recorder and ``eagle-tuner import`` write one channel per vehicle on the protocol's key
(`Keys.telemetry`, ``<prefix>/<vehicle>/telemetry``), message encoding ``json``, one
``eagle.telemetry/1`` object per message; an import adds `Keys.eagle_log`. `read_telemetry` gives
one vehicle's samples by one set of rules (so the fit and the review, which read the same
recordings, cannot disagree on their order or on which quaternions count):

- each message is decoded by the protocol's own rules (`telemetry_fields`, as `parse_telemetry`
  applies them on the wire); a bad one is a `RecordingError` naming ``<topic>[<i>].<field>``, with
  i the message's index on its channel;
- a message is a sample when its q is a rotation, | |q| - 1 | < `UNIT_TOL`; the others are counted
  in `TelemetryRecording.skipped` (and listed in ``dropped``), never silently kept;
- samples are in time order, t then seq (a recording keeps arrival order, which the network may
  have shuffled).

A file is untrusted input (a page upload), so it is read with the ``mcap`` package's stream reader,
chunk by chunk, under bounds:

- a chunk declaring more than `MAX_CHUNK_BYTES` decompressed, or a file whose chunks add up to more
  than ``max_bytes`` (default `MAX_DECOMPRESSED_BYTES`), is refused before it is inflated; a chunk
  is inflated through a bounded stream, so one that lies about its size cannot grow past it
  (a 33 KB file that inflates to 1 GiB is refused in milliseconds);
- at most `MAX_MESSAGES` messages of at most `MAX_MESSAGE_BYTES` each;
- corrupt data (a bit-flipped chunk, deep or broken JSON, a seq that is not an integer) is a
  `RecordingError` naming the field; nothing raises anything else;
- a file cut short (a recorder killed with kill -9 writes no index) gives the messages before the
  cut, and `TelemetryRecording.notes` says where it ended.
"""

from __future__ import annotations

import io
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import IO, Any

import numpy as np
import zstandard
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk

from .messages import TELEMETRY_FIELDS, Keys, MessageError, decode, telemetry_fields

__all__ = [
    "RecordingError",
    "TelemetryRecording",
    "read_telemetry",
    "mcap_messages",
    "MCAP_MAGIC",
    "UNIT_TOL",
    "NOT_UNIT_REASON",
    "MAX_DECOMPRESSED_BYTES",
    "MAX_CHUNK_BYTES",
    "MAX_MESSAGES",
    "MAX_MESSAGE_BYTES",
]

MCAP_MAGIC = b"\x89MCAP0\r\n"
#: A measured quaternion is a rotation when | |q| - 1 | < UNIT_TOL (a float32 log's q is ~1e-7 off).
UNIT_TOL = 1e-3
#: Reading bounds (module doc). A telemetry message is ~450 bytes, so 256 MiB is ~10 h at 238 Hz;
#: the message cap (about 70 min at 238 Hz) bounds the arrays and the work of a fit.
MAX_DECOMPRESSED_BYTES = 256 << 20
MAX_CHUNK_BYTES = 32 << 20  # our recorder writes a chunk at least every 0.5 s: ~60 KB
MAX_MESSAGES = 1_000_000
MAX_MESSAGE_BYTES = 64 << 10

#: Fields every sample has whatever a reader asks for: the order (t, seq) and the rotation check (q).
_ALWAYS = ("seq", "t", "q")
#: Column dtypes of the fields that are not float (vectors and the other numbers are float64), from
#: the protocol's table of telemetry fields.
_NP_TYPES: dict[str, Any] = {"integer": np.int64, "boolean": bool, "string": object}
_DTYPES: dict[str, Any] = {r.name: _NP_TYPES[r.type] for r in TELEMETRY_FIELDS if r.type in _NP_TYPES}
#: The reason a message with a q off the unit sphere is skipped (``skipped``'s key; the review's
#: .dat reader says the same of such a record).
NOT_UNIT_REASON = f"q not a unit quaternion (| |q| - 1 | >= {UNIT_TOL:g})"


class RecordingError(MessageError):
    """A recording that cannot be read: the field, the value and what was expected."""


@dataclass(frozen=True, eq=False)
class TelemetryRecording:
    """One vehicle's telemetry samples of a recording, by the module's rules.

    ``columns``: field -> array over the samples in time order (t (N,) s, seq (N,) int64, q (N, 4)
    (w, x, y, z), ... as asked); ``record`` (N,) int64: each sample's message index on ``topic``;
    ``messages``: telemetry messages read; ``dropped``: message indices that are not samples, for
    ``skipped`` (reason -> count); ``dropped_seq`` their seq; ``notes``: where a file cut short
    ended; ``eagle_log``: the raw payloads on `Keys.eagle_log` when asked for; ``gains``: the raw
    payloads on `Keys.gains_active` (the sets the vehicle announced active) when asked for.
    """

    vehicle: str
    topic: str
    columns: Mapping[str, np.ndarray]
    record: np.ndarray
    messages: int
    dropped: np.ndarray
    dropped_seq: np.ndarray
    skipped: Mapping[str, int]
    notes: tuple[str, ...] = ()
    eagle_log: tuple[bytes, ...] = ()
    gains: tuple[bytes, ...] = ()

    def __len__(self) -> int:
        return int(self.record.size)


class _Budget:
    """What a recording may still cost: decompressed bytes (module doc)."""

    def __init__(self, max_bytes: int):
        self.left = max_bytes
        self.max_bytes = max_bytes


def _inflate(chunk: Chunk, budget: _Budget, name: str) -> list:
    """The records of one chunk, decompressed through a bounded stream (module doc)."""
    size = chunk.uncompressed_size
    if size > MAX_CHUNK_BYTES or size > budget.left:
        # Say which of the two limits this chunk passes: one chunk too big, or the file's total
        why = (
            f"a chunk declares {size} bytes"
            if size > MAX_CHUNK_BYTES
            else f"the chunks read so far take {(budget.max_bytes - budget.left) / 2**20:.0f} MiB and the "
            f"next declares {size / 2**20:.0f} MiB more"
        )
        raise RecordingError(
            "recording",
            name,
            f"an MCAP file of at most {budget.max_bytes >> 20} MiB decompressed, chunks of at most "
            f"{MAX_CHUNK_BYTES >> 20} MiB ({why}: refused before inflating it)",
        )
    if chunk.compression == "zstd":
        try:
            with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(chunk.data)) as r:
                data = r.read(size + 1)  # never more than declared (+1 to see a lie)
        except zstandard.ZstdError as e:
            raise RecordingError(
                "recording", name, f"intact zstd chunks (corrupt chunk: {str(e)[:60]})"
            ) from None
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise RecordingError(
            "recording.compression", chunk.compression, "zstd or none (what eagle-tuner writes)"
        )
    if len(data) != size:
        raise RecordingError(
            "recording", name, f"chunks of their declared size ({size} bytes, got {len(data)})"
        )
    budget.left -= size
    plain = Chunk(
        compression="",
        data=data,
        message_end_time=chunk.message_end_time,
        message_start_time=chunk.message_start_time,
        uncompressed_crc=0,
        uncompressed_size=size,
    )
    return breakup_chunk(plain)


def _records(f: IO[bytes], name: str, budget: _Budget, notes: list[str]) -> Iterator[Any]:
    """Every record of the file, chunks opened under the budget; a cut-short file ends with a note."""
    reader = StreamReader(f, emit_chunks=True, record_size_limit=MAX_CHUNK_BYTES + (1 << 16))
    it = iter(reader.records)
    while True:
        try:
            rec = next(it)
        except StopIteration:
            return
        except Exception as e:  # mcap raises EndOfFile, struct.error, ValueError, ... for a cut file
            notes.append(f"{type(e).__name__} at byte {f.tell()}")
            return
        if isinstance(rec, Chunk):
            yield from _inflate(rec, budget, name)
        else:
            yield rec


def mcap_messages(
    f: IO[bytes], name: str, *, max_bytes: int = MAX_DECOMPRESSED_BYTES, notes: list[str] | None = None
) -> Iterator[tuple[Channel, Message]]:
    """(channel, message) of every message of the MCAP stream `f`, read under the module's bounds.

    Chunks are inflated through a bounded stream, never beyond their declared size, and at most
    `max_bytes` in all; a message larger than MAX_MESSAGE_BYTES or more than MAX_MESSAGES messages
    are a RecordingError naming the file (``name``). A file cut short (kill -9 while recording) ends
    with a note appended to `notes` instead of an error.
    """
    budget = _Budget(max_bytes)
    notes = [] if notes is None else notes
    channels: dict[int, Channel] = {}
    count = 0
    for rec in _records(f, name, budget, notes):
        if isinstance(rec, Channel):
            channels[rec.id] = rec
            continue
        if not isinstance(rec, Message):
            continue
        channel = channels.get(rec.channel_id)
        if channel is None:
            continue
        if len(rec.data) > MAX_MESSAGE_BYTES:
            where = f"{channel.topic}[{rec.sequence}]"
            raise RecordingError(where, f"<{len(rec.data)} bytes>", f"at most {MAX_MESSAGE_BYTES} bytes")
        count += 1
        if count > MAX_MESSAGES:
            raise RecordingError("recording", name, f"at most {MAX_MESSAGES} messages")
        yield channel, rec


def _leaf(channel: Channel, prefix: str, keys: dict[str, tuple[str, str] | None]) -> tuple[str, str] | None:
    """(vehicle, 'telemetry', 'eagle_log' or 'gains') of a channel on the protocol's keys, else None."""
    topic = channel.topic
    if topic not in keys:
        vehicle = Keys(prefix, "*").vehicle_of(topic)
        found = None
        if vehicle is not None:
            k = Keys(prefix, vehicle)
            leaves = {k.telemetry: "telemetry", k.eagle_log: "eagle_log", k.gains_active: "gains"}
            found = (vehicle, leaves[topic]) if topic in leaves else None
        keys[topic] = found
    return keys[topic]


def read_telemetry(
    f: IO[bytes],
    name: str,
    *,
    vehicle: str | None = None,
    prefix: str = "eagle",
    fields: tuple[str, ...] = _ALWAYS,
    eagle_log: bool = False,
    gains: bool = False,
    max_bytes: int = MAX_DECOMPRESSED_BYTES,
) -> TelemetryRecording:
    """One vehicle's telemetry samples from the MCAP stream `f` (module doc: rules and bounds).

    Parameters
    ----------
    f : binary stream
        The recording, seekable (a file opened ``"rb"``, an ``io.BytesIO``).
    name : str
        What error messages call the file (its path, ``<N bytes>``).
    vehicle : str, optional
        The vehicle to read; None reads the only one (a RecordingError names them when several).
    prefix : str
        The key prefix the recording was made under.
    fields : tuple of str
        Telemetry fields to read into ``columns`` (``seq``, ``t`` and ``q`` always are); a message
        without one of them is a RecordingError naming it.
    eagle_log : bool
        Also collect the vehicle's raw ``eagle_log`` payloads (an imported firmware log).
    gains : bool
        Also collect the raw ``gains/active`` payloads (the GainSets the vehicle ran), in order, and
        each sample's ``gains_id`` into ``columns["gains_id"]`` ("" where a message lacks a valid
        one: the set is then unknown, the sample is still a sample).
    max_bytes : int
        Decompressed bytes at most.

    Returns
    -------
    TelemetryRecording
        The samples in time order, the skipped messages and the notes of a file cut short.
    """
    try:
        head = f.read(len(MCAP_MAGIC))
        f.seek(0)
    except OSError as e:
        raise RecordingError("recording", name, f"a readable MCAP file ({e.strerror})") from None
    if head != MCAP_MAGIC:
        raise RecordingError("recording", name, "an MCAP file (it does not start with the MCAP magic)")
    want = Keys(prefix, vehicle if vehicle is not None else "*")
    tele: dict[str, list[bytes]] = {}
    logs: list[bytes] = []
    sets: dict[str, list[bytes]] = {}
    notes: list[str] = []
    seen: dict[str, tuple[str, str] | None] = {}
    try:
        for channel, rec in mcap_messages(f, name, max_bytes=max_bytes, notes=notes):
            found = _leaf(channel, prefix, seen)
            if found is None or (vehicle is not None and found[0] != vehicle):
                continue
            if channel.message_encoding != "json":
                raise RecordingError(f"{channel.topic}.message_encoding", channel.message_encoding, "json")
            if found[1] == "telemetry":
                tele.setdefault(found[0], []).append(rec.data)
            elif found[1] == "eagle_log" and eagle_log:
                logs.append(rec.data)
            elif found[1] == "gains" and gains:
                sets.setdefault(found[0], []).append(rec.data)
    except MessageError:
        raise
    except Exception as e:  # anything else a corrupt file provokes: one line, never a traceback
        raise RecordingError("recording", name, f"an MCAP file ({type(e).__name__}: {str(e)[:80]})") from None
    if not tele:
        cut = f" (the file ends before any: {notes[0]})" if notes else ""
        raise RecordingError("recording", name, f"telemetry messages on {want.telemetry}{cut}")
    if len(tele) > 1:
        raise RecordingError("vehicle", None, f"one of {sorted(tele)} (the recording has several; pick one)")
    vname, raw = next(iter(tele.items()))
    topic = Keys(prefix, vname).telemetry
    names = tuple(dict.fromkeys((*_ALWAYS, *fields)))
    rows: dict[str, list] = {k: [] for k in names}
    lenient = gains and "gains_id" not in names  # read where valid, "" elsewhere (module doc)
    if lenient:
        rows["gains_id"] = []
    for i, data in enumerate(raw):
        where = f"{topic}[{i}]"
        try:
            obj = decode(data, field=where, max_bytes=MAX_MESSAGE_BYTES)
            m = telemetry_fields(obj, names)
        except MessageError as e:
            field = where if e.field in (where, "payload") else f"{where}.{e.field}"
            raise RecordingError(field, e.value, e.expected) from None
        for k in names:
            rows[k].append(m[k])
        if lenient:
            try:
                rows["gains_id"].append(telemetry_fields(obj, ("gains_id",))["gains_id"])
            except MessageError:
                rows["gains_id"].append("")
    # The protocol's rules hold for every message: numbers finite, vectors of their length.
    cols = {k: np.array(v, dtype=_DTYPES.get(k, float)) for k, v in rows.items()}
    unit = np.abs(np.linalg.norm(cols["q"], axis=1) - 1.0) < UNIT_TOL
    order = np.lexsort((cols["seq"], cols["t"]))
    order = order[unit[order]]
    dropped = np.flatnonzero(~unit)
    return TelemetryRecording(
        vehicle=vname,
        topic=topic,
        columns={k: _ro(v[order]) for k, v in cols.items()},
        record=_ro(order.astype(np.int64)),
        messages=len(raw),
        dropped=_ro(dropped.astype(np.int64)),
        dropped_seq=_ro(cols["seq"][dropped]),
        skipped={NOT_UNIT_REASON: int(dropped.size)} if dropped.size else {},
        notes=tuple(notes),
        eagle_log=tuple(logs),
        gains=tuple(sets.get(vname, ())),
    )


def _ro(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a
