"""`eagle-tuner push`: send a GainSet to a vehicle and report the verdict.

Exit codes: 0 applied, 1 rejected (code and reason printed), 3 unreachable, 2 bad arguments
(including neither --preset nor --gains: there is no default set to push).
"""

from __future__ import annotations

import argparse
import json

from . import ArgumentError
from ._common import add_preset_args, load_preset
from .link_options import add_link_args, open_tuner, unreachable_hint


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("push", help="push gains (from a preset or a GainSet file) to a vehicle; exit 0/1/3")
    p.add_argument("--vehicle", required=True, help="vehicle name")
    p.add_argument(
        "--gains",
        metavar="FILE",
        default=None,
        help="a GainSet JSON file (eagle.gains/1) instead of a preset",
    )
    p.add_argument(
        "--allow-in-flight",
        action="store_true",
        help="mark the set as applicable while armed (the vehicle's policy must allow it too)",
    )
    p.add_argument("--author", default="", help="recorded in the GainSet (not part of its id)")
    p.add_argument(
        "--timeout", type=float, default=2.0, help="total seconds to wait for the verdict (default 2)"
    )
    p.add_argument("--retries", type=int, default=2, help="re-sends of the same id on timeout (default 2)")
    p.add_argument(
        "--connect-wait",
        type=float,
        default=3.0,
        help="seconds to wait for the link to come up before pushing (default 3)",
    )
    add_preset_args(p)
    for action in p._actions:  # the shared help names a default; push has none
        if action.dest == "preset":
            action.help = "preset name, group/name or .toml path (this or --gains is required)"
    p.set_defaults(preset=None)  # None = not given, so that --gains and --preset exclude each other
    add_link_args(p, role="tuner")
    p.set_defaults(func=run)


def _gainset(args: argparse.Namespace) -> dict:
    # lazy: core.gainset with core.design (scipy), ~0.2 s; --help imports every cli module
    from ..core import gainset
    from ..core.design import DesignError

    if args.gains is not None:
        if args.preset is not None or args.overrides:
            raise ArgumentError(
                "eagle-tuner push: error: give either --gains FILE or --preset/--set, not both"
            )
        try:
            with open(args.gains, encoding="utf-8") as f:
                gs = json.load(f)
        except OSError as e:
            raise ArgumentError(f"eagle-tuner push: error: --gains {args.gains}: {e.strerror}") from None
        except ValueError as e:
            raise ArgumentError(f"eagle-tuner push: error: --gains {args.gains}: not JSON ({e})") from None
        if not isinstance(gs, dict):
            raise ArgumentError(
                f"eagle-tuner push: error: --gains {args.gains}: expected a JSON object (eagle.gains/1)"
            )
        if args.allow_in_flight and gs.get("allow_in_flight") is not True:
            gs = dict(gs, allow_in_flight=True)
            gs["id"] = gainset.gainset_id(gs)  # the flag is part of the content, so of the id
        if args.author:
            gs["author"] = args.author
        return gs
    if args.preset is None:
        # Never a silent default: pushing eagle-2018 because a flag was forgotten would replace a
        # vehicle's gains with a design nobody chose.
        raise ArgumentError(
            "eagle-tuner push: error: --preset/--gains: neither given; expected --preset NAME "
            "(a preset, optionally with --set) or --gains FILE (a GainSet JSON)"
        )
    preset = load_preset(args)
    try:
        d = preset.design()
    except DesignError as e:
        raise ArgumentError(f"eagle-tuner push: error: {e}") from None
    return gainset.build(d, preset=preset.meta.name, author=args.author, allow_in_flight=args.allow_in_flight)


def run(args: argparse.Namespace) -> int:
    # lazy: protocol.messages adds ~10 ms to --help (5 %); open_tuner's link.tuner loads it anyway
    from ..protocol.messages import MessageError, check_vehicle_name

    try:
        check_vehicle_name(args.vehicle)
    except MessageError as e:
        raise ArgumentError(f"eagle-tuner push: error: --vehicle: {e}") from None
    if not 0 < args.timeout <= 600:
        raise ArgumentError("eagle-tuner push: error: --timeout: expected seconds in (0, 600]")
    if not 0 <= args.retries <= 100:
        raise ArgumentError("eagle-tuner push: error: --retries: expected an integer in [0, 100]")
    gs = _gainset(args)
    client, lc = open_tuner(args, error=ArgumentError)
    if client is None:
        return 3
    with client:
        # A fresh session needs its link (and the vehicle's liveliness) before the first get.
        client.wait_for_vehicle(args.vehicle, timeout=args.connect_wait)
        r = client.push(args.vehicle, gs, timeout=args.timeout, retries=args.retries)
    if r.status == "applied":
        print(
            f"applied {r.id} on {args.vehicle} (previous {r.previous_id or '-'}, "
            f"{r.attempts} attempt(s), " + (f"{r.rtt * 1e3:.2f} ms)" if r.rtt is not None else "-)")
        )
    elif r.status == "rejected":
        print(f"rejected {r.id or '-'} by {args.vehicle}: {r.code}: {r.reason}")
    else:
        print(f"unreachable: {r.reason}{unreachable_hint(args, lc)}")
    return r.exit_code
