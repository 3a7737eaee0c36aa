"""`eagle-tuner`: one entry point, one module per subcommand.

Each module in COMMANDS defines ``register(subparsers)`` (adds its parser and sets
``func=run``) and ``run(args) -> int``. `build_parser` imports every one of them, so what a cli
module imports at module level ``eagle-tuner --help`` pays too. At module level they import what
is cheap (the standard library, the cli helpers, core.quaternion/export/margins,
link.config/audit/lab); inside ``run``, each with a ``# lazy:`` comment, what is not, measured on
top of what the help already loads (``python -X importtime``, best of 5, 2026-12-15):
core.design or core.presets (scipy) ~0.2-0.26 s, ``eagle_tuner.sim`` (numba) ~0.35 s, autotune
~0.48 s, app.server ~0.44 s, link.vehicle ~0.53 s, fit ~0.74 s, review ~0.85-0.98 s, link.tuner
and link.recorder ~0.05 s each, protocol.messages ~10 ms (link.tuner loads it anyway). The help
itself takes ~0.2 s (numpy about half of it); tests/test_architecture.py checks that it loads
none of scipy, numba, viser or matplotlib.
"""

from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ["main", "ArgumentError", "Parser", "usage_error"]

# Subcommand modules, in the order `--help` lists them. Without a subcommand the app starts.
COMMANDS = (
    "app",
    "design",
    "export",
    "firmware",
    "simulate",
    "vehicle",
    "hil",
    "push",
    "vehicles",
    "telemetry",
    "router",
    "lab",
    "autotune",
    "fit",
    "import_dat",
    "review",
    "presets",
)
DEFAULT_COMMAND = "app"


class ArgumentError(Exception):
    """A bad argument: printed as one line, exit code 2."""


def usage_error(message: str) -> ArgumentError:
    """The one-line ``eagle-tuner: error: ...`` for a subcommand to raise."""
    return ArgumentError(f"eagle-tuner: error: {message}")


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump, no traceback) and exit code 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        raise ArgumentError(f"{self.prog}: error: {message}")


def _available_commands():
    for name in COMMANDS:
        yield name, importlib.import_module(f"eagle_tuner.cli.{name}")


def build_parser() -> Parser:
    parser = Parser(
        prog="eagle-tuner", description="LQR gain tuning, simulation and telemetry for the EAGLE quadcopter."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for _, module in _available_commands():
        module.register(sub)
    return parser


def _command_names(parser: argparse.ArgumentParser) -> set[str]:
    """The subcommand names ``parser`` offers (argparse keeps them on its one subparsers action)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return set(action.choices)
    return set()


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    names = _command_names(parser)
    if (not argv or argv[0].startswith("-") and argv[0] not in ("-h", "--help")) and DEFAULT_COMMAND in names:
        argv = [DEFAULT_COMMAND] + argv
    try:
        args = parser.parse_args(argv)
        if getattr(args, "func", None) is None:
            parser.print_help()
            return 2
        return int(args.func(args) or 0)
    except ArgumentError as e:
        print(str(e), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
