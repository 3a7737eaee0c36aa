"""`eagle-tuner router`: Zenoh's own router (zenoh-python in router mode) where a lab's vehicles and tuners meet."""

from __future__ import annotations

import argparse
import json
import os
import time

from ..link.config import LinkConfig, LinkConfigError, build_config, open_session
from . import ArgumentError
from .link_options import add_link_args, link_config
from .signals import stop_on_signals


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "router", help="run a Zenoh router (default tcp/127.0.0.1:7447; --config docs/lab/router.json5)"
    )
    p.add_argument(
        "--config",
        dest="router_config",
        metavar="FILE",
        default=None,
        help="a json5 router config (auth, access control, TLS); same as --zenoh-config",
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="exit after S seconds")
    add_link_args(p, role="router")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.router_config is not None:
        if args.zenoh_config is not None:
            raise ArgumentError("eagle-tuner router: error: give --config or --zenoh-config, not both")
        args.zenoh_config = args.router_config
    lc = link_config(args, role="router", error=ArgumentError)
    problem = weak_dictionary(lc)
    if problem is not None:
        raise ArgumentError(f"eagle-tuner router: error: {problem}")
    stop = stop_on_signals()
    try:
        session = open_session(lc)
    except LinkConfigError as e:
        raise ArgumentError(f"eagle-tuner router: error: {e}") from None
    try:
        print(f"router {session.info.zid()} up: listen {', '.join(lc.listen) or '(config file)'}", flush=True)
        end = None if args.duration is None else time.monotonic() + args.duration
        while not stop.wait(0.2):
            if end is not None and time.monotonic() >= end:
                break
    finally:
        session.close()
    return 0


#: a password shorter than this in the router's dictionary is refused (generated ones have 22)
MIN_PASSWORD_CHARS = 16


def weak_dictionary(lc: LinkConfig) -> str | None:
    """Why the router's usrpwd dictionary must not be used (missing, a placeholder, a short password), or None.

    A router that accepted ``CHANGE-ME`` or ``tuner:tuner`` would let anyone who read the docs in;
    passwords come from `eagle-tuner lab init`. The message names the line, never the password.
    """
    path = json.loads(build_config(lc).get_json("transport/auth/usrpwd/dictionary_file"))
    if not path:
        return None  # no usrpwd: a loopback router without logins (the default)
    if not os.path.isfile(path):
        return (
            f"dictionary_file = {path!r}: expected a credentials file (write one with `eagle-tuner lab init`)"
        )
    with open(path, encoding="utf-8", errors="replace") as f:
        for n, line in enumerate(f, 1):
            user, sep, password = line.rstrip("\n").partition(":")
            if not line.strip():
                continue
            if not sep or not user:
                return f"{path}:{n}: expected user:password"
            if len(password) < MIN_PASSWORD_CHARS or "CHANGE-ME" in password.upper():
                return (
                    f"{path}:{n}: the password of {user!r} is a placeholder or shorter than "
                    f"{MIN_PASSWORD_CHARS} characters (generate logins with `eagle-tuner lab init`)"
                )
    return None
