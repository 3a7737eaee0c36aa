"""`eagle-tuner export`: the GainSet JSON of docs/protocol.md, or a C header for flight firmware."""

from __future__ import annotations

import argparse
import os
import sys

from ..core.export import c_header, gainset_json
from . import usage_error
from ._common import add_preset_args, load_design


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write the GainSet (JSON per docs/protocol.md) or a C header")
    add_preset_args(p)
    p.add_argument("--format", choices=("json", "c-header"), default="json")
    p.add_argument("-o", "--output", metavar="FILE", help="write here instead of standard output")
    p.add_argument("--author", default=os.environ.get("USER", ""), help="GainSet author (default: $USER)")
    p.add_argument("--allow-in-flight", action="store_true", help="mark the set as appliable while armed")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # lazy: core.gainset with core.design (scipy), ~0.2 s; --help imports every cli module
    from ..core import gainset

    preset, d = load_design(args)
    gs = gainset.build(d, preset=preset.meta.name, author=args.author, allow_in_flight=args.allow_in_flight)
    text = gainset_json(gs) if args.format == "json" else c_header(gs)
    if args.output:
        try:
            with open(args.output, "w", encoding="utf-8") as f:
                f.write(text)
        except OSError as e:
            raise usage_error(f"-o {args.output}: {e.strerror}") from None
        print(f"wrote {args.format} for GainSet {gs['id']} to {args.output}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0
