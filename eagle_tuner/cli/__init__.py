"""`eagle-tuner`: one entry point, one module per subcommand.

Each module in COMMANDS defines ``register(subparsers)`` (adds its parser and sets
``func=run``) and ``run(args) -> int``. `build_parser` imports every one of them for ``--help`` (and
only the one named for ``eagle-tuner <command> ...``), so what a cli module imports at module level
``eagle-tuner --help`` pays too. At module level they import what
is cheap (the standard library, the cli helpers, core.quaternion/export/margins,
link.config/audit/lab); inside ``run``, each with a ``# lazy:`` comment, what is not, measured on
top of what the help already loads (``python -X importtime``, best of 5, 2026-12-15):
core.design or core.presets ~0.05-0.08 s since core.design imports scipy.linalg only in a design
(2026-12-21; 0.2-0.26 s before), ``eagle_tuner.sim`` (numba) ~0.35 s, autotune ~0.48 s, app.server ~0.44 s,
link.vehicle ~0.53 s, review.fitting ~0.24 s since fit.numeric (0.74 s with scipy), review.report
(the simulator) ~0.8 s on a loaded machine, link.tuner
and link.recorder ~0.05 s each, protocol.messages ~10 ms (link.tuner loads it anyway). The help
itself takes ~0.2 s (numpy about half of it); tests/test_architecture.py checks that it loads
none of scipy, numba, viser or matplotlib.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Iterator
from types import ModuleType
from typing import NoReturn

# One BLAS thread for the command line, set before numpy loads: its linear algebra is small (9x9
# designs, least squares on a few thousand rows), where OpenBLAS's worker threads spin on a shared
# machine (the rate predictor's fits took 40x the CPU time of one thread on a loaded 2-core machine,
# 1.6 s against 0.04 s a log). A user's own setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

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
    "warm",
)
DEFAULT_COMMAND = "app"
#: The subcommand a module registers, where it is not the module's name.
_COMMAND_OF = {"import_dat": "import"}


class ArgumentError(Exception):
    """A bad argument: printed as one line, exit code 2."""


def usage_error(message: str) -> ArgumentError:
    """The one-line ``eagle-tuner: error: ...`` for a subcommand to raise."""
    return ArgumentError(f"eagle-tuner: error: {message}")


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump, no traceback) and exit code 2."""

    def error(self, message: str) -> NoReturn:  # noqa: D401 - argparse API
        raise ArgumentError(f"{self.prog}: error: {message}")


def _available_commands(only: str | None = None) -> Iterator[tuple[str, ModuleType]]:
    for name in COMMANDS:
        if only is None or _COMMAND_OF.get(name, name) == only:
            yield name, importlib.import_module(f"eagle_tuner.cli.{name}")


def build_parser(only: str | None = None) -> Parser:
    """The parser of every subcommand, or of subcommand `only` alone (its module alone imported:
    `eagle-tuner review F` does not pay for the link, lab and design modules' imports, ~0.1 s)."""
    parser = Parser(
        prog="eagle-tuner", description="LQR gain tuning, simulation and telemetry for the EAGLE quadcopter."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for _, module in _available_commands(only):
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
    known = {_COMMAND_OF.get(n, n) for n in COMMANDS}
    parser = build_parser(argv[0] if argv and argv[0] in known else None)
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
