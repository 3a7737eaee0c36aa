"""`eagle-tuner fit`: estimate tau, Gamma_n, Gamma_u and the implied inertias from a recorded flight.

The flight is an MCAP recording of the link (full rate) or an original EAGLE firmware log (.dat,
~34 Hz: eagle_tuner.fit.decimated, with a constant disturbance and tau only when identifiable);
eagle_tuner.review.fitting picks the method (docs/fit.md).
"""

from __future__ import annotations

import argparse
import json

from . import usage_error
from ._common import add_preset_args, check_save_target, load_preset


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fit", help="fit the motor time constant, Gamma_n, Gamma_u (and inertias) to a recorded flight"
    )
    p.add_argument(
        "recording",
        metavar="FLIGHT",
        help="telemetry recorded by `eagle-tuner telemetry --record` (.mcap), or a firmware log (.dat)",
    )
    add_preset_args(p)
    p.add_argument("--vehicle", metavar="NAME", help="the vehicle to fit when the recording has several")
    p.add_argument("--prefix", default="eagle", metavar="P", help="key prefix of the topics (default eagle)")
    p.add_argument(
        "--model",
        choices=("seed", "free"),
        default="seed",
        help="seed: Gamma_u,x = Gamma_u,y = 0 as (2.2f); free: fit them too",
    )
    p.add_argument(
        "--holdout",
        type=float,
        default=0.25,
        metavar="FRAC",
        help="fraction held out for the check (default 0.25)",
    )
    p.add_argument("--plot", metavar="FILE.png", help="write the fit-quality figure (held-out prediction)")
    p.add_argument("--save", metavar="NAME", help="save the preset with the fitted tau and inertias as NAME")
    p.add_argument("--group", metavar="G", help="preset group for --save (default: the preset's)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # lazy: review.fitting (fit, review.flight, core.presets) costs ~0.24 s CPU on a loaded machine
    # (2026-12-21; no scipy since fit.numeric); --help imports every cli module
    from ..core.presets import PresetError, PresetStore
    from ..fit import FitError, plot, proposal, table
    from ..review.fitting import fit_file

    preset = load_preset(args)
    check_save_target(args)
    if args.plot is not None and not args.plot.lower().endswith(".png"):
        raise usage_error(f"--plot {args.plot}: expected a .png file name")
    try:
        result = fit_file(
            args.recording,
            preset.params,
            vehicle=args.vehicle,
            prefix=args.prefix,
            model=args.model,
            holdout=args.holdout,
            fs=preset.control.fs,
        )
    except FitError as e:  # one line naming the file (unless the error is about the file itself)
        where = "" if e.field == "recording" else f"{args.recording}: "
        raise usage_error(f"fit: {where}{e}") from None
    flight = result.flight
    prop = proposal(result, preset)
    out = result.as_dict()
    out["proposal"] = {"changes": prop.changes, "kept": prop.kept}
    if args.plot:
        try:
            plot(result, args.plot)
        except OSError as e:
            raise usage_error(f"--plot {args.plot}: {e.strerror}") from None
        out["plot"] = args.plot
    if args.save:
        group = args.group or preset.meta.group
        updated = prop.preset.with_meta(name=args.save, group=group, author="eagle-tuner fit")
        try:
            out["saved"] = str(PresetStore().save(updated))
        except PresetError as e:
            raise usage_error(f"--save: {e}") from None
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    print(
        f"{flight.source}: vehicle {flight.vehicle}, {flight.duration:.1f} s"
        + (" (decimated records, fit.decimated)" if result.decimated else "")
        + f"; preset {preset.meta.group}/{preset.meta.name}"
    )
    print(table(result))
    if prop.changes:
        print(
            "proposed preset update: "
            + ", ".join(f"{k} {v['old']:.4g} -> {v['new']:.4g}" for k, v in prop.changes.items())
        )
    for k, why in prop.kept.items():
        print(f"kept {k}: {why}")
    if args.plot:
        print(f"figure: {args.plot}")
    if args.save:
        print(f"saved {out['saved']}")
    return 0
