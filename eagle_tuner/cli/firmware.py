"""`eagle-tuner firmware DIR`: the C flight-controller core with the current design's
``eagle_config.h`` (its own model, limits and power-up gains) and a Makefile (docs/firmware.md)."""

from __future__ import annotations

import argparse
import os
import sys

from . import ArgumentError
from ._common import add_preset_args, load_design


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("firmware", help="write the C flight-controller core with this design's header")
    p.add_argument("directory", metavar="DIR", help="where to write the sources (created if missing)")
    p.add_argument(
        "--policy",
        choices=("disarmed_only", "in_flight"),
        default="disarmed_only",
        help="when the controller takes a pushed set (default disarmed_only)",
    )
    p.add_argument("--k-limit", type=float, default=1000.0, help="largest |entry| of K or L it accepts")
    p.add_argument("--author", default=os.environ.get("USER", ""), help="GainSet author (default: $USER)")
    p.add_argument(
        "--build",
        action="store_true",
        help="also compile the host program DIR/eagle-fc-host with cc (-std=c99 -Wall -Wextra -Werror)",
    )
    add_preset_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # lazy: core.gainset with core.design (scipy), ~0.2 s; --help imports every cli module
    from ..core import gainset
    from ..firmware import BuildError, FirmwareConfig, FirmwareError, compile, write
    from ..firmware.wire import model_id

    preset, d = load_design(args)
    gs = gainset.build(d, preset=preset.meta.name, author=args.author)
    try:
        cfg = FirmwareConfig.from_params(preset.params, gs, k_limit=args.k_limit, policy=args.policy)
    except FirmwareError as e:
        raise ArgumentError(f"eagle-tuner firmware: error: {e}") from None
    try:
        files = write(args.directory, cfg)
    except OSError as e:
        raise ArgumentError(f"eagle-tuner firmware: error: {args.directory}: {e.strerror}") from None
    print(
        f"wrote {len(files)} files to {args.directory}: flight controller for GainSet {gs['id']} "
        f"({d.observer} observer) on its own model {model_id(cfg.model)} at {d.fs:g} Hz",
        file=sys.stderr,
    )
    if args.build:
        try:
            out = compile(args.directory, os.path.join(args.directory, "eagle-fc-host"))
        except BuildError as e:
            raise ArgumentError(f"eagle-tuner firmware: error: {e}") from None
        print(f"built {out}", file=sys.stderr)
    print(f"next: make -C {args.directory} host   (or: make -C {args.directory} m4)", file=sys.stderr)
    return 0
