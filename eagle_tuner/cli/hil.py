"""`eagle-tuner hil`: hardware in the loop on this machine, in one command (docs/firmware.md).

Builds the C flight controller's host program (cached), starts it, starts the project's simulator
playing the airframe at 238 Hz in real time on the controller's sensor socket, and puts the
controller on Zenoh through its pseudo-terminal and a SerialAirframe: `eagle-tuner vehicles`
lists it with kind ``hardware-in-the-loop``. Takes the link options of `eagle-tuner vehicle`;
stdin commands as there (``kick`` goes to the simulated airframe).
"""

from __future__ import annotations

import argparse

from ..core.vehicle_loop import LOOP_HZ
from . import ArgumentError
from ._common import add_preset_args, load_preset
from .link_options import add_link_args, audit_log, link_config
from .vehicle import print_results, serve


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "hil",
        help="the C flight controller flying the simulated airframe, on the link (hardware in the loop)",
    )
    p.add_argument("--name", default="hil-1", help="vehicle name (default hil-1)")
    p.add_argument(
        "--policy",
        choices=("disarmed_only", "in_flight"),
        default="disarmed_only",
        help="when pushed gains may be applied (compiled into the flight controller too)",
    )
    p.add_argument(
        "--k-limit", type=float, default=1000.0, help="largest |entry| of K or L accepted (default 1000)"
    )
    p.add_argument(
        "--decimation", type=int, default=1, help=f"publish every Nth sample (default 1: {LOOP_HZ:.0f} Hz)"
    )
    p.add_argument(
        "--real", choices=("float", "double"), default="float", help="the controller's loop precision"
    )
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed of the simulated airframe")
    p.add_argument("--no-noise", action="store_true", help="no sensor noise")
    p.add_argument("--arm", action="store_true", help="start armed")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="exit after S seconds")
    p.add_argument("--cc", default="cc", help="the C compiler (default cc)")
    add_preset_args(p)
    add_link_args(p, role="vehicle")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # lazy: link.hil (link.vehicle, sim with numba, core.design with scipy) costs ~0.6 s; --help
    # imports every cli module
    from ..link.hil import HilError, HilVehicle
    from ..protocol.messages import MessageError, check_vehicle_name

    try:
        check_vehicle_name(args.name)
    except MessageError as e:
        raise ArgumentError(f"eagle-tuner hil: error: --name: {e}") from None
    if not 1 <= args.decimation <= 1000:
        raise ArgumentError("eagle-tuner hil: error: --decimation: expected an integer in [1, 1000]")
    if args.duration is not None and not args.duration > 0:
        raise ArgumentError("eagle-tuner hil: error: --duration: expected seconds > 0")
    lc = link_config(args, role="vehicle", error=ArgumentError)
    preset = load_preset(args)
    try:
        hil = HilVehicle(
            args.name,
            preset=preset,
            link=lc,
            policy=args.policy,
            k_limit=args.k_limit,
            decimation=args.decimation,
            real=args.real,
            seed=args.seed,
            noise=not args.no_noise,
            cc=args.cc,
        )
    except (HilError, ValueError) as e:
        raise ArgumentError(f"eagle-tuner hil: error: {e}") from None
    try:
        node = hil.prepare()
    except (HilError, ValueError, ConnectionError) as e:
        hil.close()
        raise ArgumentError(f"eagle-tuner hil: error: {e}") from None
    assert hil.airframe is not None and hil.proc is not None, "prepare() started them"
    print_results(hil.airframe)
    node.audit = audit_log(args, role=f"vehicle-{args.name}", error=ArgumentError)
    what = (
        f"hil {args.name} (flight controller {hil.program.name}, pid {hil.proc.pid}, {args.real}, "
        f"on {hil.pty}; simulated airframe at {hil.fs:g} Hz)"
    )
    try:
        serve(node, lc, args, what=what, error=ArgumentError)
    finally:
        hil.close()
    st = hil.airframe.link_stats()
    plant = hil.plant
    print(
        f"hil {args.name} stopped: {st['state_frames']} state frames, {st['lost_frames']} lost, "
        f"{st['crc_errors']} CRC errors; simulator {plant.samples if plant else 0} samples, "
        f"{plant.late if plant else 0} late commands; {node.stats['applied']} pushes applied, "
        f"{node.stats['rejected']} rejected",
        flush=True,
    )
    for line in hil.fc_lines[-1:]:
        print(line, flush=True)
    return 0
