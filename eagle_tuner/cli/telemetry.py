"""`eagle-tuner telemetry`: receive a vehicle's telemetry, print rate/gaps/latency, optionally record
MCAP (--record) and serve it live to Foxglove (--foxglove [HOST:PORT], link/foxglove_live.py).

Every field from the network is checked before use (protocol.messages.parse_telemetry): a bad message
is counted ("bad" in the summary) and skipped, never fatal; one the recorder cannot store is counted
as "skipped". Text from the network is printed ASCII-escaped, so no string can break the terminal.
"""

from __future__ import annotations

import argparse
import time

from . import ArgumentError
from .link_options import add_link_args, open_tuner, unreachable_hint
from .signals import stop_on_signals


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "telemetry", help="stream a vehicle's telemetry (rate, gaps, latency); --record F.mcap"
    )
    p.add_argument("--vehicle", required=True, help="vehicle name")
    p.add_argument(
        "--record", metavar="FILE.mcap", default=None, help="record telemetry and gain changes to MCAP"
    )
    p.add_argument(
        "--foxglove",
        nargs="?",
        const="",
        default=None,
        metavar="HOST:PORT",
        help="serve the telemetry and active gains live over Foxglove's WebSocket protocol "
        "(default 127.0.0.1:8765; port 0 picks a free one; a remote host needs --allow-remote)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after S seconds (default: until Ctrl-C)",
    )
    p.add_argument("--quiet", action="store_true", help="only the summary at the end")
    add_link_args(p, role="tuner")
    p.set_defaults(func=run)


def _safe_text(v: str, limit: int = 64) -> str:
    """Network text for a terminal: ASCII with escapes, at most ``limit`` characters."""
    shown = v.encode("ascii", "backslashreplace").decode("ascii") if isinstance(v, str) else ascii(v)
    return shown if len(shown) <= limit else shown[: limit - 3] + "..."


def run(args: argparse.Namespace) -> int:
    # lazy: link.recorder (mcap, link.tuner, protocol.messages) costs ~55 ms; --help imports every
    # cli module
    from ..link.recorder import Recorder
    from ..protocol.messages import MessageError, check_vehicle_name

    try:
        check_vehicle_name(args.vehicle)
    except MessageError as e:
        raise ArgumentError(f"eagle-tuner telemetry: error: --vehicle: {e}") from None
    if args.duration is not None and not args.duration > 0:
        raise ArgumentError("eagle-tuner telemetry: error: --duration: expected seconds > 0")
    fox_addr = None
    if args.foxglove is not None:
        # lazy: the Foxglove SDK costs ~0.1 s to import (-X importtime, 2026-12-21), only with --foxglove
        from ..link.foxglove_live import FoxgloveError, parse_address

        try:
            fox_addr = parse_address(args.foxglove, allow_remote=args.allow_remote)
        except FoxgloveError as e:
            raise ArgumentError(f"eagle-tuner telemetry: error: --foxglove: {e}") from None
    client, lc = open_tuner(args, error=ArgumentError)
    if client is None:
        return 3
    fox = None
    if fox_addr is not None:
        from ..link.foxglove_live import FoxgloveBridge, FoxgloveError  # lazy: as above

        try:
            fox = FoxgloveBridge(
                *fox_addr, prefix=lc.prefix, allow_remote=args.allow_remote, vehicles=(args.vehicle,)
            )
        except FoxgloveError as e:
            client.close()
            raise ArgumentError(f"eagle-tuner telemetry: error: --foxglove: {e}") from None
        print(
            f"foxglove: serving {lc.prefix}/{args.vehicle}/telemetry and gains/active on {fox.url} "
            "(open it in Foxglove: Open connection, Foxglove WebSocket)",
            flush=True,
        )
    rec = None
    if args.record is not None:
        try:
            rec = Recorder(args.record, prefix=lc.prefix, metadata={"vehicle": args.vehicle})
        except ValueError as e:
            client.close()
            if fox is not None:
                fox.close()
            raise ArgumentError(f"eagle-tuner telemetry: error: --record: {e}") from None
    stop = stop_on_signals()
    pending_gains: list = []
    with client:
        client.on_gains_changed(
            lambda name, gs: pending_gains.append((time.time(), name, gs)) if name == args.vehicle else None
        )
        stream = client.subscribe_telemetry(args.vehicle, capacity=65536)
        t0 = time.monotonic()
        end = None if args.duration is None else t0 + args.duration
        next_print = t0 + 1.0
        try:
            if rec is not None or fox is not None:
                gs = client.active_gains(args.vehicle, timeout=1.0)
                if gs is not None:
                    for sink in (rec, fox):
                        if sink is not None:
                            sink.write_gains(args.vehicle, gs)
            while not stop.wait(0.05 if fox is None else 0.01):
                now = time.monotonic()
                batch = stream.drain()
                if fox is not None:
                    if rec is None:
                        while pending_gains:
                            t, name, gs = pending_gains.pop(0)
                            fox.write_gains(name, gs, t=t)
                    for tm in batch:
                        fox.write_telemetry(tm)
                if rec is not None:
                    while pending_gains:
                        t, name, gs = pending_gains.pop(0)
                        rec.write_gains(name, gs, t=t)
                        if fox is not None:
                            fox.write_gains(name, gs, t=t)
                    for tm in batch:
                        rec.write_telemetry(tm)
                    rec.tick()
                if not args.quiet and now >= next_print:
                    next_print += 1.0
                    s = stream.stats()
                    last = stream.latest()
                    lat = (
                        f"{s.latency_p50 * 1e3:.2f}/{s.latency_p99 * 1e3:.2f} ms"
                        if s.latency_p50 is not None and s.latency_p99 is not None
                        else "-"
                    )
                    armed = "-" if last is None else ("armed" if last.armed else "disarmed")
                    gid = _safe_text(last.gains_id) if last else "-"
                    print(
                        f"{args.vehicle}: {s.rate_hz:6.1f} Hz, received {s.received}, lost {s.lost}, "
                        f"bad {s.bad}, latency p50/p99 {lat}, {armed}, gains {gid}",
                        flush=True,
                    )
                if end is not None and now >= end:
                    break
        finally:
            for tm in stream.drain():
                if rec is not None:
                    rec.write_telemetry(tm)
            if rec is not None:
                rec.close()
            if fox is not None:
                fox.close()
        s = stream.stats()
    lat = (
        f"{s.latency_p50 * 1e3:.3f}/{s.latency_p99 * 1e3:.3f} ms"
        if s.latency_p50 is not None and s.latency_p99 is not None
        else "-"
    )
    print(
        f"summary {args.vehicle}: received {s.received}, lost {s.lost}, restarts {s.restarts}, bad {s.bad}, "
        f"latency p50/p99 {lat}"
        + (
            f", recorded {rec.messages} messages to {args.record}"
            + (f", skipped {rec.skipped} ({_safe_text(rec.last_skip)})" if rec.skipped else "")
            if rec
            else ""
        )
        + (f", served {fox.messages} messages to Foxglove" if fox else "")
        + (f" (skipped {fox.skipped}: {_safe_text(fox.last_skip)})" if fox and fox.skipped else ""),
        flush=True,
    )
    hint = unreachable_hint(args, lc)
    if not s.received and hint:
        print(f"nothing received{hint}", flush=True)
    return 0 if s.received else 3
