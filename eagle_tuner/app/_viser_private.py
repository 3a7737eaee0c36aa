"""Every use of viser's private internals, fenced in this one module (viser is pinned to 1.1.1).

Why they are needed, each a thing viser 1.1 has no public call for:

- `start_server`: the websocket handshake. viser's server (viser/infra/_infra.py) calls
  ``websockets.asyncio.server.serve(..., process_request=viser_http_server)`` from a closure in its
  background thread; the only place to refuse a foreign Origin or a missing login *before* the
  connection is accepted (so no tab, no control, no message ever exists for it) is that
  ``process_request``. `start_server` swaps ``serve`` for a wrapper while the server binds (under a
  lock, restored at once; viser's constructor returns only once bound), and the wrapper puts our
  `Gate` in front of viser's own handler and adds ``ssl=`` for built-in TLS. If viser stops calling
  ``serve`` that way the wrapper is never used, and `start_server` refuses to run (fails closed).
- `guard_text`: every message to a tab is turned into plain data by
  ``viser.infra._messages.Message.as_serializable_dict`` just before msgpack encodes it; a string
  there that msgpack cannot encode (a lone surrogate) made viser's sender raise and drop the
  connection, and as every tab got the same notification, every tab. app/text.py cleans network
  text at its sources; this is the last line, installed once on that method (at send time, since
  viser mutates a queued message's props in place when a handle changes), so one bad string is
  replaced rather than disconnecting anyone. Integers beyond msgpack's 64 bits become floats.
- `limit_uploads`: viser buffers an upload's parts in memory until the declared size arrived, with
  no limit; the app drops a ``FileTransferStartUpload`` declaring more than its limit, at the
  connection's incoming-message dispatch, so the parts that follow are ignored (viser drops parts
  of unknown transfers) and never buffered; the tab is told.
- `run_javascript`: viser's `RunJavascriptMessage` (how it loads plotly) runs web_assets/frame_cap.js.
- `element_id`: a GUI handle's element id (``handle._impl.uuid``), which frame_cap.js needs.

If viser is upgraded, this is the file to re-check against viser/infra/_infra.py and _viser.py.
"""

from __future__ import annotations

import dataclasses
import logging
import re
import threading
from collections.abc import Callable
from typing import Any

import viser
import websockets.asyncio.server as ws_server
from viser import _messages
from viser.infra import _messages as infra_messages
from websockets.datastructures import Headers
from websockets.http11 import Response

_log = logging.getLogger(__name__)  # library code logs; with no handler set, warnings reach stderr

__all__ = ["start_server", "run_javascript", "element_id", "guard_text", "GuardUnavailable"]

_SERVE_LOCK = threading.Lock()
_SURROGATE = re.compile("[\ud800-\udfff]")


class GuardUnavailable(RuntimeError):
    """This viser does not let the app check websocket handshakes: serving would be unguarded."""


def start_server(
    *,
    host: str,
    port: int,
    label: str,
    verbose: bool,
    gate,
    ssl_context=None,
    max_upload_bytes: int | None = None,
    on_upload_refused: Callable[[int, str, int], None] | None = None,
):
    """A started `viser.ViserServer` whose handshakes `gate` (app/access.py) decides first.

    `ssl_context`: an `ssl.SSLContext` to serve https/wss on the same port (None: plain http).
    `max_upload_bytes`: uploads declaring more are dropped before any part is buffered, and
    `on_upload_refused(client_id, filename, size_bytes)` is called (on viser's event loop: quick).
    Raises GuardUnavailable (the server stopped) if viser did not bind through the wrapper.
    """
    real_serve = ws_server.serve
    used: list[bool] = []

    def answer(connection, request):
        try:
            port_here = connection.local_address[1]
        except (AttributeError, IndexError, TypeError):
            port_here = -1
        verdict = gate.check(request.path, request.headers, port_here)
        if verdict.allow:
            return None
        if verdict.status >= 400:
            _note_refusal(connection, verdict.reason)
        body = (verdict.reason + "\n").encode()
        headers = Headers(verdict.headers)
        headers["Content-Type"] = "text/plain; charset=utf-8"
        headers["Content-Length"] = str(len(body))
        return Response(verdict.status, _REASONS.get(verdict.status, "Refused"), headers, body)

    def serve(handler, *args, process_request=None, **kwargs):
        if getattr(handler, "__qualname__", "").startswith("WebsockServer._background_worker"):
            inner = process_request

            def guarded(connection, request):
                refused = answer(connection, request)
                if refused is not None:
                    return refused
                return inner(connection, request) if inner is not None else None

            process_request = guarded
            if ssl_context is not None:
                kwargs["ssl"] = ssl_context
            used.append(True)
        return real_serve(handler, *args, process_request=process_request, **kwargs)

    with _SERVE_LOCK:
        ws_server.serve = serve  # type: ignore[assignment,misc]  # the patch: websockets' serve is a class, ours a function
        try:
            server = viser.ViserServer(host=host, port=port, label=label, verbose=verbose)
        finally:
            ws_server.serve = real_serve  # type: ignore[misc]  # restores websockets' class; mypy refuses assigning to a type
    if not used:
        server.stop()
        raise GuardUnavailable(
            f"viser {viser.__version__} did not start its websocket through the guarded handshake; "
            "refusing to serve a page that any web site could drive (expected viser 1.1.1)"
        )
    _guard_connections(server, max_upload_bytes, on_upload_refused)
    return server


_REASONS = {303: "See Other", 403: "Forbidden"}
_refusals = {"count": 0}
_refusal_lock = threading.Lock()


def _note_refusal(connection, reason: str) -> None:
    """One line for the first refusals, then every 100th: a flood must not flood the terminal."""
    with _refusal_lock:
        _refusals["count"] += 1
        n = _refusals["count"]
    if n <= 5 or n % 100 == 0:
        try:
            peer = connection.remote_address[0]
        except (AttributeError, IndexError, TypeError):
            peer = "?"
        _log.warning("refused a request from %s: %s (%d refused so far)", peer, reason, n)


def refusals() -> int:
    """How many requests the gates refused in this process (tests, logs)."""
    with _refusal_lock:
        return _refusals["count"]


# -- text that msgpack cannot encode -------------------------------------------------------------


_PLAIN = (int, float, bool, bytes, type(None))


def _clean(obj: Any, depth: int = 0) -> Any:
    """`obj` with lone surrogates in its strings replaced by U+FFFD; the same object if none.
    Cheap on what the page gets most (poses, arrays, ASCII text): about 2-10 us a message."""
    if isinstance(obj, str):
        return obj if obj.isascii() or not _SURROGATE.search(obj) else _SURROGATE.sub("\ufffd", obj)
    if type(obj) is int and not -(2**63) <= obj < 2**64:  # msgpack's integers end there
        return float(obj) if obj.bit_length() < 1000 else (float("inf") if obj > 0 else float("-inf"))
    if isinstance(obj, _PLAIN) or depth > 6:
        return obj
    if isinstance(obj, dict):
        changed = None
        for k, v in obj.items():
            c = _clean(v, depth + 1)
            if c is not v:
                changed = changed or dict(obj)
                changed[k] = c
        return obj if changed is None else changed
    if isinstance(obj, (list, tuple)):
        if not obj or type(obj[0]) is float:  # a pose, a color: nothing to clean
            if all(type(v) is float for v in obj):
                return obj
        items = [_clean(v, depth + 1) for v in obj]
        if all(a is b for a, b in zip(items, obj)):
            return obj
        return items if isinstance(obj, list) else tuple(items)
    fields = getattr(type(obj), "__dataclass_fields__", None)
    if fields is not None:
        changes = {}
        for name, f in fields.items():
            if not f.init:
                continue
            v = getattr(obj, name)
            if isinstance(v, _PLAIN) and type(v) is not int:
                continue
            c = _clean(v, depth + 1)
            if c is not v:
                changes[name] = c
        return dataclasses.replace(obj, **changes) if changes else obj
    return obj


_guard_lock = threading.Lock()


def guard_text() -> None:
    """Install the send-time guard (module doc) once per process; idempotent."""
    with _guard_lock:
        original = infra_messages.Message.as_serializable_dict
        if getattr(original, "__eagle_guarded__", False):
            return

        def as_serializable_dict(self, binary_buffers=None):
            out = original(self, binary_buffers)
            try:
                return _clean(out)
            except Exception:  # noqa: BLE001 - never lose a message to the guard itself
                return out

        as_serializable_dict.__eagle_guarded__ = True  # type: ignore[attr-defined]  # marker against a double patch; mypy allows no attributes on a def
        as_serializable_dict.__wrapped__ = original  # type: ignore[attr-defined]  # functools' unwrap convention, same reason
        infra_messages.Message.as_serializable_dict = as_serializable_dict  # type: ignore[method-assign]  # the patch of viser's method


def limit_uploads(handle_incoming, max_bytes: int, on_refused=None):
    """viser's incoming-message dispatch, dropping uploads that declare more than `max_bytes`."""

    async def guarded(client_id, message) -> None:
        if isinstance(message, _messages.FileTransferStartUpload) and message.size_bytes > max_bytes:
            if on_refused is not None:
                try:
                    on_refused(int(client_id), str(message.filename), int(message.size_bytes))
                except Exception:  # noqa: BLE001 - a failed notice must not break the dispatch
                    pass
            return
        await handle_incoming(client_id, message)

    return guarded


def _guard_connections(server, max_upload_bytes, on_upload_refused) -> None:
    ws = server._websock_server
    guard_text()
    if max_upload_bytes is not None:
        ws._handle_incoming_message = limit_uploads(
            ws._handle_incoming_message, max_upload_bytes, on_upload_refused
        )

    if max_upload_bytes is None:
        return

    async def on_connect(conn) -> None:
        # First of viser's own connect callbacks: before its ClientHandle (and our Tab) exist.
        conn._handle_incoming_message = limit_uploads(
            conn._handle_incoming_message, max_upload_bytes, on_upload_refused
        )

    ws._client_connect_cb.insert(0, on_connect)


# -- small internals used by the page's script and its element ids -------------------------------


def run_javascript(client, source: str) -> bool:
    """Run `source` in one browser tab; False (one line said) with a viser that has no such message."""
    try:
        client.gui._websock_interface.queue_message(_messages.RunJavascriptMessage(source=source))
    except AttributeError as e:  # a viser without this message or queue: no script
        _log.warning("page script unavailable with this viser (%s)", e)
        return False
    return True


def element_id(handle) -> str:
    """The element id viser gives a GUI handle in the page's DOM."""
    return handle._impl.uuid
