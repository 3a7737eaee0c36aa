"""`eagle-tuner app` (also plain `eagle-tuner`): the tuning page in the browser."""

from __future__ import annotations

import argparse
import errno
import os
import socket
import sys
import threading
from typing import TYPE_CHECKING, TextIO

from ..link import registry
from ..link.config import LinkConfigError, check_endpoint
from . import ArgumentError
from ._common import add_preset_args, load_preset

if TYPE_CHECKING:
    from ..app.frame_cap import CapMode
    from ..app.server import AppHandle
    from ..core.presets import Preset

__all__ = ["register", "run"]


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number 0..65535, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"expected a port number 0..65535, got {port}")
    return port


def _frame_cap(text: str) -> CapMode:
    # lazy: app.frame_cap loads viser, ~0.16 s; --help imports every cli module
    from ..app.frame_cap import parse_cap

    try:
        return parse_cap(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "app",
        help="start the tuning page (the default command)",
        description="Serve the browser tuning page; by default with an embedded simulated vehicle.",
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to bind (default 127.0.0.1: this machine only); any other needs the login URL "
        "printed at start (unless --no-login: then no token is needed, and the warning says so)",
    )
    p.add_argument(
        "--port", type=_port, default=8080, help="HTTP/websocket port (default 8080; 0 = any free port)"
    )
    add_preset_args(p)
    p.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint of a router or vehicle (repeatable); added to --zenoh-config's; "
        "default without a config file: the vehicles this user runs on this machine",
    )
    p.add_argument(
        "--no-sim-vehicle",
        dest="sim_vehicle",
        action="store_false",
        help="do not start the embedded simulated vehicle",
    )
    p.add_argument(
        "--sim-listen",
        default=None,
        metavar="ENDPOINT",
        help="where the embedded vehicle listens (default a free 127.0.0.1 port, registered so "
        "that this user's eagle-tuner commands find it without --connect)",
    )
    p.add_argument("--allow-remote", action="store_true", help="allow non-loopback Zenoh endpoints")
    p.add_argument(
        "--zenoh-config",
        default=None,
        metavar="FILE",
        help="json5 Zenoh config for the tuner's session, e.g. a lab login (docs/lab/tuner.json5)",
    )
    p.add_argument(
        "--allow-origin",
        action="append",
        default=[],
        metavar="ORIGIN",
        help="another page origin the websocket accepts, e.g. https://lab-pc:8443 for a TLS proxy "
        "in front (repeatable; docs/app.md, Security)",
    )
    p.add_argument(
        "--login",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="require the per-launch login token (default: only when --host is not loopback)",
    )
    p.add_argument(
        "--tls-cert", default=None, metavar="PEM", help="serve https/wss with this certificate chain"
    )
    p.add_argument("--tls-key", default=None, metavar="PEM", help="the private key of --tls-cert")
    p.add_argument("--presets-dir", default=None, metavar="DIR", help="where 'save as' writes presets")
    p.add_argument(
        "--drafts",
        default=None,
        metavar="FILE|off",
        help="where each open tab's unsaved tuning is kept, so that it survives a restart of the app "
        "(default: ~/.local/share/eagle_tuner/drafts/app-<port>.json, or $EAGLE_TUNER_DRAFTS/; "
        "with --port 0 or 'off', in memory only: kept across a reload, lost with the app)",
    )
    p.add_argument(
        "--foxglove",
        nargs="?",
        const="",
        default=None,
        metavar="HOST:PORT",
        help="also serve every vehicle's live telemetry and active gains over Foxglove's WebSocket "
        "protocol (default 127.0.0.1:8765; a remote host needs --allow-remote)",
    )
    p.add_argument(
        "--frame-cap",
        type=_frame_cap,
        default="auto",
        metavar="auto|off|FPS",
        help="cap the browser's 3D frame rate: auto (default) caps at 30 fps only where WebGL runs "
        "without a GPU, so the panel stays responsive; off; or frames per second",
    )
    p.set_defaults(func=run)


def _announce_ready(handle: AppHandle) -> None:
    """One line once the simulator and the link are up: where other tools find the embedded vehicle."""
    if not handle.wait_ready(300.0):
        return
    shared = handle.shared
    if shared.warm_error:
        print(
            f"eagle_tuner: warm-up failed ({shared.warm_error}); tuning works, live parts are off", flush=True
        )
        return
    link = shared.link
    node = getattr(link, "node", None)
    where = f"; simulated vehicle {node.name} listening on {node.link.listen[0]}" if node is not None else ""
    print(f"eagle_tuner: simulator and link ready{where}", flush=True)
    fox = getattr(link, "foxglove", None)
    if fox is not None:
        print(
            f"eagle_tuner: foxglove: serving the vehicles' telemetry and gains/active on {fox.url}",
            flush=True,
        )
    elif fox_error := getattr(link, "foxglove_error", None):
        print(f"eagle_tuner: foxglove: not serving: {fox_error}", flush=True)
    if node is None:
        return
    assert link is not None  # the node is the link's
    ep = node.link.listen[0]
    if not link.sim_linked:
        print(
            f"eagle_tuner: {node.name} is not linked to the page: the --zenoh-config session is a "
            "client of its router (start the app with --no-sim-vehicle there)",
            flush=True,
        )
    elif link.registry_note:
        print(f"eagle_tuner: {node.name} {link.registry_note}; reach it with --connect {ep}", flush=True)
    else:
        print(
            f"eagle_tuner: `eagle-tuner push|vehicles|telemetry` without --connect find {node.name} "
            f"(registered for this user in {registry.run_dir()})",
            flush=True,
        )


def _refuse_busy_port(host: str, port: int, option: str = "--port") -> None:
    """Exit 2 when someone already listens on host:port (viser would quietly take port + 1)."""
    if not port:
        return
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except OSError:
        return  # start_app reports an unusable host itself
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server does: TIME_WAIT is free
        try:
            s.bind(addr)
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                raise ArgumentError(
                    f"eagle-tuner app: error: {option} {port}: already in use on {host} "
                    f"(choose another port, or {option} 0 for any free one)"
                ) from None


_WILDCARDS = ("0.0.0.0", "", "::")


def _announce_page(
    handle: AppHandle, preset: Preset, args: argparse.Namespace, *, out: TextIO | None = None
) -> None:
    """Where the page is; beyond loopback a warning and the login URL (the token is in it).

    Printed to `out` (default: sys.stdout at the time of the call)."""
    # lazy: app.access (http.cookies, hmac) adds ~15 ms to --help, 7 % of it; here app.server has
    # loaded it already
    from ..app.access import is_loopback

    out = sys.stdout if out is None else out
    print(
        f"eagle_tuner: tuning page at {handle.url}  (preset {preset.meta.group}/{preset.meta.name}; Ctrl-C to stop)",
        file=out,
        flush=True,
    )
    if not is_loopback(args.host):
        plain = not args.tls_cert
        if handle.gate.token:
            who = ": whoever has the login URL can arm and push to vehicles"
        elif args.host in _WILDCARDS:
            # access.Gate: with no token, only a loopback or --allow-origin Origin passes on a
            # wildcard bind; a program sends none and needs nothing.
            who = (
                f", with NO LOGIN (--no-login): any program that reaches port {handle.port} of this "
                "machine can arm and push to vehicles, no token needed (browsers on other machines "
                "are refused by the Origin check unless --allow-origin names the address they open)"
            )
        else:
            who = (
                f", with NO LOGIN (--no-login): anyone who reaches {args.host}:{handle.port} (a browser "
                "or any program) can arm and push to vehicles, no token needed"
            )
        print(
            f"eagle_tuner: WARNING: the page is served on {args.host}, beyond this machine{who}"
            + (
                "; traffic is NOT encrypted (use --tls-cert/--tls-key or a TLS proxy, docs/app.md)"
                if plain
                else ""
            ),
            file=out,
            flush=True,
        )
    if handle.gate.token:
        url = handle.login_url
        if args.host in _WILDCARDS:  # every interface: the address others use is this machine's name
            url = url.replace("127.0.0.1", socket.gethostname(), 1)
        print(
            f"eagle_tuner: login URL (keep it private): {url}",
            file=out,
            flush=True,
        )


def run(args: argparse.Namespace) -> int:
    preset = load_preset(args)
    endpoints = tuple(args.connect) or None
    for e in endpoints or ():
        try:
            check_endpoint(e, field="--connect", allow_remote=args.allow_remote)
        except LinkConfigError as err:
            raise ArgumentError(f"eagle-tuner app: error: {err}") from None
    if args.sim_listen is not None:
        try:
            check_endpoint(args.sim_listen, field="--sim-listen")
        except LinkConfigError as err:
            raise ArgumentError(f"eagle-tuner app: error: {err}") from None
    if args.zenoh_config is not None:
        if not os.path.isfile(args.zenoh_config):
            raise ArgumentError(f"eagle-tuner app: error: --zenoh-config {args.zenoh_config}: no such file")
    if args.foxglove is not None:
        # lazy: the Foxglove SDK costs ~0.1 s to import (-X importtime, 2026-12-21), only with --foxglove
        from ..link.foxglove_live import FoxgloveError, parse_address

        try:
            fox_host, fox_port = parse_address(args.foxglove, allow_remote=args.allow_remote)
        except FoxgloveError as err:
            raise ArgumentError(f"eagle-tuner app: error: --foxglove: {err}") from None
        _refuse_busy_port(fox_host, fox_port, option="--foxglove")
    # lazy: app.server (viser, core) costs ~0.44 s; --help imports every cli module
    from ..app.server import AppOptions, serve_forever, start_app

    _refuse_busy_port(args.host, args.port)
    if args.drafts == "off" or (args.drafts is None and not args.port):
        drafts_file = None
    else:
        # lazy: app.drafts loads viser (~0.16 s); --help imports every cli module
        from ..app.drafts import check_file, default_drafts_path

        if args.drafts is not None:
            try:
                check_file(args.drafts)  # a file named by mistake is refused, not moved aside
            except ValueError as e:
                raise ArgumentError(f"eagle-tuner app: error: --drafts {e}") from None
        drafts_file = args.drafts if args.drafts is not None else str(default_drafts_path(args.port))
    try:
        handle = start_app(
            preset,
            options=AppOptions(
                host=args.host,
                port=args.port,
                connect=endpoints,
                sim_vehicle=args.sim_vehicle,
                sim_listen=args.sim_listen,
                presets_root=args.presets_dir,
                drafts_file=drafts_file,
                allow_remote=args.allow_remote,
                zenoh_config=args.zenoh_config,
                frame_cap=args.frame_cap,
                login=args.login,
                allow_origins=tuple(args.allow_origin),
                tls_cert=args.tls_cert,
                tls_key=args.tls_key,
                foxglove=args.foxglove,
            ),
        )
    except ValueError as e:
        raise ArgumentError(f"eagle-tuner app: error: {e}") from None
    except OSError as e:
        raise ArgumentError(
            f"eagle-tuner app: error: cannot serve on {args.host}:{args.port}: {e.strerror or e}"
        ) from None
    if args.port and handle.port != args.port:  # viser moved to the next free port: never silently
        handle.stop()
        raise ArgumentError(
            f"eagle-tuner app: error: --port {args.port}: already in use on {args.host} "
            "(choose another port, or --port 0 for any free one)"
        )
    _announce_page(handle, preset, args)
    threading.Thread(target=_announce_ready, args=(handle,), daemon=True).start()
    serve_forever(handle)
    return 0
