"""`eagle-tuner review FLIGHT(.dat|.mcap) [--preset P] [--flight N] [--json]` (docs/review.md).

Prints the flights found, what the fit identifies, the rate predictor judged held out beside
"persistence" and the preset's model, and per flight the tracking bias, the hover trim and, over the
airborne part, the recorded and the what-if tracking metrics (the preset's design flown by the
nonlinear simulator on the flight's references; with --with-disturbance also with the disturbance
torque estimated for the preset's plant). --json: the same as one JSON object, finite numbers only
(None where there is none).
Exit codes: 0 reviewed; 1 the recording cannot be read (the reason on one line); 2 a bad argument.
"""

from __future__ import annotations

import json
import os
import sys

from . import usage_error
from ._common import add_preset_args, load_preset


def register(sub) -> None:
    p = sub.add_parser(
        "review",
        help="review a recorded flight (.dat firmware log or .mcap): tracking, what-if, model prediction",
    )
    p.add_argument("recording", metavar="FLIGHT", help="a firmware log (.dat) or an MCAP recording (.mcap)")
    add_preset_args(p)
    p.add_argument("--flight", type=int, metavar="N", help="review only flight N (0-based, as listed)")
    p.add_argument("--vehicle", metavar="NAME", help="the vehicle, when an MCAP recording has several")
    p.add_argument("--prefix", default="eagle", metavar="P", help="key prefix of the topics (default eagle)")
    p.add_argument(
        "--horizon",
        type=float,
        default=0.25,
        metavar="S",
        help="prediction horizon in s (default 0.25; at least one record)",
    )
    p.add_argument(
        "--with-disturbance",
        action="store_true",
        help="estimate the constant disturbance torque (the airframe's imbalance) with the preset's plant, "
        "from the recorded tracking bias, and fly the what-if with it too",
    )
    p.add_argument(
        "--no-fit",
        action="store_true",
        help="skip the fitted model and the rate predictor (the what-if only)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (finite numbers only)")
    p.set_defaults(func=run)


def run(args) -> int:
    # lazy: review.report loads the simulator (numba), ~0.8 s CPU on a loaded machine (2026-12-21);
    # --help imports every cli module
    from ..core.design import DesignError
    from ..review.flight import FlightError, load
    from ..review.report import format_review, review_log

    if not os.path.isfile(args.recording):
        raise usage_error(f"review: {args.recording}: expected an existing .dat or .mcap file")
    if not 0.0 < args.horizon <= 2.0:
        raise usage_error(f"--horizon {args.horizon}: expected seconds in (0, 2]")
    if args.flight is not None and args.flight < 0:
        raise usage_error(f"--flight {args.flight}: expected a flight number >= 0 (as listed)")
    preset = load_preset(args)
    try:
        log = load(args.recording, vehicle=args.vehicle, prefix=args.prefix)
    except FlightError as e:
        if e.field == "vehicle":  # several vehicles: an argument is missing, not a bad file
            raise usage_error(f"--vehicle: {e}") from None
        print(f"eagle-tuner: error: review {args.recording}: {e}", file=sys.stderr)
        return 1
    if args.flight is not None and args.flight >= len(log.flights):
        raise usage_error(
            f"--flight {args.flight}: expected one of 0..{len(log.flights) - 1}"
            if log.flights
            else f"--flight {args.flight}: the recording has no flight"
        )
    try:
        d = review_log(
            log,
            preset,
            flight=args.flight,
            horizon_s=args.horizon,
            fit=not args.no_fit,
            disturbance=args.with_disturbance,
        )
    except DesignError as e:
        raise usage_error(f"design failed: {e}") from None
    except FlightError as e:
        print(f"eagle-tuner: error: review {args.recording}: {e}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(d, indent=1, allow_nan=False))
    else:
        print(format_review(d))
    return 0
