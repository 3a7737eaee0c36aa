"""`eagle-tuner presets`: list the presets by lab group, show one, or check a preset file."""

from __future__ import annotations

import argparse
import sys

from . import usage_error


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("presets", help="list presets by lab group, show one, or check a file")
    p.add_argument("action", nargs="?", choices=("list", "show", "check"), default="list")
    p.add_argument("name", nargs="?", help="preset name, group/name or .toml path (show, check)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # lazy: core.presets (+ core.design, scipy) costs ~0.26 s; --help imports every cli module
    from ..core.design import DesignError
    from ..core.presets import PresetError, PresetStore, dumps

    store = PresetStore()
    if args.action == "list":
        print(f"saved presets: {store.root}   shipped: {', '.join(map(str, store.readonly))}")
        group = None
        for e in store.entries():
            if e.group != group:
                group = e.group
                print(f"{group}/")
            try:
                desc = store.load(str(e.path)).meta.description
            except PresetError as err:
                desc = f"(unreadable: {err})"
            print(f"  {e.name:<20} {'shipped' if e.builtin else 'saved  '}  {desc}")
        return 0
    if not args.name:
        raise usage_error(f"presets {args.action} needs a preset name or path")
    try:
        preset = store.load(args.name)
        d = preset.design()
    except (PresetError, DesignError) as e:
        print(f"eagle-tuner: error: {e}", file=sys.stderr)
        return 1
    if args.action == "show":
        sys.stdout.write(dumps(preset))
    print(
        f"ok: {preset.meta.group}/{preset.meta.name} designs with spectral radius {d.spectral_radius:.6f} "
        f"(observer {d.observer_spectral_radius:.6f})",
        file=sys.stderr if args.action == "show" else sys.stdout,
    )
    return 0
