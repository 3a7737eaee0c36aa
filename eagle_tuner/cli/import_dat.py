"""`eagle-tuner import FLIGHT.dat [-o FLIGHT.mcap] [--vehicle NAME]`: a firmware log to MCAP (docs/review.md).

Exit codes: 0 written; 1 the log is refused (size not a multiple of 208 bytes, frametime not finite
or running backwards: the record is named) and nothing is written; 2 a bad argument.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Iterable

import numpy as np

from ..protocol import Keys
from . import usage_error


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "import",
        help="convert an original EAGLE firmware log (.dat, 208-byte records) to the project's MCAP",
    )
    p.add_argument("log", metavar="FLIGHT.dat", help="the firmware's binary log")
    p.add_argument(
        "-o", "--output", metavar="FLIGHT.mcap", help="output file (default: beside the log, .mcap)"
    )
    p.add_argument(
        "--vehicle", metavar="NAME", help="vehicle name in the topics (default: the log's file stem)"
    )
    p.add_argument("--prefix", default="eagle", metavar="P", help="key prefix of the topics (default eagle)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the text summary")
    p.set_defaults(func=run)


def _ranges(idx: Iterable[int]) -> str:
    """'0..796' or '3, 7..9' for sorted record indices (at most a few ranges shown)."""
    out: list[str] = []
    start: int | None = None
    prev: int | None = None
    for k in idx:
        if start is None or prev is None:  # both set together: the first index
            start = prev = k
        elif k == prev + 1:
            prev = k
        else:
            out.append(f"{start}..{prev}" if prev != start else f"{start}")
            start = prev = k
    if start is not None:
        out.append(f"{start}..{prev}" if prev != start else f"{start}")
    return ", ".join(out[:4]) + (f" and {len(out) - 4} more" if len(out) > 4 else "")


def run(args: argparse.Namespace) -> int:
    # lazy: review.importer and review.flight (mcap, protocol) cost ~0.13 s CPU on a loaded machine
    # (2026-12-21); --help imports every cli module
    from ..review.flight import FlightError, read_records, record_validity
    from ..review.importer import default_vehicle, import_dat

    if not os.path.isfile(args.log):
        raise usage_error(f"import: {args.log}: expected an existing .dat file")
    out = args.output or os.path.splitext(args.log)[0] + ".mcap"
    if not out.lower().endswith(".mcap"):
        raise usage_error(f"--output {out}: expected a .mcap file name")
    if os.path.abspath(out) == os.path.abspath(args.log):
        raise usage_error(f"--output {out}: the same file as the log")
    vehicle = args.vehicle if args.vehicle is not None else default_vehicle(args.log)
    tmp = f"{out}.part{os.getpid()}"
    try:
        report = import_dat(args.log, tmp, vehicle=vehicle, prefix=args.prefix)
        os.replace(tmp, out)
    except FlightError as e:
        _remove(tmp)
        if e.field in ("vehicle", "output"):
            raise usage_error(f"--{e.field}: {e}") from None
        print(f"eagle-tuner: error: import {args.log} refused: {e}", file=sys.stderr)
        return 1
    except OSError as e:
        _remove(tmp)
        raise usage_error(f"--output {out}: {e.strerror}") from None
    d = report.as_dict()
    d["output"] = out
    if args.json:
        print(json.dumps(d, indent=1))
        return 0
    log = report.log
    keys = Keys(args.prefix, vehicle)  # the topics the recording holds (protocol.Keys)
    print(
        f"{args.log}: {report.records} records of 208 bytes, span {d['span_s']:.1f} s "
        f"(frametime {d['start_s']:.2f} .. {d['end_s']:.2f} s)"
    )
    print(
        f"  {report.telemetry} telemetry messages on {keys.telemetry}"
        + (f" ({d['telemetry_start_s']:.2f} .. {d['telemetry_end_s']:.2f} s)" if len(log) else "")
    )
    if report.skipped:
        valid, _ = record_validity(read_records(args.log))
        bad = np.flatnonzero(~valid).tolist()
        reasons = "; ".join(f"{n} {why}" for why, n in report.skipped.items())
        print(f"  {sum(report.skipped.values())} records skipped (records {_ranges(bad)}): {reasons}")
    else:
        print("  0 records skipped")
    print(f"  {report.records} records whole on {keys.eagle_log} (all 52 fields)")
    fl = log.flights
    print(f"  {len(fl)} flight{'s' if len(fl) != 1 else ''} (armed, reaching flight throttle):")
    for f in fl:
        print(
            f"    #{f.index}: {f.start_s:.2f} .. {f.end_s:.2f} s ({f.duration_s:.1f} s, {f.samples} samples)"
        )
    print(f"wrote {out} ({os.path.getsize(out) / 1e6:.1f} MB)")
    return 0


def _remove(path: str) -> None:
    try:
        os.remove(path)
    except FileNotFoundError:
        pass
