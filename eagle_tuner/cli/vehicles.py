"""`eagle-tuner vehicles`: who is alive on the link; with --vehicle, arm/disarm/set its reference, or
update its model (``--set-model PRESET``: the explicit, logged action after a fit; refused armed)."""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import TYPE_CHECKING, Any

from ..core import quaternion
from . import ArgumentError
from .link_options import add_link_args, open_tuner, unreachable_hint

if TYPE_CHECKING:
    from ..link.config import LinkConfig
    from ..link.tuner import TunerClient


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("vehicles", help="list the vehicles alive on the link (or command one with --vehicle)")
    p.add_argument(
        "--wait",
        type=float,
        default=5.0,
        help="at most this many seconds for the link and for every vehicle that announced itself "
        "to answer (default 5; done as soon as they have)",
    )
    p.add_argument("--json", action="store_true", help="one JSON object per vehicle")
    p.add_argument(
        "--vehicle", default=None, help="the vehicle to command (with --arm, --disarm, --ref, --kick)"
    )
    act = p.add_mutually_exclusive_group()
    act.add_argument("--arm", action="store_true")
    act.add_argument("--disarm", action="store_true")
    act.add_argument(
        "--ref", metavar="R,P,Y", default=None, help="attitude reference roll,pitch,yaw in degrees"
    )
    act.add_argument(
        "--kick", metavar="TX,TY,TZ,S", default=None, help="torque kick (N m) for S seconds (simulated only)"
    )
    act.add_argument(
        "--set-model",
        metavar="PRESET",
        default=None,
        help="replace the vehicle's own model by PRESET's parameters (e.g. saved by `fit --save`); "
        "refused while armed, logged by the vehicle",
    )
    add_link_args(p, role="tuner")
    p.set_defaults(func=run)


def _numbers(text: str, n: int, flag: str) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != n:
        raise ArgumentError(
            f"eagle-tuner vehicles: error: {flag} {text!r}: expected {n} comma-separated numbers"
        )
    return vals


def run(args: argparse.Namespace) -> int:
    # lazy: link.tuner (with protocol.messages) costs ~50 ms (a quarter of --help); --help imports
    # every cli module
    from ..link.tuner import CommandRejected, Unreachable
    from ..protocol.messages import MessageError, check_vehicle_name

    acting = (
        args.arm or args.disarm or args.ref is not None or args.kick is not None or args.set_model is not None
    )
    if acting and args.vehicle is None:
        raise ArgumentError(
            "eagle-tuner vehicles: error: --arm/--disarm/--ref/--kick/--set-model need --vehicle NAME"
        )
    if args.vehicle is not None:
        try:
            check_vehicle_name(args.vehicle)
        except MessageError as e:
            raise ArgumentError(f"eagle-tuner vehicles: error: --vehicle: {e}") from None
    if not 0 < args.wait <= 60:
        raise ArgumentError("eagle-tuner vehicles: error: --wait: expected seconds in (0, 60]")
    fields: dict[str, Any] = {}
    if args.ref is not None:
        r, p, y = (math.radians(v) for v in _numbers(args.ref, 3, "--ref"))
        fields = {"q_ref": [float(x) for x in quaternion.from_rpy(r, p, y)]}
    if args.kick is not None:
        k = _numbers(args.kick, 4, "--kick")
        fields = {"torque": k[:3], "duration": k[3]}
    if args.set_model is not None:
        # lazy: core.presets ~0.26 s, paid only with --set-model (and not by --help)
        from ..core.presets import PresetError, load

        try:
            preset = load(args.set_model)
        except PresetError as e:
            raise ArgumentError(f"eagle-tuner vehicles: error: --set-model: {e}") from None
        source = f"preset {preset.meta.group}/{preset.meta.name}"
        fields = {"params": preset.params.as_dict(), "source": source}
    client, lc = open_tuner(args, error=ArgumentError)
    if client is None:
        return 3
    with client:
        if acting:
            cmd = (
                "arm"
                if args.arm
                else "disarm"
                if args.disarm
                else "set_ref"
                if args.ref is not None
                else "kick"
                if args.kick is not None
                else "set_model"
            )
            if not client.wait_for_vehicle(args.vehicle, timeout=args.wait):
                print(f"unreachable: vehicle {args.vehicle!r} is not alive")
                return 3
            try:
                ack = client.command(args.vehicle, cmd, **fields)
            except CommandRejected as e:
                print(f"rejected: {e}")
                return 1
            except Unreachable as e:
                print(f"unreachable: {e}")
                return 3
            if args.json:
                print(json.dumps(ack))
            elif cmd == "set_model":
                print(
                    f"{args.vehicle}: model updated from {fields['source']}: "
                    f"{ack.get('previous_model_id')} -> {ack.get('model_id')} "
                    "(push a set designed on it next; the old design is now refused `model`)"
                )
            else:
                print(f"{args.vehicle}: {cmd} ok, armed={ack['armed']}, q_ref={ack['q_ref']}")
            return 0
        end = time.monotonic() + args.wait
        if args.vehicle is not None:
            client.wait_for_vehicle(args.vehicle, timeout=args.wait)
            names = [args.vehicle] if args.vehicle in client.vehicles() else []
        else:
            names = _announced(client, lc, end)
        # Every vehicle asked at once (one get each, all sent before any answer is awaited), and
        # done as soon as all answered: 300 names cost one wait, not 300 (bounded by --wait).
        infos = client.infos(names, timeout=max(0.5, end - time.monotonic())) if names else {}
        for name in names:
            info = infos.get(name)
            if isinstance(info, Exception) or info is None:
                row = {"vehicle": name, "error": str(info or "no answer")}
            else:
                row = {
                    "vehicle": name,
                    "kind": info.kind,
                    "fs": info.fs,
                    "apply_policy": info.apply_policy,
                    "k_limit": info.k_limit,
                    **(info.extra or {}),
                }
            if args.json:
                print(json.dumps(row))
            else:
                extra = (
                    f"armed={row.get('armed')} gains={row.get('gains_id')} missed={row.get('missed')}"
                    if "error" not in row
                    else row["error"]
                )
                print(
                    f"{name:16s} {row.get('kind', '?'):20s} {row.get('fs', 0):6.1f} Hz "
                    f"{row.get('apply_policy', '?'):13s} {extra}"
                )
        if not names:
            hint = unreachable_hint(args, lc)
            print(
                ("no vehicles alive" if args.vehicle is None else f"vehicle {args.vehicle!r} is not alive")
                + hint
            )
            return 3 if args.vehicle is not None else 0
    return 0


def _announced(client: TunerClient, lc: LinkConfig, end: float) -> list[str]:
    """The vehicles whose liveliness token is present, once the link is up (bounded by ``end``).

    The link: as many peers as endpoints were named (a router or a config file: one); the tokens:
    a liveliness query, which ends when every linked session answered, and the subscriber's own
    (the history it receives as links come up), waited for until none came for `_SETTLE_S`."""
    expected = len(lc.connect) if lc.connect and lc.config_file is None else 1
    client.wait_links(expected, max(0.0, end - time.monotonic()))
    names = set(client.query_vehicles(timeout=max(0.1, min(2.0, end - time.monotonic()))))
    seen, quiet_since = set(client.vehicles()), time.monotonic()
    while time.monotonic() < end and time.monotonic() - quiet_since < _SETTLE_S:
        time.sleep(0.02)
        now = set(client.vehicles())
        if now != seen:
            seen, quiet_since = now, time.monotonic()
    return sorted(names | seen)


_SETTLE_S = 0.15  #: s without a new token before the list counts as complete
