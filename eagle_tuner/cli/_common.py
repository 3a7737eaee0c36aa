"""Options shared by subcommands: ``--preset NAME|PATH`` and ``--set section.key=value``."""

from __future__ import annotations

import argparse
import dataclasses
import re

from . import usage_error

__all__ = ["add_preset_args", "load_preset", "apply_overrides", "DEFAULT_PRESET"]

DEFAULT_PRESET = "eagle-2018"
_INDEXED = re.compile(r"^(\w+)\.(\w+)(?:\[(\d+)\])?$")
_VECTORS = {"control": ("Q", "R", "u_max"), "observer": ("process", "sensor")}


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


def apply_overrides(preset, overrides: list[str]):
    """The preset with each ``section.key=value`` applied; every error is one usage_error line (exit 2)."""
    from ..core.design import ControlSpec, DesignError, ObserverSpec, Weights
    from ..core.params import ParameterError

    for item in overrides:
        key, eq, text = item.partition("=")
        m = _INDEXED.match(key.strip())
        if not eq or not m:
            raise usage_error(f"--set {item!r}: expected SECTION.KEY=VALUE or SECTION.KEY[i]=VALUE")
        section, name, index = m.group(1), m.group(2), m.group(3)
        text = text.strip()
        try:
            if section in ("airframe", "propeller", "motor"):
                if index is not None:
                    raise usage_error(f"--set {key}: {section}.{name} is not a vector")
                value = int(text) if name == "motors" and text.isdigit() else _number(text, key)
                preset = dataclasses.replace(preset, params=preset.params.replace(f"{section}.{name}", value))
            elif section == "control":
                c = preset.control
                current = {"fs": c.fs, "Q": c.weights.Q, "R": c.weights.R, "u_max": c.u_max}
                if name not in current:
                    raise usage_error(f"--set {key}: expected one of control.{{fs, Q, R, u_max}}")
                value = _vector_value(current[name], name in _VECTORS["control"], index, text, key)
                current[name] = value
                preset = dataclasses.replace(
                    preset,
                    control=ControlSpec(
                        fs=current["fs"], weights=Weights(current["Q"], current["R"]), u_max=current["u_max"]
                    ),
                )
            elif section == "observer":
                o = preset.observer
                current = {"process": o.process, "sensor": o.sensor, "form": o.form}
                if name not in current:
                    raise usage_error(f"--set {key}: expected one of observer.{{process, sensor, form}}")
                current[name] = (
                    text if name == "form" else _vector_value(current[name], True, index, text, key)
                )
                preset = dataclasses.replace(preset, observer=ObserverSpec(**current))
            else:
                raise usage_error(
                    f"--set {key}: unknown section {section!r}, expected "
                    "airframe, propeller, motor, control or observer"
                )
        except (ParameterError, DesignError) as e:
            raise usage_error(f"--set {item}: {e}") from None
    return preset


def _vector_value(current, is_vector: bool, index: str | None, text: str, key: str):
    if not is_vector:
        if index is not None:
            raise usage_error(f"--set {key}: not a vector")
        return _number(text, key)
    arr = [float(x) for x in current]
    if index is not None:
        i = int(index)
        if i >= len(arr):
            raise usage_error(f"--set {key}: index {i} out of range 0..{len(arr) - 1}")
        arr[i] = _number(text, key)
        return arr
    parts = [p for p in text.split(",") if p.strip()]
    values = [_number(p, key) for p in parts]
    if len(values) == 1:
        return [values[0]] * len(arr)
    if len(values) != len(arr):
        raise usage_error(f"--set {key}: expected 1 or {len(arr)} comma-separated numbers, got {len(values)}")
    return values


def load_preset(args: argparse.Namespace):
    """The preset named by ``--preset`` with the ``--set`` overrides applied."""
    from ..core.presets import PresetError, load

    try:
        preset = load(args.preset)
    except PresetError as e:
        raise usage_error(f"--preset: {e}") from None
    return apply_overrides(preset, getattr(args, "overrides", []))


def load_design(args: argparse.Namespace):
    """(preset, design) for ``--preset``/``--set``; a design that cannot be made is one error line."""
    from ..core.design import DesignError

    preset = load_preset(args)
    try:
        return preset, preset.design()
    except DesignError as e:
        raise usage_error(f"design failed: {e}") from None


def check_save_target(args: argparse.Namespace) -> None:
    """Validate ``--save NAME [--group G]`` before any long work starts."""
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
