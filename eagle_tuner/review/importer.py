"""The original firmware's binary log to the project's MCAP (``eagle-tuner import``, docs/review.md).

Two channels per vehicle, message encoding ``json``, a JSON Schema each (Foxglove and PlotJuggler
plot fields by name):

- ``<prefix>/<vehicle>/telemetry``: one ``eagle.telemetry/1`` message (docs/protocol.md) per record
  whose measured quaternion is a rotation (review.flight's rules): t = frametime (s), q, w (rad/s),
  u, n_hat, q_ref, armed (the attitude loop running), thrust, seq = round((t - t_first) 238) the
  238 Hz sample index, gains_id ``firmware-<configuration word>``.
- ``<prefix>/<vehicle>/eagle_log`` (`Keys.eagle_log`): every record, valid or not, whole: its index ``record`` and all
  52 words by the names of the format table (RECORD_FIELDS; uint32 words as integers, float32 words
  as the exact float, a non-finite float as the string "NaN", "Infinity" or "-Infinity").

Log and publish times are frametime in ns (the flight controller's clock since boot). The records
are decoded with one numpy structured dtype; review/eagle_log.py owns the record's layout and its
JSON form (the encoder turns the records into text column-wise), protocol.messages the telemetry's
(`telemetry_texts`, from the table of telemetry fields); most of the remaining time is the
mcap writer's own per-message work (benchmarks/bench_review.py).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

from ..protocol.messages import TELEMETRY, TELEMETRY_FIELDS, VEHICLE_RE, Keys, telemetry_texts
from ..protocol.schemas import TELEMETRY_SCHEMA
from . import eagle_log
from .eagle_log import EAGLE_LOG_SCHEMA, RECORD_DTYPE, RECORD_SIZE
from .flight import (
    FlightError,
    FlightLog,
    Source,
    check_time,
    log_from_records,
    read_records,
)

__all__ = ["ImportReport", "import_dat", "EAGLE_LOG_SCHEMA", "default_vehicle"]


@dataclass(frozen=True, eq=False)
class ImportReport:
    """What an import read and wrote (counts, the flights, the span in s of the vehicle clock)."""

    source: str
    output: str
    vehicle: str
    records: int
    telemetry: int  #: telemetry messages written (records with a unit quaternion)
    skipped: dict  #: reason -> records not made telemetry (still on eagle_log)
    log: FlightLog  #: the samples as review.load_dat gives them
    first_s: float  #: frametime of the first record, s
    last_s: float  #: frametime of the last record, s

    def as_dict(self) -> dict:
        s = self.log.summary()
        return {
            "source": self.source,
            "output": self.output,
            "vehicle": self.vehicle,
            "records": self.records,
            "telemetry_messages": self.telemetry,
            "eagle_log_messages": self.records,
            "skipped": dict(self.skipped),
            "start_s": self.first_s,
            "end_s": self.last_s,
            "span_s": self.last_s - self.first_s,
            "telemetry_start_s": s["start_s"],
            "telemetry_end_s": s["end_s"],
            "flights": s["flights"],
        }


def default_vehicle(path: str) -> str:
    """The file's stem as a vehicle name: characters outside [A-Za-z0-9_-] become '-'."""
    stem = os.path.splitext(os.path.basename(path))[0] or "eagle"
    return re.sub(r"[^A-Za-z0-9_-]", "-", stem)[:64]


def import_dat(
    src: Source,
    output: str | os.PathLike,
    *,
    vehicle: str | None = None,
    prefix: str = "eagle",
) -> ImportReport:
    """Convert a firmware log to MCAP at `output` (module doc); FlightError before anything is written
    when the log is refused (size not a multiple of 208 bytes, frametime not finite or backwards)."""
    name = "" if isinstance(src, (bytes, bytearray, memoryview)) else os.fspath(src)
    rec = read_records(src)
    if rec.size == 0:
        raise FlightError("log", name or "<0 bytes>", "at least one record")
    check_time(rec["frametime"])
    vehicle = default_vehicle(name or "eagle") if vehicle is None else vehicle
    if not VEHICLE_RE.match(vehicle):
        raise FlightError("vehicle", vehicle, "1 to 64 characters of [A-Za-z0-9_-] (one key chunk)")
    log = log_from_records(rec, vehicle=vehicle, source=name or f"<{rec.size * RECORD_SIZE} bytes>")

    t_ns = np.round(rec["frametime"].astype(np.float64) * 1e9).astype(np.int64)
    t_ns = np.maximum(t_ns, 0).tolist()

    assert log.record is not None
    gid = {c: f"firmware-{c}" for c in np.unique(rec["configuration"]).tolist()}
    cfg = [gid[c] for c in rec["configuration"][log.record].tolist()]
    # telemetry, from the FlightLog's float64 columns (the same numbers review.load_dat gives): every
    # field of the protocol's table the log has a column of, by its name
    columns: dict[str, Any] = {"vehicle": [vehicle] * len(log), "gains_id": cfg}
    for row in TELEMETRY_FIELDS:
        col = getattr(log, row.name, None)
        if row.name not in columns and isinstance(col, np.ndarray):
            columns[row.name] = col
    texts = telemetry_texts(columns)
    out_path = os.fspath(output)
    try:
        f = open(out_path, "wb")
    except OSError as e:
        raise FlightError("output", out_path, f"a writable file path ({e.strerror})") from None
    with f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile="", library="eagle_tuner import")
        writer.add_metadata(
            "eagle_tuner",
            {
                "source": os.path.basename(name) if name else "bytes",
                "vehicle": vehicle,
                "format": "EAGLE firmware log",
            },
        )
        sch_t = writer.register_schema(TELEMETRY, "jsonschema", json.dumps(TELEMETRY_SCHEMA).encode())
        sch_l = writer.register_schema(eagle_log.SCHEMA, "jsonschema", json.dumps(EAGLE_LOG_SCHEMA).encode())
        keys = Keys(prefix, vehicle)
        ch_t = writer.register_channel(keys.telemetry, "json", sch_t)
        ch_l = writer.register_channel(keys.eagle_log, "json", sch_l)
        tele_ns = [t_ns[k] for k in log.record.tolist()]
        for i, data in enumerate(texts):
            writer.add_message(
                ch_t, log_time=tele_ns[i], data=data.encode(), publish_time=tele_ns[i], sequence=i
            )
        for k, data_b in enumerate(eagle_log.encode(rec)):
            writer.add_message(ch_l, log_time=t_ns[k], data=data_b, publish_time=t_ns[k], sequence=k)
        writer.finish()
    return ImportReport(
        source=name or "<bytes>",
        output=out_path,
        vehicle=vehicle,
        records=int(rec.size),
        telemetry=len(log),
        skipped=dict(log.skipped),
        log=log,
        first_s=float(rec["frametime"][0]),
        last_s=float(rec["frametime"][-1]),
    )


assert RECORD_DTYPE.itemsize == RECORD_SIZE
