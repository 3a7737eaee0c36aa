"""The Zenoh options every link subcommand shares, in one place.

``--listen EP`` / ``--connect EP`` (repeatable), ``--mode peer|client``, ``--zenoh-config FILE``
(a json5 Zenoh config, e.g. docs/lab/tuner.json5), ``--prefix P``, ``--allow-remote``, and for
vehicles and tuners ``--audit FILE`` / ``--no-audit`` (link/audit.py).
Defaults: with ``--zenoh-config`` the file's endpoints, exactly (``--listen``/``--connect`` add to
them). Without any of the three, this user's own sessions on this machine (link/registry.py): a
tuner command connects to every vehicle this user runs (``eagle-tuner vehicle``, the app's sim-1);
a vehicle listens on a free 127.0.0.1 port, registers it, and connects to this user's running app.
A router listens on tcp/127.0.0.1:7447 (`DEFAULT_ENDPOINT`). Nothing else is added: in particular no
session goes to 7447 unless told, so one user's commands never reach another user's vehicle there.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable
from typing import TYPE_CHECKING, Literal

from ..link import registry
from ..link.audit import AuditLog, default_path
from ..link.config import (
    DEFAULT_ENDPOINT,
    DEFAULT_PREFIX,
    LinkConfig,
    LinkConfigError,
    build_config,
    free_loopback_endpoint,
)

if TYPE_CHECKING:
    from ..link.tuner import TunerClient

__all__ = ["add_link_args", "link_config", "uses_registry", "unreachable_hint"]

Role = Literal["vehicle", "tuner", "router"]


def add_link_args(parser: argparse.ArgumentParser, *, role: Role) -> None:
    g = parser.add_argument_group("zenoh link")
    g.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="accept connections on ENDPOINT (repeatable; default "
        + {
            "router": DEFAULT_ENDPOINT,
            "vehicle": "a free 127.0.0.1 port, registered for this user's commands",
            "tuner": "none",
        }[role]
        + ")",
    )
    if role != "router":
        g.add_argument(
            "--connect",
            action="append",
            default=[],
            metavar="ENDPOINT",
            help="connect to ENDPOINT (repeatable; default: "
            + (
                "this user's running vehicles (eagle-tuner vehicle, the app's sim-1)"
                if role == "tuner"
                else "this user's running app"
            )
            + ", none with --zenoh-config)",
        )
        g.add_argument(
            "--mode",
            choices=("peer", "client"),
            default=None,
            help="peer (default, or the config file's) or client of a router (then give --connect ROUTER)",
        )
    g.add_argument("--zenoh-config", metavar="FILE", default=None, help="a json5 Zenoh config to start from")
    g.add_argument("--prefix", default=DEFAULT_PREFIX, help=f"key prefix (default {DEFAULT_PREFIX})")
    g.add_argument(
        "--allow-remote",
        action="store_true",
        help="allow endpoints that are not on 127.0.0.1 (leave this machine)",
    )
    if role != "router":
        a = parser.add_argument_group("audit log (link/audit.py)")
        a.add_argument(
            "--audit",
            metavar="FILE",
            default=None,
            help="append a JSON line per push, revert, arm, disarm... to FILE (default "
            f"$EAGLE_TUNER_AUDIT/{role}*.jsonl, else ~/.local/share/eagle_tuner/audit/)",
        )
        a.add_argument("--no-audit", action="store_true", help="keep no audit log")


def link_config(args: argparse.Namespace, *, role: Role, error: type[Exception] = ValueError) -> LinkConfig:
    """The LinkConfig of parsed args; a bad value raises ``error`` with one line."""
    listen = tuple(args.listen)
    connect = tuple(getattr(args, "connect", []) or [])
    if role == "router":
        listen = listen or (() if args.zenoh_config is not None else (DEFAULT_ENDPOINT,))
    elif uses_registry(args):
        if role == "tuner":
            found = registry.entries("vehicle")
            connect = tuple(dict.fromkeys(e.endpoint for e in found))
            _warn_duplicates(found)
        else:
            listen = (free_loopback_endpoint(),)
            connect = registry.endpoints("tuner")
    mode: Literal["peer", "client", "router"] | None = "router" if role == "router" else args.mode
    try:
        lc = LinkConfig(
            mode=mode,
            listen=listen,
            connect=connect,
            config_file=args.zenoh_config,
            prefix=args.prefix,
            allow_remote=args.allow_remote,
        )

        build_config(lc)  # reads and checks the json5 file now, not later in a thread
        return lc
    except LinkConfigError as e:
        raise error(f"eagle-tuner: error: {e}") from None


def _warn_duplicates(found: Iterable[registry.Entry]) -> None:
    """Say so when two of this user's sessions run a vehicle under one name (two apps' sim-1):
    the tuner would see a ``conflict`` and believe neither."""
    by_name: dict[str, list[str]] = {}
    for e in found:
        by_name.setdefault(e.name, []).append(e.endpoint)
    for name, eps in by_name.items():
        if len(eps) > 1:
            print(
                f"eagle-tuner: warning: {len(eps)} of your sessions run a vehicle named {name!r} "
                f"({', '.join(eps)}); give --connect ENDPOINT to reach one of them",
                file=sys.stderr,
            )


def uses_registry(args: argparse.Namespace) -> bool:
    """True when no link option was given: the command works with this user's own sessions."""
    return args.zenoh_config is None and not args.listen and not (getattr(args, "connect", None) or [])


def unreachable_hint(args: argparse.Namespace, lc: LinkConfig) -> str:
    """What to add to an "unreachable" line when the command had nowhere to go (module doc)."""
    if not uses_registry(args) or lc.connect:
        return ""
    return (
        f" (no vehicle of yours runs on this machine: none registered in {registry.run_dir()}; start "
        "`eagle-tuner vehicle` or the app, or give --connect / --zenoh-config)"
    )


def audit_log(args: argparse.Namespace, *, role: str, error: type[Exception] = ValueError) -> AuditLog | None:
    """The AuditLog the command writes to (``--audit FILE``, else link/audit.py's default), or None with ``--no-audit``."""
    if getattr(args, "no_audit", False):
        return None
    path = getattr(args, "audit", None) or default_path(role)
    try:
        return AuditLog(path)
    except OSError as e:
        raise error(
            f"eagle-tuner: error: --audit = {str(path)!r}: expected a writable file ({e.strerror})"
        ) from None


def open_tuner(
    args: argparse.Namespace, *, error: type[Exception] = ValueError
) -> tuple[TunerClient | None, LinkConfig]:
    """(TunerClient or None, LinkConfig) for a tuner-side command; None after printing "unreachable"
    when the session cannot open (e.g. client mode with no router answering): the caller exits 3.
    (A CLI helper: it prints for the command line, which is why it lives in cli/.)"""
    # lazy: link.tuner costs ~50 ms (a quarter of --help); --help imports every cli module
    from ..link.tuner import TunerClient

    lc = link_config(args, role="tuner", error=error)
    audit = audit_log(args, role="tuner", error=error)
    try:
        return TunerClient(lc, audit=audit, source="cli"), lc
    except LinkConfigError as e:
        print(f"unreachable: {e}")
        return None, lc
