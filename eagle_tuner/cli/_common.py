"""Options shared by subcommands: ``--preset NAME|PATH`` and ``--set section.key=value``."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from ..core import keypath
from . import usage_error

if TYPE_CHECKING:
    from ..core.design import Design
    from ..core.presets import Preset

# core.design and core.presets load numpy and the design (test_architecture keeps them out of
# `--help`), so the functions that apply --set import them when called; core.keypath, the key
# syntax alone, loads neither (~10 ms, python -X importtime).

__all__ = ["add_preset_args", "load_preset", "apply_overrides", "DEFAULT_PRESET"]

DEFAULT_PRESET = "eagle-2018"


def add_preset_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--preset",
        default=DEFAULT_PRESET,
        metavar="NAME|PATH",
        help=f"preset name, group/name or .toml path (default: {DEFAULT_PRESET})",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one value, e.g. motor.tau=0.04, control.Q[0]=200, control.R=4,4,4 (repeatable)",
    )


def _number(text: str, key: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise usage_error(f"--set {key}={text}: expected a number") from None


def _parse(key: str, text: str) -> str | int | float | list[float]:
    """The typed text as the value `Preset.with_value` takes for `key` (core/keypath.py owns the keys)."""
    section, name, index = keypath.parse_key(key, text)
    if (section, name) == ("observer", "form"):
        return text
    if (section, name) == ("airframe", "motors") and text.isdigit():
        return int(text)
    if name in keypath.VECTORS.get(section, {}) and index is None:
        parts = [p for p in text.split(",") if p.strip()]
        values = [_number(p, key) for p in parts]
        return values[0] if len(values) == 1 else values
    return _number(text, key)


def apply_overrides(preset: Preset, overrides: list[str]) -> Preset:
    """The preset with each ``section.key=value`` applied; every error is one usage_error line (exit 2)."""
    # lazy: core.design costs ~0.05 s CPU; the help must not load it (test_architecture)
    from ..core.design import DesignError
    from ..core.params import ParameterError

    for item in overrides:
        key, eq, text = item.partition("=")
        key, text = key.strip(), text.strip()
        if not eq:
            raise usage_error(f"--set {item!r}: expected SECTION.KEY=VALUE or SECTION.KEY[i]=VALUE")
        try:
            preset = preset.with_value(key, _parse(key, text))
        except (ParameterError, DesignError) as e:
            raise usage_error(f"--set {item}: {e}") from None
    return preset


def load_preset(args: argparse.Namespace) -> Preset:
    """The preset named by ``--preset`` with the ``--set`` overrides applied."""
    # lazy: core.presets (+ core.design, TOML) costs ~0.08 s CPU; --help imports every cli module
    from ..core.presets import PresetError, load

    try:
        preset = load(args.preset)
    except PresetError as e:
        raise usage_error(f"--preset: {e}") from None
    return apply_overrides(preset, getattr(args, "overrides", []))


def load_design(args: argparse.Namespace) -> tuple[Preset, Design]:
    """(preset, design) for ``--preset``/``--set``; a design that cannot be made is one error line."""
    # lazy: core.design costs ~0.05 s CPU (its design then imports scipy.linalg, ~0.35 s); the help
    # must not load it (test_architecture)
    from ..core.design import DesignError

    preset = load_preset(args)
    try:
        return preset, preset.design()
    except DesignError as e:
        raise usage_error(f"design failed: {e}") from None


def check_save_target(args: argparse.Namespace) -> None:
    """Validate ``--save NAME [--group G]`` before any long work starts."""
    # lazy: core.presets ~0.08 s CPU (see load_preset)
    from ..core.presets import PresetError, check_name

    if args.save is not None:
        try:
            check_name("name", args.save)
            if args.group is not None:
                check_name("group", args.group)
        except PresetError as e:
            raise usage_error(f"--save/--group: {e}") from None
    elif args.group is not None:
        raise usage_error("--group needs --save NAME")
