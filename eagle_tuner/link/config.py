"""The one place that builds a `zenoh.Config` and opens sessions.

Defaults follow the workplace network rule (docs/lab/README.md): peer mode, multicast and gossip
scouting off, endpoints on 127.0.0.1 only. A non-loopback endpoint is refused unless the caller sets
``allow_remote=True`` (the CLI's ``--allow-remote``), so no default ever reaches the lab network.

Liveness: Zenoh declares a peer gone when nothing (data or keep-alive) arrived for ``lease_ms``; a
keep-alive is sent ``keep_alive`` times per lease. A killed process closes its TCP socket and is seen
at once; the lease covers a pulled cable or a frozen process. ``lease_ms = 1000`` puts a vanished
vehicle's liveliness token away within about 1 s, inside the 2 s the issue asks for, and a failed
connect is retried every ``retry_ms`` so a restarted vehicle comes back by itself.

Memory: Zenoh reassembles a fragmented message in full before the application sees it (its
default limit is 1 GiB), so a check of the payload size in a handler comes too late. Every session
caps ``transport/link/rx/max_message_size`` at `MAX_MESSAGE_BYTES`; Zenoh drops a larger message
while defragmenting, without buffering the rest. The protocol's largest message, a GainSet, is
about 20 KB (the vehicle refuses over 256 KiB), so 1 MiB leaves room and bounds what any query or
put can cost a vehicle. A config file may set a smaller value, never a larger one.

Endpoints: a config file's are used as written; ``listen`` and ``connect`` given beside it add to
them, never replace them, and nothing else is added (no default port: link/registry.py is where a
command without any link option looks).
"""

from __future__ import annotations

import json
import os
import re
import socket
import time
from dataclasses import dataclass, replace
from typing import Any, Literal

import zenoh

from ..core.errors import FieldError

__all__ = [
    "LinkConfigError",
    "LinkConfig",
    "DEFAULT_ENDPOINT",
    "DEFAULT_PREFIX",
    "build_config",
    "session_mode",
    "open_session",
    "free_loopback_endpoint",
    "is_connected",
    "wait_connected",
    "check_endpoint",
    "MAX_MESSAGE_BYTES",
]

#: Where `eagle-tuner router` listens and `lab init` puts the router unless told otherwise. No other
#: session goes there by itself: without link options a command uses this user's own sessions
#: (link/registry.py), with a config file the file's endpoints.
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MAX_MESSAGE_BYTES = 1 << 20  #: largest message a session reassembles (module doc)
DEFAULT_PREFIX = "eagle"
_LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]")
_ENDPOINT_RE = re.compile(
    r"^(?P<proto>tcp|udp|tls|quic|ws)/(?P<host>\[[0-9a-fA-F:.]+\]|[^:/\[\]#?]+):(?P<port>\d{1,5})(?P<rest>[#?].*)?$"
)
_CHUNK_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


class LinkConfigError(FieldError, ValueError):
    """A bad link option: carries the field, the value and what was expected."""


def check_endpoint(endpoint: str, *, field: str = "endpoint", allow_remote: bool = False) -> str:
    """Validate ``proto/host:port``; loopback hosts only unless ``allow_remote``."""
    m = _ENDPOINT_RE.match(endpoint) if isinstance(endpoint, str) else None
    if m is None:
        raise LinkConfigError(field, endpoint, "an endpoint like tcp/127.0.0.1:7447")
    if not 0 <= int(m["port"]) <= 65535:
        raise LinkConfigError(field, endpoint, "a port in 0..65535")
    if m["host"] not in _LOOPBACK_HOSTS and not allow_remote:
        raise LinkConfigError(
            field,
            endpoint,
            "a loopback host (127.0.0.1); pass allow_remote / --allow-remote to leave this machine",
        )
    return endpoint


@dataclass(frozen=True)
class LinkConfig:
    """How to reach the other side. Frozen; `replace` gives variants.

    mode      ``peer`` (default, vehicle and tuner meet directly), ``client`` (through a router),
              ``router`` (the `eagle-tuner router` process itself).
    listen    endpoints this session accepts connections on.
    connect   endpoints this session connects to (retried every ``retry_ms`` while absent).
    config_file  a user's json5 Zenoh config, the base the options above are laid over.
    prefix    first key chunk of every key (protocol: ``<prefix>/<vehicle>/...``).
    user, password  usrpwd credentials (docs/lab/): authenticate, do not encrypt; pair with TLS.
    """

    mode: Literal["peer", "client", "router"] | None = None  #: None: the config file's, else peer
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_file: str | None = None
    prefix: str = DEFAULT_PREFIX
    user: str | None = None
    password: str | None = None
    lease_ms: int = 1000
    keep_alive: int = 4
    retry_ms: int = 500
    allow_remote: bool = False

    def __post_init__(self) -> None:
        if self.mode not in (None, "peer", "client", "router"):
            raise LinkConfigError("mode", self.mode, "one of 'peer', 'client', 'router'")
        for name in ("listen", "connect"):
            value = getattr(self, name)
            if isinstance(value, str):
                value = (value,)
            value = tuple(value)
            object.__setattr__(self, name, value)
            for ep in value:
                check_endpoint(ep, field=name, allow_remote=self.allow_remote)
        if not isinstance(self.prefix, str) or not all(_CHUNK_RE.match(c) for c in self.prefix.split("/")):
            raise LinkConfigError("prefix", self.prefix, "key chunks of [A-Za-z0-9_-] separated by '/'")
        if (self.user is None) != (self.password is None):
            raise LinkConfigError("user", self.user, "user and password given together")
        if self.mode == "client" and not self.connect and self.config_file is None:
            raise LinkConfigError("connect", self.connect, "a router endpoint to connect to in client mode")
        if not (isinstance(self.lease_ms, int) and 100 <= self.lease_ms <= 600_000):
            raise LinkConfigError("lease_ms", self.lease_ms, "an integer in [100, 600000] ms")
        if not (isinstance(self.keep_alive, int) and 1 <= self.keep_alive <= 100):
            raise LinkConfigError("keep_alive", self.keep_alive, "an integer in [1, 100]")
        if not (isinstance(self.retry_ms, int) and 50 <= self.retry_ms <= 60_000):
            raise LinkConfigError("retry_ms", self.retry_ms, "an integer in [50, 60000] ms")

    # Any: each change has its own field's type; dataclasses.replace checks the names and
    # __post_init__ the values.
    def with_(self, **changes: Any) -> LinkConfig:
        return replace(self, **changes)


def _endpoints_in(cfg: zenoh.Config, key: str) -> list[str]:
    raw = json.loads(cfg.get_json(key))
    if isinstance(raw, dict):  # per-mode form {"router": [...], "peer": [...]}
        return [e for v in raw.values() for e in (v or [])]
    return list(raw or [])


def _merged(cfg: zenoh.Config, key: str, extra: tuple[str, ...]) -> list[str]:
    """The file's endpoints for this session's mode, then ``extra`` (each once, in that order)."""
    raw = json.loads(cfg.get_json(key))
    if isinstance(raw, dict):
        raw = raw.get(json.loads(cfg.get_json("mode")) or "peer")
    return list(dict.fromkeys([*(raw or []), *extra]))


_FILE_KEYS = (
    "transport/auth/usrpwd/dictionary_file",
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/connect_private_key",
    "transport/link/tls/connect_certificate",
)


def _resolve_relative(cfg: zenoh.Config, base: str) -> None:
    """Paths in a config file (credentials, TLS keys) are relative to that file, not to the cwd."""
    for key in _FILE_KEYS:
        value = json.loads(cfg.get_json(key))
        if isinstance(value, str) and value and not os.path.isabs(value):
            cfg.insert_json5(key, json.dumps(os.path.join(base, value)))


def build_config(lc: LinkConfig) -> zenoh.Config:
    """A `zenoh.Config` for ``lc`` (see the module doc for what is forced and why)."""
    if lc.config_file is not None:
        try:
            cfg = zenoh.Config.from_file(lc.config_file)
        except Exception as e:  # zenoh raises ZError for both unreadable and invalid files
            raise LinkConfigError(
                "config_file", lc.config_file, f"a readable json5 Zenoh config ({e})"
            ) from None
    else:
        cfg = zenoh.Config()
    ins = cfg.insert_json5
    if lc.mode is not None or lc.config_file is None or json.loads(cfg.get_json("mode")) is None:
        ins("mode", json.dumps(lc.mode or "peer"))
    if lc.config_file is not None:
        _resolve_relative(cfg, os.path.dirname(os.path.abspath(lc.config_file)))
    # The network rule: never scout by multicast, never gossip other peers' addresses around.
    ins("scouting/multicast/enabled", "false")
    ins("scouting/gossip/enabled", "false")
    # A config file's endpoints are used as written; `listen` and `connect` add to them, never
    # replace them (a lab file names its router: nothing may quietly take its place).
    if lc.config_file is None or isinstance(json.loads(cfg.get_json("listen/endpoints")), dict):
        # Without an explicit listen endpoint Zenoh's per-mode default applies: tcp/[::]:0 or
        # tcp/[::]:7447, every interface. An empty list keeps the session a pure connector.
        ins("listen/endpoints", json.dumps(list(lc.listen)))
    elif lc.listen:
        ins("listen/endpoints", json.dumps(_merged(cfg, "listen/endpoints", lc.listen)))
    if lc.config_file is None:
        ins("connect/endpoints", json.dumps(list(lc.connect)))
    elif lc.connect:
        ins("connect/endpoints", json.dumps(_merged(cfg, "connect/endpoints", lc.connect)))
    for key in ("listen/endpoints", "connect/endpoints"):
        for ep in _endpoints_in(cfg, key):
            check_endpoint(ep, field=f"{lc.config_file or 'config'}: {key}", allow_remote=lc.allow_remote)
    limit = json.loads(cfg.get_json("transport/link/rx/max_message_size"))
    if not isinstance(limit, int) or not 0 < limit <= MAX_MESSAGE_BYTES:
        ins("transport/link/rx/max_message_size", str(MAX_MESSAGE_BYTES))
    ins("transport/link/tx/lease", str(lc.lease_ms))
    ins("transport/link/tx/keep_alive", str(lc.keep_alive))
    # Retry absent peers quickly and forever, so a restarted vehicle is found again by itself.
    retry = {"period_init_ms": lc.retry_ms, "period_max_ms": lc.retry_ms, "period_increase_factor": 1.0}
    ins("connect/retry", json.dumps(retry))
    if lc.user is not None:
        ins("transport/auth/usrpwd/user", json.dumps(lc.user))
        ins("transport/auth/usrpwd/password", json.dumps(lc.password))
    return cfg


def session_mode(lc: LinkConfig) -> str:
    """The mode the session of ``lc`` runs in: its own, else its config file's, else ``peer``."""
    return json.loads(build_config(lc).get_json("mode")) or "peer"


def open_session(lc: LinkConfig) -> zenoh.Session:
    """Open a Zenoh session for ``lc``. Returns at once; use `wait_connected` before claiming a link."""
    cfg = build_config(lc)
    try:
        return zenoh.open(cfg)
    except Exception as e:  # e.g. the listen port is taken, or a client finds no router
        raise LinkConfigError(
            "listen" if lc.listen else "connect",
            list(lc.listen or lc.connect),
            f"endpoints Zenoh can open ({e})",
        ) from None


def free_loopback_endpoint() -> str:
    """``tcp/127.0.0.1:<a port free right now>``, for tests and embedded nodes (never a fixed port)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def is_connected(session: zenoh.Session) -> bool:
    """True only when at least one peer or router is actually linked to this session."""
    info = session.info
    return bool(list(info.peers_zid()) or list(info.routers_zid()))


def wait_connected(session: zenoh.Session, timeout: float = 5.0, *, poll: float = 0.02) -> bool:
    """Wait up to ``timeout`` s for `is_connected`; False if nobody is there."""
    end = time.monotonic() + timeout
    while True:
        if is_connected(session):
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(poll)
