"""`eagle-tuner autotune`: search the LQR weights of a preset for a step-response specification.

Every limit must hold in each case (each axis stepped alone, the three together) in the vehicle's
loop, as `eagle-tuner simulate` and the page fly them; a spec that cannot be met stops when the
search stagnates and the table ends with why (docs/autotune.md)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from typing import TYPE_CHECKING

from ..core.params import INERTIA_RANGE_XY
from . import usage_error
from ._common import add_preset_args, check_save_target, load_preset

if TYPE_CHECKING:
    from ..autotune.search import Progress

_METHODS = ("cmaes", "pycma", "nelder-mead", "ga")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "autotune", help="search Q (log space) until rise/overshoot/settling/peak-input limits hold"
    )
    add_preset_args(p)
    p.add_argument(
        "--spec",
        metavar="FILE.toml",
        help="specification file (docs/autotune.md); overrides the options below",
    )
    p.add_argument("--rise", metavar="S", help="rise time 10-90 %% limit, s: one value or roll,pitch,yaw")
    p.add_argument("--overshoot", metavar="PCT", help="overshoot limit, %% (one value or three)")
    p.add_argument("--settling", metavar="S", help="settling time (2 %% band) limit, s (one value or three)")
    p.add_argument(
        "--peak-u", metavar="FRAC", help="peak input limit as a fraction of u_max (one value or three)"
    )
    p.add_argument(
        "--step", default="10", metavar="DEG", help="step size, deg (one value or three; default 10)"
    )
    p.add_argument(
        "--cases",
        metavar="C,C,...",
        help=(
            "the steps every limit must hold in: roll, pitch, yaw (that axis stepped alone) and together "
            "(the three at once, the Tune page's); default all four"
        ),
    )
    p.add_argument(
        "--robust",
        type=int,
        metavar="N",
        help="worst case over N plants with I_xx, I_yy in {:g}-{:g} kg m^2".format(*INERTIA_RANGE_XY),
    )
    p.add_argument(
        "--method",
        choices=_METHODS,
        default=None,
        help="optimiser (default: cmaes, see benchmarks/bench_autotune.py)",
    )
    p.add_argument("--untied", action="store_true", help="search roll and pitch weights separately")
    p.add_argument("--delay", action="store_true", help="simulate a one-sample computation delay (see `fit`)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="random seed (default 0)")
    p.add_argument("--max-time", type=float, default=10.0, metavar="S", help="time budget, s (default 10)")
    p.add_argument("--save", metavar="NAME", help="save the result as preset NAME")
    p.add_argument("--group", metavar="G", help="preset group for --save (default: the starting preset's)")
    p.add_argument(
        "--json", action="store_true", help="print one JSON object instead of progress and a table"
    )
    p.set_defaults(func=run)


def _triple(flag: str, text: str | None) -> list[float] | None:
    """ "0.2" -> [0.2, 0.2, 0.2]; "0.2,0.2,0.5" -> per axis (roll, pitch, yaw)."""
    if text is None:
        return None
    try:
        vals = [float(v) for v in str(text).split(",")]
    except ValueError:
        raise usage_error(
            f"{flag} {text}: expected a number or three comma-separated numbers (roll,pitch,yaw)"
        ) from None
    if len(vals) not in (1, 3):
        raise usage_error(f"{flag} {text}: expected 1 or 3 comma-separated numbers, got {len(vals)}")
    return vals * 3 if len(vals) == 1 else vals


def run(args: argparse.Namespace) -> int:
    # lazy: eagle_tuner.autotune (sim, numba, scipy) costs ~0.48 s; --help imports every cli module
    from ..autotune import AutotuneError, AxisSpec, Robustness, Spec, autotune, load_spec
    from ..autotune.search import DEFAULT_METHOD
    from ..core.presets import PresetError, PresetStore
    from ..sim import warm_up

    preset = load_preset(args)
    if args.max_time is not None and not args.max_time > 0:
        raise usage_error(f"--max-time {args.max_time}: expected a positive number of seconds")
    if args.seed < 0:
        raise usage_error(f"--seed {args.seed}: expected an integer >= 0")
    check_save_target(args)
    robust = None
    try:
        if args.spec:
            spec, robust = load_spec(args.spec)
        else:
            limits = {
                k: _triple(f"--{k.replace('_', '-')}", getattr(args, k))
                for k in ("rise", "overshoot", "settling", "peak_u")
            }
            if all(v is None for v in limits.values()):
                raise usage_error(
                    "give --spec FILE.toml or at least one of --rise, --overshoot, --settling, --peak-u"
                )
            steps = _triple("--step", args.step) or [10.0] * 3  # --step defaults to "10"
            roll, pitch, yaw = (
                AxisSpec(
                    axis=name,
                    step_deg=steps[j],
                    **{k: None if v is None else v[j] for k, v in limits.items()},
                )
                for j, name in enumerate(("roll", "pitch", "yaw"))
            )
            spec = Spec(roll, pitch, yaw)
        if args.cases is not None:
            spec = dataclasses.replace(spec, cases=tuple(c.strip() for c in args.cases.split(",")))
        if args.robust is not None:
            robust = Robustness(samples=args.robust, **({"ranges": robust.ranges} if robust else {}))
    except AutotuneError as e:
        raise usage_error(f"spec: {e}") from None

    def show(pr: Progress) -> None:
        if args.json:
            return
        frac = min(1.0, pr.elapsed_s / pr.max_time_s) if pr.max_time_s else 0.0
        bar = "#" * int(20 * frac)
        print(
            f"\r[{bar:20}] {pr.elapsed_s:5.1f} s  iteration {pr.iteration:4d}  sims {pr.sims:7d}  "
            f"best cost {pr.best_cost:.4g}   ",
            end="",
            file=sys.stderr,
            flush=True,
        )

    warm_up()
    try:
        result = autotune(
            preset,
            spec,
            robust=robust,
            method=args.method or DEFAULT_METHOD,
            seed=args.seed,
            max_time=args.max_time,
            tie_roll_pitch=not args.untied,
            progress=show,
            delay=args.delay,
        )
    except (AutotuneError, ValueError) as e:  # ValueError: e.g. the preset does not design (DesignError)
        raise usage_error(str(e)) from None
    if not args.json:
        print(file=sys.stderr)
    out = result.as_dict()
    if args.save:
        tuned = result.to_preset(args.save, group=args.group)
        try:
            path = PresetStore().save(tuned)
        except PresetError as e:
            raise usage_error(f"--save: {e}") from None
        out["saved"] = str(path)
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        print(
            f"preset {preset.meta.group}/{preset.meta.name}, steps of "
            + ", ".join(f"{a.step_deg:g} deg" for a in spec.axes)
            + " (roll, pitch, yaw)"
        )
        print(result.table())
        if args.save:
            print(f"saved {out['saved']}")
    return 0 if result.met else 1
