"""`eagle-tuner simulate`: one closed-loop run of a preset's design in the nonlinear simulator.

Prints the line naming the scenario (sim.NamedScenario.describe), the per-axis metrics table
(units in the column names; sim/metrics.py defines them, with noise on they are the noise-free
twin's), how each input was limited, and the nonlinear verdict (sim.judge); --json prints one JSON
object with t, q (w,x,y,z rows), omega, n, u, xhat, q_ref, motor_speeds, metrics, verdict,
scenario and nonlinear_verdict; --csv FILE also writes the trajectory. Exit code 0 unless the
nonlinear verdict is "diverged" (1), 2 for bad arguments.

The loop is the vehicle's by default, as in every other tool (sim.named.vehicle_options: u_max,
then the motors; the observer in the loop); --saturation and --full-state change it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import sys
from typing import TYPE_CHECKING

import numpy as np

from ..core.vehicle_loop import VEHICLE_SATURATION
from . import ArgumentError
from ._common import add_preset_args, load_preset

if TYPE_CHECKING:
    from ..sim import Scenario, SimResult, Verdict

_STEP = re.compile(r"^(roll|pitch|yaw):([-+]?[0-9.eE+-]+)@([0-9.eE+-]+)$")
_KICK = re.compile(r"^([^@]+)@([0-9.eE+-]+)$")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate", help="simulate the closed loop (nonlinear plant, sampled controller) and print metrics"
    )
    add_preset_args(p)
    p.add_argument("--duration", type=float, default=5.0, metavar="S", help="simulated time in s (default 5)")
    p.add_argument(
        "--q0", metavar="A,B,C", help="initial attitude as a quaternion vector part q1,q2,q3 (q0 >= 0)"
    )
    p.add_argument(
        "--step",
        action="append",
        default=[],
        metavar="AXIS:DEG@T",
        help="reference step, e.g. roll:10@0.5 (the axis's reference becomes DEG at T s; repeatable)",
    )
    p.add_argument(
        "--kick",
        action="append",
        default=[],
        metavar="TX,TY,TZ@T",
        help="body torque kick in N m at T s, held for --kick-duration (repeatable)",
    )
    p.add_argument(
        "--kick-duration",
        type=float,
        default=0.05,
        metavar="S",
        help="duration of each kick (default 0.05 s)",
    )
    p.add_argument(
        "--full-state", action="store_true", help="feed back the true state instead of the Kalman estimate"
    )
    p.add_argument("--no-noise", action="store_true", help="no measurement noise")
    p.add_argument("--process-noise", action="store_true", help="add process noise on the input")
    p.add_argument(
        "--saturation",
        choices=("both", "u_max", "physical", "none"),
        default=VEHICLE_SATURATION,
        help=(
            f"input limits (default {VEHICLE_SATURATION}, the vehicle's: u_max, then the motor throttles "
            "in [0, 1]; physical: the motors only; u_max: u_max only; none)"
        ),
    )
    p.add_argument("--delay", action="store_true", help="one-sample computation delay")
    p.add_argument(
        "--substeps",
        type=int,
        default=None,
        help="integration steps per sample (default: the simulator's, sim.SUBSTEPS = 1; docs/simulator.md)",
    )
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--csv", metavar="FILE", help="also write the trajectory as CSV")
    out.add_argument("--json", action="store_true", help="print one JSON object (trajectory and metrics)")
    p.set_defaults(func=run)


def _floats(text: str, what: str, n: int) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ArgumentError(
            f"eagle-tuner simulate: error: {what} {text!r}: expected {n} comma-separated numbers"
        )
    return vals


def _scenario(args: argparse.Namespace) -> Scenario:
    # lazy: eagle_tuner.sim (numba) costs ~0.35 s; --help imports every cli module
    from ..sim import Scenario, SimError

    steps = []
    for s in args.step:
        m = _STEP.match(s.strip())
        if not m:
            raise ArgumentError(
                f"eagle-tuner simulate: error: --step {s!r}: expected roll|pitch|yaw:DEG@T, e.g. roll:10@0.5"
            )
        try:
            steps.append((m.group(1), float(m.group(2)), float(m.group(3))))
        except ValueError:
            raise ArgumentError(
                f"eagle-tuner simulate: error: --step {s!r}: DEG and T must be numbers"
            ) from None
    q0 = _floats(args.q0, "--q0", 3) if args.q0 is not None else None
    try:
        sc = Scenario.steps(steps, duration=args.duration, q0=q0)
        for k in args.kick:
            m = _KICK.match(k.strip())
            if not m:
                raise ArgumentError(
                    f"eagle-tuner simulate: error: --kick {k!r}: expected TX,TY,TZ@T (N m, s)"
                )
            sc = sc.with_kick(float(m.group(2)), args.kick_duration, _floats(m.group(1), "--kick", 3))
    except (SimError, ValueError) as e:
        if isinstance(e, ArgumentError):
            raise
        raise ArgumentError(f"eagle-tuner simulate: error: {e}") from None
    return sc


def _fmt(v: float | bool | None) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return f"{v:.4g}"


def metrics_table(result: SimResult, header: str, verdict: Verdict | None = None, scenario: str = "") -> str:
    """The header, the scenario line, the metrics (and with a verdict the saturation) per axis."""
    # lazy: eagle_tuner.sim ~0.35 s (see _scenario)
    from ..sim import AXES, METRIC_FIELDS

    lines = [header] + ([f"scenario {scenario}"] if scenario else [])
    sat_cols = ("limited_pct", "longest_s", "lost_at_s") if verdict is not None else ()
    lines.append("axis   " + "".join(f"{f:>15}" for f in METRIC_FIELDS + sat_cols))
    for j, (name, m) in enumerate(zip(AXES, result.metrics.axes)):
        row = [getattr(m, f) for f in METRIC_FIELDS]
        if verdict is not None:
            s = verdict.saturation[j]
            row += [100.0 * s.share, s.longest_s, s.lost_at_s]
        lines.append(f"{name:<7}" + "".join(f"{_fmt(v):>15}" for v in row))
    lines.append("(- = not defined: no step on that axis, 90 % never reached, or not settled by the end)")
    if verdict is not None:
        lines.append("(limited_pct, longest_s: samples with the input limited; lost_at_s - = tracking kept)")
    if result.verdict == "diverged":
        lines.append(f"DIVERGED at t = {result.diverged_at_s:.3f} s (run stopped there)")
    if verdict is not None:
        lines.append(f"nonlinear verdict: {verdict.kind} - {verdict.detail}")
    return "\n".join(lines)


def _write_csv(path: str, r: SimResult) -> None:
    cols = [
        "t",
        "q0",
        "q1",
        "q2",
        "q3",
        "wx",
        "wy",
        "wz",
        "nx",
        "ny",
        "nz",
        "ux",
        "uy",
        "uz",
        "qref0",
        "qref1",
        "qref2",
        "qref3",
        "motor0",
        "motor1",
        "motor2",
        "motor3",
    ]
    data = np.column_stack([r.t, r.q, r.omega, r.n, r.u, r.q_ref, r.motor_speeds])
    np.savetxt(path, data, delimiter=",", header=",".join(cols), comments="", fmt="%.10g")


def run(args: argparse.Namespace) -> int:
    # lazy: eagle_tuner.sim ~0.35 s (see _scenario)
    from ..core.design import DesignError
    from ..sim import SUBSTEPS, NamedScenario, SimError, judge, simulate, vehicle_options

    preset = load_preset(args)
    sc = _scenario(args)
    try:
        # The named scenarios' options (sim.named.vehicle_options), with what the flags change.
        opts = dataclasses.replace(
            vehicle_options(
                noise=not args.no_noise,
                delay=args.delay,
                substeps=SUBSTEPS if args.substeps is None else args.substeps,
                seed=args.seed,
                saturation=args.saturation,
                observer=not args.full_state,
            ),
            process_noise=args.process_noise,
        )
        d = preset.design()
        r = simulate(preset.params, d, sc, opts)
    except (SimError, DesignError) as e:
        raise ArgumentError(f"eagle-tuner simulate: error: {e}") from None
    verdict = judge(r)
    scenario = NamedScenario("cli", sc, opts).describe(None if args.full_state else d.observer)
    if args.json:
        out = r.to_dict()
        out["preset"] = preset.meta.name
        out["scenario"] = scenario
        out["nonlinear_verdict"] = verdict.as_dict()
        json.dump(out, sys.stdout, allow_nan=False)
        sys.stdout.write("\n")
    else:
        if args.csv:
            try:
                _write_csv(args.csv, r)
            except OSError as e:
                raise ArgumentError(f"eagle-tuner simulate: error: --csv {args.csv}: {e.strerror}") from None
        fb = "full-state" if args.full_state else f"{d.observer} observer"
        head = (
            f"{preset.meta.name}: {r.t[-1]:.3f} s at {d.fs:g} Hz, {fb}, noise {'off' if args.no_noise else 'on'}, "
            f"saturation {args.saturation}, {opts.substeps} integration substep(s) -> {r.verdict}"
        )
        print(metrics_table(r, head, verdict, scenario))
        if args.csv:
            print(f"trajectory: {args.csv} ({r.t.size} rows)")
    return 1 if verdict.kind == "diverged" else 0
