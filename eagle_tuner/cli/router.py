"""`eagle-tuner router`: Zenoh's own router (zenoh-python in router mode) where a lab's vehicles and tuners meet."""

from __future__ import annotations


def register(sub) -> None:
    from ..link.options import add_link_args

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


def run(args) -> int:
    import time

    from ..link.cli_util import stop_on_signals
    from ..link.config import LinkConfigError, open_session
    from ..link.options import link_config
    from . import ArgumentError

    if args.router_config is not None:
        if args.zenoh_config is not None:
            raise ArgumentError("eagle-tuner router: error: give --config or --zenoh-config, not both")
        args.zenoh_config = args.router_config
    lc = link_config(args, role="router", error=ArgumentError)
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
