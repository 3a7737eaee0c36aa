"""Who may drive the page: the websocket's Origin check and, beyond loopback, a per-launch login token.

The attack this answers (issue 11 item 4): any web page the user visits can open a websocket to
``ws://127.0.0.1:8080`` and press Arm, because a browser lets a page on one origin connect a
websocket to any other; only the server can refuse, by the ``Origin`` header the browser sets and a
page cannot forge. The rules, decided here as pure functions of the request (app/_viser_private.py
applies them at viser's websocket handshake, before any tab is built):

- A websocket whose ``Origin`` is not one of the page's own (scheme://host:port with host one of
  this app's names and port the one it serves on, or an origin the user allowed with
  ``--allow-origin``, e.g. the https address of a TLS proxy) is refused with HTTP 403.
  ``Origin: null`` (sandboxed frames, ``file:`` pages) is refused.
- A websocket without an ``Origin`` header is allowed: every browser sends ``Origin`` on a
  websocket handshake (RFC 6455 4.1, the Fetch standard), so its absence means a program that is
  not a page, which no foreign web page can start; beyond loopback it still needs the token.
- Served beyond loopback (``--host`` not a loopback address), every websocket and every page
  request needs the launch's token: ``/?token=...`` (the login URL printed at start) sets an
  HttpOnly, SameSite=Strict cookie and redirects to ``/``; the websocket then carries the cookie
  (viser's client drops the query when it opens the socket, a cookie needs no client change), or a
  non-browser client passes ``?token=...`` on the websocket URL. Without it: 403, no controls.
  With a wildcard bind (0.0.0.0) the machine's names cannot be listed, so an Origin equal to the
  request's own Host header is accepted too (a DNS-rebinding page passes that, but has no token).

What this does not do: encrypt (use ``--tls-cert/--tls-key`` or a TLS proxy beyond one machine),
tell users apart (one token per launch, shared by whoever has the URL), or protect against other
programs of the same machine on loopback (they can connect without an Origin, as any local process
could already read the user's files).
"""

from __future__ import annotations

import hmac
import ipaddress
import secrets
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from http.cookies import CookieError, SimpleCookie
from urllib.parse import parse_qs, urlsplit

__all__ = [
    "Gate",
    "Verdict",
    "is_loopback",
    "new_token",
    "new_session",
    "session_cookie",
    "session_cookie_name",
    "set_session_cookie",
    "parse_origin",
    "LOOPBACK_NAMES",
]

LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost", "::1"})
WILDCARDS = frozenset({"0.0.0.0", "::", ""})
TOKEN_PARAM = "token"


def new_token() -> str:
    """A per-launch login token: 192 random bits, URL-safe (Jupyter uses 192 too)."""
    return secrets.token_urlsafe(24)


def new_session() -> str:
    """A browser session's id (app/drafts.py binds each tab's draft to it): 128 random bits."""
    return secrets.token_urlsafe(16)


def session_cookie_name(port: int) -> str:
    # Per port, like the token's: cookies are not told apart by port.
    return f"eagle_tuner_session_{port}"


_SESSION_CHARS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_")


def session_cookie(headers: Mapping[str, str], port: int) -> str | None:
    """The browser session a request carries (its cookie), None when it has none or a malformed one."""
    raw = headers.get("Cookie")
    if not raw:
        return None
    jar: SimpleCookie = SimpleCookie()
    try:
        jar.load(raw)
    except CookieError:
        return None
    morsel = jar.get(session_cookie_name(port))
    if morsel is None or not 16 <= len(morsel.value) <= 64 or not set(morsel.value) <= _SESSION_CHARS:
        return None
    return morsel.value


def set_session_cookie(port: int, *, secure: bool) -> str:
    """A Set-Cookie value giving the browser a fresh session: HttpOnly (no script reads it),
    SameSite=Strict, for the browser's session (it ends when the browser closes)."""
    return f"{session_cookie_name(port)}={new_session()}; HttpOnly; SameSite=Strict; Path=/" + (
        "; Secure" if secure else ""
    )


def is_loopback(host: str) -> bool:
    """True for an address or name that only this machine reaches."""
    if host.lower() in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def parse_origin(text: str) -> tuple[str, str, int] | None:
    """``scheme://host[:port]`` as (scheme, lowercase host, port); None for anything else (``null``)."""
    try:
        parts = urlsplit(text.strip())
        port = parts.port
    except ValueError:
        return None
    if parts.scheme not in ("http", "https") or not parts.hostname or parts.path not in ("", "/"):
        return None
    return parts.scheme, parts.hostname.lower(), port or (443 if parts.scheme == "https" else 80)


@dataclass(frozen=True)
class Verdict:
    """What to do with one request: pass it to viser (`allow`), or answer `status` with `body`.
    `headers` go on the answer (the login's Set-Cookie and redirect)."""

    allow: bool
    status: int = 200
    reason: str = ""
    headers: tuple[tuple[str, str], ...] = ()


ALLOW = Verdict(True)


@dataclass(frozen=True)
class Gate:
    """The access rules for one app (see the module doc). `token` None: no login (loopback)."""

    host: str = "127.0.0.1"  #: the address the app binds
    token: str | None = None
    #: extra full origins accepted, e.g. ("https://lab-pc:8443",) for a TLS proxy in front
    allowed_origins: frozenset[tuple[str, str, int]] = field(default_factory=frozenset)

    @staticmethod
    def for_host(host: str, *, login: bool | None = None, origins: Iterable[str] = ()) -> Gate:
        """The gate for an app bound to `host`: a fresh token unless loopback (`login` forces it on
        or off). ValueError naming an `origins` entry that is not scheme://host[:port]."""
        parsed = set()
        for o in origins:
            p = parse_origin(o)
            if p is None:
                raise ValueError(
                    f"--allow-origin {o!r}: expected scheme://host[:port], e.g. https://lab-pc:8443"
                )
            parsed.add(p)
        need = (not is_loopback(host)) if login is None else login
        return Gate(host=host, token=new_token() if need else None, allowed_origins=frozenset(parsed))

    def cookie_name(self, port: int) -> str:
        # Cookies are not told apart by port: two apps on one machine must not overwrite each other's.
        return f"eagle_tuner_token_{port}"

    def login_path(self) -> str:
        return f"/?{TOKEN_PARAM}={self.token}" if self.token else "/"

    # -- the decisions ---------------------------------------------------------------------------

    def check(self, path: str, headers: Mapping[str, str], port: int) -> Verdict:
        """Decide one HTTP request to the app's port (`port`: the one it was received on)."""
        if headers.get("Upgrade", "").lower() == "websocket":
            return self._websocket(path, headers, port)
        return self._page(path, headers, port)

    def _own_origin(self, origin: tuple[str, str, int], headers: Mapping[str, str], port: int) -> bool:
        if origin in self.allowed_origins:
            return True
        _, host, oport = origin
        names = set(LOOPBACK_NAMES)
        if self.host.lower() not in WILDCARDS:
            names.add(self.host.lower().strip("[]"))
        if host.strip("[]") in names and oport == port:
            return True
        if self.host.lower() in WILDCARDS and self.token is not None:
            # Served on every interface: the names users type cannot be listed; the page's own
            # origin is the Host it asked for. The token is what keeps a rebinding page out.
            return f"{host}:{oport}" == _host_port(headers.get("Host", ""), origin[0])
        return False

    def _websocket(self, path: str, headers: Mapping[str, str], port: int) -> Verdict:
        origin_text = headers.get("Origin")
        if origin_text is not None:
            origin = parse_origin(origin_text)
            if origin is None or not self._own_origin(origin, headers, port):
                return Verdict(
                    False,
                    403,
                    f"websocket refused: Origin {_short(origin_text)} is not this page's own; "
                    "expected the page served on this port (or an --allow-origin)",
                )
        if self.token is not None and not self._has_token(path, headers, port):
            return Verdict(
                False, 403, "websocket refused: login required (open the login URL printed at start)"
            )
        return ALLOW

    def _page(self, path: str, headers: Mapping[str, str], port: int) -> Verdict:
        if self.token is None:
            return ALLOW
        given = _query_token(path)
        if given is not None:
            if not hmac.compare_digest(given.encode(), self.token.encode()):
                return Verdict(False, 403, "wrong login token: open the login URL printed at start")
            cookie = f"{self.cookie_name(port)}={self.token}; HttpOnly; SameSite=Strict; Path=/"
            return Verdict(False, 303, "logged in", (("Location", "/"), ("Set-Cookie", cookie)))
        if self._cookie_token(headers, port):
            return ALLOW
        return Verdict(
            False,
            403,
            "eagle_tuner: login required. Open the login URL printed where `eagle-tuner app` was "
            "started (http://<host>:<port>/?token=...).",
        )

    def _has_token(self, path: str, headers: Mapping[str, str], port: int) -> bool:
        assert self.token is not None
        given = _query_token(path)
        if given is not None:
            return hmac.compare_digest(given.encode(), self.token.encode())
        return self._cookie_token(headers, port)

    def _cookie_token(self, headers: Mapping[str, str], port: int) -> bool:
        assert self.token is not None
        raw = headers.get("Cookie")
        if not raw:
            return False
        jar: SimpleCookie = SimpleCookie()
        try:
            jar.load(raw)
        except CookieError:
            return False
        morsel = jar.get(self.cookie_name(port))
        return morsel is not None and hmac.compare_digest(morsel.value.encode(), self.token.encode())


def _query_token(path: str) -> str | None:
    query = path.partition("?")[2]
    if not query:
        return None
    values = parse_qs(query).get(TOKEN_PARAM)
    return values[0] if values else None


def _host_port(host_header: str, scheme: str) -> str:
    """A Host header as lowercase host:port (default port by scheme)."""
    p = parse_origin(f"{scheme}://{host_header}")
    return f"{p[1]}:{p[2]}" if p else ""


def _short(text: str, limit: int = 80) -> str:
    text = text.encode("ascii", "replace").decode("ascii")
    return repr(text if len(text) <= limit else text[:limit] + "...")
