"""`eagle-tuner review FLIGHT(.dat|.mcap) [--preset P] [--flight N] [--step] [--json]` and
`eagle-tuner review A B ... --overlay [--align arm|takeoff|EVENT] [--plot F.png]` (docs/review.md).

Prints the flights found, what the fit identifies, the rate predictor judged held out beside
"persistence" and the preset's model, and per flight the tracking bias, the hover trim and, over the
airborne part, the recorded and the what-if tracking metrics (the preset's design flown by the
nonlinear simulator on the flight's references; with --with-disturbance also with the disturbance
torque estimated for the preset's plant). --json: the same as one JSON object, finite numbers only
(None where there is none). --step: per flight the attitude step response estimated from the flight
(review.step) beside the design's. --overlay: several flights (FILE or FILE#N,M) on one time base
with one table (review.compare). --plot: a PNG of the overlay or of the step responses.
Exit codes: 0 reviewed; 1 the recording cannot be read (the reason on one line); 2 a bad argument.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

from . import usage_error
from ._common import add_preset_args, load_preset

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..review import flight


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "review",
        help="review a recorded flight (.dat firmware log or .mcap): tracking, what-if, model prediction",
    )
    p.add_argument(
        "recordings",
        nargs="+",
        metavar="FLIGHT",
        help="a firmware log (.dat) or an MCAP recording (.mcap); with --overlay several, each FILE or "
        "FILE#N[,M...] (its flights N, M; 0-based as listed)",
    )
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
    p.add_argument(
        "--step",
        action="store_true",
        help="estimate each flight's attitude step response (reference -> attitude) from the flight, "
        "with its 95 %% band, beside the step the preset's design predicts",
    )
    p.add_argument(
        "--overlay",
        action="store_true",
        help="several flights side by side: one time base (--align) and one table of gains and metrics",
    )
    p.add_argument(
        "--align",
        default="arm",
        metavar="HOW",
        help="with --overlay: t = 0 at arm (default), takeoff, or the first airborne time the reference "
        "passes an angle from takeoff, e.g. roll>5 or pitch<-3 (deg)",
    )
    p.add_argument(
        "--plot", metavar="FILE.png", help="draw the overlay (--overlay) or the step responses (--step)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (finite numbers only)")
    p.set_defaults(func=run)


def _check_args(args: argparse.Namespace) -> None:
    if not 0.0 < args.horizon <= 2.0:
        raise usage_error(f"--horizon {args.horizon}: expected seconds in (0, 2]")
    if args.flight is not None and args.flight < 0:
        raise usage_error(f"--flight {args.flight}: expected a flight number >= 0 (as listed)")
    if len(args.recordings) > 1 and not args.overlay:
        raise usage_error(
            f"review: {len(args.recordings)} recordings: expected one, or --overlay to compare their flights"
        )
    if args.plot is not None and not (args.overlay or args.step):
        raise usage_error("--plot: expected --overlay or --step (what to draw)")
    if args.plot is not None and not args.plot.lower().endswith(".png"):
        raise usage_error(f"--plot {args.plot}: expected a .png file name")


def _load(
    path: str,
    args: argparse.Namespace,
    FlightError: type[flight.FlightError],
    load: Callable[..., flight.FlightLog],
) -> flight.FlightLog | None:
    """The FlightLog of `path` (exit 1 on a bad file, 2 on a missing argument); None after printing."""
    if not os.path.isfile(path):
        raise usage_error(f"review: {path}: expected an existing .dat or .mcap file")
    try:
        return load(path, vehicle=args.vehicle, prefix=args.prefix)
    except FlightError as e:
        if e.field == "vehicle":  # several vehicles: an argument is missing, not a bad file
            raise usage_error(f"--vehicle: {e}") from None
        print(f"eagle-tuner: error: review {path}: {e}", file=sys.stderr)
        return None


def _save(fig: Figure, path: str) -> bool:
    try:
        fig.savefig(path, format="png")
    except OSError as e:
        print(f"eagle-tuner: error: --plot {path}: cannot write ({e.strerror or e})", file=sys.stderr)
        return False
    return True


def run(args: argparse.Namespace) -> int:
    # lazy: review.report loads the simulator (numba), ~0.8 s CPU on a loaded machine (2026-12-21);
    # --help imports every cli module
    from ..core.design import DesignError
    from ..review.flight import FlightError, load

    _check_args(args)
    if args.overlay:
        return _run_overlay(args)
    from ..review.report import format_review, review_log  # lazy: as above

    path = args.recordings[0]
    preset = load_preset(args)
    log = _load(path, args, FlightError, load)
    if log is None:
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
            step=args.step,
        )
    except DesignError as e:
        raise usage_error(f"design failed: {e}") from None
    except FlightError as e:
        print(f"eagle-tuner: error: review {path}: {e}", file=sys.stderr)
        return 1
    if args.plot is not None:
        from ..review.step import figure, from_dict  # lazy: as above

        steps = [
            (f"#{fr['flight']['index']}", from_dict(fr["step"])) for fr in d["flights"] if fr.get("step")
        ]
        if not steps or not _save(figure(steps), args.plot):
            if not steps:
                print("eagle-tuner: error: --plot: no flight to draw", file=sys.stderr)
            return 1
        d["plot"] = args.plot
    if args.json:
        print(json.dumps(d, indent=1, allow_nan=False))
    else:
        print(format_review(d))
        if args.plot is not None:
            print(f"wrote {args.plot}")
    return 0


def _run_overlay(args: argparse.Namespace) -> int:
    """--overlay: the flights of every FLIGHT spec side by side (review.compare)."""
    # lazy: review.compare loads the review package and the simulator (numba), ~0.8 s CPU on a
    # loaded machine (2026-12-21); --help imports every cli module
    from ..core.design import DesignError
    from ..review import compare
    from ..review.flight import FlightError, load
    from ..review.report import finite
    from ..review.step import flight_step, with_prediction

    if args.flight is not None:
        raise usage_error("--flight: with --overlay name flights as FILE#N (e.g. eagle1.dat#0,2)")
    try:
        compare.parse_align(args.align)
    except FlightError as e:
        raise usage_error(f"--align: {e}") from None
    preset = load_preset(args)
    entries: list = []
    for spec in args.recordings:
        try:
            path, idx = compare.parse_spec(spec)
        except FlightError as e:
            raise usage_error(f"review: {e}") from None
        log = _load(path, args, FlightError, load)
        if log is None:
            return 1
        numbers = list(range(len(log.flights))) if idx is None else idx
        for i in numbers:
            if i >= len(log.flights):
                raise usage_error(
                    f"review {spec}: flight {i}: expected one of 0..{len(log.flights) - 1}"
                    if log.flights
                    else f"review {spec}: the recording has no flight"
                )
            entries.append(compare.Entry(f"{os.path.basename(path)}#{i}", log.flight(i)))
    if not 2 <= len(entries) <= compare.MAX_FLIGHTS:
        raise usage_error(
            f"--overlay: {len(entries)} flight(s) found: expected 2 to {compare.MAX_FLIGHTS} to compare"
        )
    try:
        ov = compare.overlay(entries, args.align)
        rows = compare.table(entries, preset.params, args.align)
    except FlightError as e:
        print(f"eagle-tuner: error: review --overlay: {e}", file=sys.stderr)
        return 1
    steps = None
    step_objs = []
    if args.step:
        try:
            design = preset.design()
        except DesignError as e:
            raise usage_error(f"design failed: {e}") from None
        for entry in entries:
            fs = with_prediction(flight_step(entry.flight), preset.params, design)
            step_objs.append((entry.label, fs))
        steps = {label: {a: s.as_dict() for a, s in fs.axes.items()} for label, fs in step_objs}
    out = {
        "preset": f"{preset.meta.group}/{preset.meta.name}",
        "align": args.align,
        "flights": rows,
        "step": None
        if steps is None
        else {k: {a: _short(v) for a, v in d.items()} for k, d in steps.items()},
        "plot": None,
    }
    if args.plot is not None:
        if not _save(compare.figure(ov), args.plot):
            return 1
        out["plot"] = args.plot
    if args.json:
        print(json.dumps(finite(out), indent=1, allow_nan=False))
        return 0
    lines = compare.format_table(finite(rows), args.align, finite(steps) if steps else None)
    if step_objs:
        from ..review.step import format_step  # lazy: loaded above already (review.step)

        for label, fs in step_objs:
            lines.append(f"{label}:")
            lines += format_step(fs)
    if args.plot is not None:
        lines.append(f"wrote {args.plot}")
    print("\n".join(lines))
    return 0


def _short(axis: dict) -> dict:
    """A step response in --overlay --json: its metrics, band and refusal, not every lag."""
    keep = (
        "refused",
        "metrics",
        "metrics_ci95",
        "band_half_width",
        "reference_move_deg_rms",
        "span_s",
        "dt_s",
    )
    return {k: axis.get(k) for k in keep}
