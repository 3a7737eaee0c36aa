"""`eagle-tuner vehicle`: a simulated vehicle on the Zenoh link (docs/protocol.md), or with
``--serial PORT [--baud B]`` a flight controller running the C core (docs/firmware.md) on a serial
line, put on Zenoh by the same VehicleNode.

While it runs, lines on stdin control it: ``arm``, ``disarm``, ``ref ROLL PITCH YAW`` (degrees),
``kick TX TY TZ SECONDS``, ``status``, ``quit``. Remote tuners do the same over the ``cmd`` key.
`serve` is the part `eagle-tuner hil` shares.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from ..core import quaternion
from ..core.vehicle_loop import LOOP_HZ
from ..link import registry
from ..link.config import LinkConfig, LinkConfigError, free_loopback_endpoint
from . import ArgumentError
from ._common import add_preset_args, load_preset
from .link_options import add_link_args, audit_log, link_config, uses_registry
from .signals import stop_on_signals

if TYPE_CHECKING:
    from ..core.design import Design
    from ..core.gainset import VehicleModel
    from ..core.presets import Preset
    from ..firmware import wire
    from ..link.serial_airframe import SerialAirframe
    from ..link.vehicle import RateLimits, VehicleNode


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "vehicle", help="run a vehicle on the link: simulated, or a flight controller on --serial PORT"
    )
    p.add_argument(
        "--name", default="sim-1", help="vehicle name, one key chunk of [A-Za-z0-9_-] (default sim-1)"
    )
    p.add_argument(
        "--policy",
        choices=("disarmed_only", "in_flight"),
        default="disarmed_only",
        help="when pushed gains may be applied (default disarmed_only)",
    )
    p.add_argument(
        "--k-limit", type=float, default=1000.0, help="largest |entry| of K or L accepted (default 1000)"
    )
    p.add_argument(
        "--decimation", type=int, default=1, help=f"publish every Nth sample (default 1: {LOOP_HZ:.0f} Hz)"
    )
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed")
    p.add_argument("--no-noise", action="store_true", help="no sensor noise")
    p.add_argument("--arm", action="store_true", help="start armed")
    p.add_argument(
        "--model",
        metavar="PRESET",
        default=None,
        help="the model this vehicle judges pushed sets on (default: the airframe's own, --preset's "
        "parameters); e.g. a preset that differs from the simulated truth",
    )
    p.add_argument(
        "--push-limit",
        metavar="PER_S[,BURST]",
        default=None,
        help="pushes taken per second, and at once (default 2,10); beyond: reject busy with retry_after_s",
    )
    p.add_argument(
        "--cmd-limit",
        metavar="PER_S[,BURST]",
        default=None,
        help="commands taken per second, and at once (default 10,20)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="exit after S seconds (default: run until stopped)",
    )
    fc = p.add_argument_group("a flight controller on a serial line (docs/firmware.md)")
    fc.add_argument(
        "--serial",
        metavar="PORT",
        default=None,
        help="fly the flight controller on PORT (a device such as /dev/ttyUSB0, or a pyserial URL) "
        "instead of the simulated airframe; --preset is the airframe's model and the set it starts with",
    )
    fc.add_argument(
        "--baud",
        type=int,
        default=921600,
        metavar="B",
        help=f"the line's rate in bit/s (default 921600; the {LOOP_HZ:.0f} Hz state stream needs at least 460800)",
    )
    add_preset_args(p)
    add_link_args(p, role="vehicle")
    p.set_defaults(func=run)


def _stdin_commands(node: VehicleNode, stop: threading.Event) -> None:
    for line in sys.stdin:
        words = line.split()
        if not words:
            continue
        try:
            if words[0] == "arm":
                node.arm()
            elif words[0] == "disarm":
                node.disarm()
            elif words[0] == "ref" and len(words) == 4:
                r, p, y = (math.radians(float(w)) for w in words[1:])
                node.set_reference(tuple(quaternion.from_rpy(r, p, y)))
            elif words[0] == "kick" and len(words) == 5:
                node.airframe.kick([float(w) for w in words[1:4]], float(words[4]))
            elif words[0] == "status":
                pass
            elif words[0] in ("quit", "exit"):
                stop.set()
                return
            else:
                print(
                    "commands: arm | disarm | ref ROLL PITCH YAW (deg) | kick TX TY TZ S | status | quit",
                    flush=True,
                )
                continue
            a = node.airframe
            print(
                f"armed={a.armed} q_ref={[round(x, 4) for x in a.q_ref]} gains={node.active_id} "
                f"missed={a.missed}",
                flush=True,
            )
        except (ValueError, NotImplementedError, ConnectionError) as e:
            print(f"error: {e}", flush=True)


def _limit(text: str | None, flag: str, default: tuple[float, int]) -> tuple[float, int]:
    """``PER_S[,BURST]`` as (rate per s, burst); the burst defaults to 5 s of the rate."""
    if text is None:
        return default
    parts = text.split(",")
    try:
        rate = float(parts[0])
        burst = int(parts[1]) if len(parts) == 2 else max(1, min(1_000_000, int(5 * rate)))
        if len(parts) > 2:
            raise ValueError
    except ValueError:
        raise ArgumentError(
            f"eagle-tuner vehicle: error: {flag} {text!r}: expected PER_S[,BURST], e.g. 2,10"
        ) from None
    return rate, burst


def print_results(airframe: SerialAirframe) -> None:
    """Print every answer of the flight controller to an upload (a SerialAirframe's on_result)."""

    def show(r: wire.Result) -> None:
        if r.applied:
            print(
                f"flight controller applied {r.gains_id}: it computed {r.wire_id} over the bytes it "
                f"received (previous {r.previous_id})",
                flush=True,
            )
        else:
            print(f"flight controller rejected {r.gains_id}: {r.code}", flush=True)

    airframe.on_result = show


def serve(
    node: VehicleNode, lc: LinkConfig, args: argparse.Namespace, *, what: str, error: type[Exception]
) -> None:
    """Start ``node`` (printing ``what`` in its up line), register it for this user's commands, take
    stdin commands, run until a signal, ``quit`` or ``--duration``; then close it. ``error``: the
    ArgumentError to raise on a bad link."""
    stop = stop_on_signals()
    chosen = uses_registry(args)  # the port is ours to choose: another one if it was taken meanwhile
    for attempt in range(3):
        try:
            node.start()
            break
        except LinkConfigError as e:  # e.g. the listen port is taken
            node.close()
            if chosen and attempt < 2:
                node.link = lc = lc.with_(listen=(free_loopback_endpoint(),))
                continue
            hint = "; the port is busy: pick another --listen" if "in use" in str(e) else ""
            raise error(f"eagle-tuner {args.command}: error: {e}{hint}") from None
    registrations = []
    for ep in lc.listen:  # where this user's own commands find it (link/registry.py)
        try:
            registrations.append(registry.register("vehicle", ep, name=args.name))
        except LinkConfigError:  # not on this machine (--allow-remote): not for local commands
            pass
        except OSError as e:
            print(
                f"{what}: not registered for this user's commands ({e}); reach it with --connect {ep}",
                flush=True,
            )
    try:
        if args.arm:
            node.arm()
        where = ", ".join(lc.listen) or "(config file)"
        print(
            f"{what} up: prefix {lc.prefix}, listen {where}, connect {', '.join(lc.connect) or '-'}, "
            f"policy {args.policy}, gains {node.active_id}, model {node.model.id} ({node.model.source})",
            flush=True,
        )
        threading.Thread(target=_stdin_commands, args=(node, stop), daemon=True).start()
        end = None if args.duration is None else time.monotonic() + args.duration
        while not stop.wait(0.2):
            if end is not None and time.monotonic() >= end:
                break
    finally:
        for r in registrations:
            r.close()
        node.close()


def _design_on(believed: Preset, preset: Preset) -> Design:
    """--preset's weights and observer designed on the believed model's parameters."""
    return replace(preset, params=believed.params).design()


def run(args: argparse.Namespace) -> int:
    # lazy: link.vehicle (sim, numba; core.design, scipy) costs ~0.53 s; --help imports every cli module
    from ..core import gainset
    from ..core.design import DesignError
    from ..core.presets import PresetError, load
    from ..link.airframe import SimulatedAirframe
    from ..link.vehicle import RateLimits, VehicleNode
    from ..protocol.messages import MessageError, check_vehicle_name

    try:
        check_vehicle_name(args.name)
    except MessageError as e:
        raise ArgumentError(f"eagle-tuner vehicle: error: --name: {e}") from None
    if not 1 <= args.decimation <= 1000:
        raise ArgumentError("eagle-tuner vehicle: error: --decimation: expected an integer in [1, 1000]")
    if args.duration is not None and not args.duration > 0:
        raise ArgumentError("eagle-tuner vehicle: error: --duration: expected seconds > 0")
    d0 = RateLimits()
    push = _limit(args.push_limit, "--push-limit", (d0.push_per_s, d0.push_burst))
    cmd = _limit(args.cmd_limit, "--cmd-limit", (d0.cmd_per_s, d0.cmd_burst))
    try:
        limits = RateLimits(push_per_s=push[0], push_burst=push[1], cmd_per_s=cmd[0], cmd_burst=cmd[1])
    except ValueError as e:
        raise ArgumentError(f"eagle-tuner vehicle: error: --push-limit/--cmd-limit: {e}") from None
    lc = link_config(args, role="vehicle", error=ArgumentError)
    preset = load_preset(args)
    try:
        d = preset.design()
    except DesignError as e:
        raise ArgumentError(f"eagle-tuner vehicle: error: {e}") from None
    model = None
    if args.model is not None:
        try:
            believed = load(args.model)
        except PresetError as e:
            raise ArgumentError(f"eagle-tuner vehicle: error: --model: {e}") from None
        model = gainset.VehicleModel.from_params(
            believed.params, d.fs, source=f"preset {believed.meta.group}/{believed.meta.name}"
        )
        # the vehicle starts on a design of the model it believes in, flown on --preset's plant
        try:
            d = _design_on(believed, preset)
        except DesignError as e:
            raise ArgumentError(f"eagle-tuner vehicle: error: --model: {e}") from None
    initial = gainset.build(d, preset=preset.meta.name, author=f"vehicle {args.name}")
    if args.serial is not None:
        return _run_serial(args, lc, preset, initial, model, limits)
    airframe = SimulatedAirframe(preset.params, fs=d.fs, seed=args.seed, noise=not args.no_noise)
    try:
        node = VehicleNode(
            airframe,
            initial,
            name=args.name,
            link=lc,
            policy=args.policy,
            k_limit=args.k_limit,
            decimation=args.decimation,
            model=model,
            rate_limits=limits,
        )
    except (gainset.Rejected, ValueError) as e:
        raise ArgumentError(
            f"eagle-tuner vehicle: error: the preset's own gains fail this vehicle's rules: {e}"
        ) from None
    node.audit = audit_log(args, role=f"vehicle-{args.name}", error=ArgumentError)  # link/audit.py
    serve(node, lc, args, what=f"vehicle {args.name}", error=ArgumentError)
    c = airframe.clock
    print(
        f"vehicle {args.name} stopped: {c.samples} samples, {c.missed} missed deadlines, "
        f"{node.stats['applied']} pushes applied, {node.stats['rejected']} rejected",
        flush=True,
    )
    return 0


def _run_serial(
    args: argparse.Namespace,
    lc: LinkConfig,
    preset: Preset,
    initial: dict[str, Any],
    model: VehicleModel | None,
    limits: RateLimits,
) -> int:
    """``--serial``: the flight controller on PORT behind the same node (module doc)."""
    # lazy: pyserial and link.serial_airframe (with link.vehicle, ~0.55 s) only for --serial
    from ..core import gainset
    from ..link.airframe import FlightControllerUnreachable
    from ..link.serial_airframe import SerialAirframe
    from ..link.vehicle import VehicleNode

    if not 50 <= args.baud <= 20_000_000:
        raise ArgumentError("eagle-tuner vehicle: error: --baud: expected a rate in [50, 20000000] bit/s")
    if model is None:
        model = gainset.VehicleModel.from_params(
            preset.params, float(initial["fs"]), source=f"preset {preset.meta.group}/{preset.meta.name}"
        )
    try:
        airframe = SerialAirframe(args.serial, baud=args.baud, model=model)
    except FlightControllerUnreachable as e:
        raise ArgumentError(f"eagle-tuner vehicle: error: --serial {args.serial}: {e}") from None
    print_results(airframe)
    info = airframe.info
    try:
        node = VehicleNode(
            airframe,
            initial,
            name=args.name,
            link=lc,
            policy=args.policy,
            k_limit=args.k_limit,
            decimation=args.decimation,
            rate_limits=limits,
        )
    except (gainset.Rejected, ValueError, FlightControllerUnreachable) as e:
        airframe.close()
        raise ArgumentError(
            f"eagle-tuner vehicle: error: the flight controller on {args.serial} refused --preset's gains: {e}"
        ) from None
    node.audit = audit_log(args, role=f"vehicle-{args.name}", error=ArgumentError)
    if info is not None and info.model_id != wire_model_id(model):
        print(
            f"warning: the flight controller's own model ({info.model_id}) is not --preset's "
            f"({wire_model_id(model)}): it will refuse sets designed on --preset (`model`)",
            flush=True,
        )
    try:
        serve(
            node,
            lc,
            args,
            what=f"vehicle {args.name} (flight controller on {args.serial})",
            error=ArgumentError,
        )
    finally:
        airframe.close()
    st = airframe.link_stats()
    print(
        f"vehicle {args.name} stopped: {st['state_frames']} state frames, {st['lost_frames']} lost, "
        f"{st['crc_errors']} CRC errors, {node.stats['applied']} pushes applied, {node.stats['rejected']} rejected",
        flush=True,
    )
    return 0


def wire_model_id(model: VehicleModel) -> str:
    """The id a flight controller reports for ``model`` (firmware.wire.model_id)."""
    # lazy: firmware.wire with numpy and core.gainset, only once a serial controller is up
    from ..firmware.wire import model_id

    return model_id(model)
