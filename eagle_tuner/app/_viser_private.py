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
- `limit_uploads` / `UploadLedger`: viser buffers an upload's parts in memory until every part
  arrived, comparing them with neither the declared size nor any limit (declare 1000 bytes, send
  300 parts of 1 MiB and never the last: +300 MB held). The app judges every upload message at the
  incoming-message dispatch, before viser's handler sees it (the server's, for controls of
  ``server.gui``, and each connection's, for ``client.gui``): a start declaring more than the limit,
  too many parts for its size, or more than the limit together with the tab's other unfinished
  uploads is dropped (viser then ignores its parts); a part is counted against its start's declared
  size, and the first one beyond it drops the transfer and frees what viser buffered of it
  (``GuiApi._current_file_upload_states``, found through the dispatcher's registered handlers).
  The tab is told each time.
- `handshake_session`: which browser session a tab belongs to (app/drafts.py binds drafts to it).
  viser keeps each websocket (``WebsockServer._live_connections``) with its handshake request, whose
  cookie is the session the app's page gave the browser; the page's HTML responses get that cookie
  in the same ``process_request`` wrapper (`_give_session`), as viser's HTTP handler builds no
  headers of ours.
- `run_javascript`: viser's `RunJavascriptMessage` (how it loads plotly) runs web_assets/frame_cap.js.
- `element_id`: a GUI handle's element id (``handle._impl.uuid``), which frame_cap.js needs.
- `backlog`: what the server holds for one tab (its per-client buffer and socket write buffer),
  which viser does not report; for the tests and benchmarks of app/pacing.py.

If viser is upgraded, this is the file to re-check against viser/infra/_infra.py and _viser.py.
"""

from __future__ import annotations

import dataclasses
import logging
import re
import ssl
import threading
from collections.abc import Callable, Coroutine
from typing import TYPE_CHECKING, Any

import viser
import websockets.asyncio.server as ws_server
from viser import _messages
from viser.infra import _messages as infra_messages
from websockets.datastructures import Headers
from websockets.http11 import Response

from .access import session_cookie, set_session_cookie

if TYPE_CHECKING:
    from viser._gui_handles import _GuiHandle
    from viser.infra import WebsockClientConnection, WebsockMessageHandler
    from websockets.asyncio.server import ServerConnection
    from websockets.http11 import Request

    from .access import Gate

    #: viser's incoming-message dispatch (WebsockMessageHandler._handle_incoming_message)
    Dispatch = Callable[[Any, infra_messages.Message], Coroutine[Any, Any, None]]
    #: websockets' process_request hook as viser's server gives it (synchronous)
    ProcessRequest = Callable[[ServerConnection, Request], Response | None]

_log = logging.getLogger(__name__)  # library code logs; with no handler set, warnings reach stderr

__all__ = [
    "start_server",
    "run_javascript",
    "element_id",
    "guard_text",
    "GuardUnavailable",
    "UploadLedger",
    "upload_ledger",
    "MIN_PART_BYTES",
    "handshake_session",
    "backlog",
]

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
    gate: Gate,
    ssl_context: ssl.SSLContext | None = None,
    max_upload_bytes: int | None = None,
    on_upload_refused: Callable[[int, str, str], None] | None = None,
) -> viser.ViserServer:
    """A started `viser.ViserServer` whose handshakes `gate` (app/access.py) decides first.

    `ssl_context`: an `ssl.SSLContext` to serve https/wss on the same port (None: plain http).
    `max_upload_bytes`: every upload on the page is bounded by it, by what arrives (`UploadLedger`);
    `on_upload_refused(client_id, filename, reason)` is called for each one refused or dropped (on
    viser's event loop: quick).
    Raises GuardUnavailable (the server stopped) if viser did not bind through the wrapper.
    """
    real_serve = ws_server.serve
    used: list[bool] = []

    def answer(connection: ServerConnection, request: Request) -> Response | None:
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

    # Any: websockets' serve arguments as viser passes them, handed on unchanged.
    def serve(
        handler: Callable[..., Any], *args: Any, process_request: ProcessRequest | None = None, **kwargs: Any
    ) -> ws_server.serve:
        if getattr(handler, "__qualname__", "").startswith("WebsockServer._background_worker"):
            inner = process_request

            def guarded(connection: ServerConnection, request: Request) -> Response | None:
                refused = answer(connection, request)
                if refused is not None:
                    return refused
                response = inner(connection, request) if inner is not None else None
                if response is not None:
                    _give_session(connection, request, response, secure=ssl_context is not None)
                return response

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


def _give_session(
    connection: ServerConnection, request: Request, response: Response, *, secure: bool
) -> None:
    """A page (HTML) sent to a browser without a session gets one (app/access.py): the cookie its
    websocket then carries, to which app/drafts.py binds the tab's draft."""
    if response.status_code != 200 or not response.headers.get("Content-Type", "").startswith("text/html"):
        return
    try:
        port_here = connection.local_address[1]
    except (AttributeError, IndexError, TypeError):
        return
    if session_cookie(request.headers, port_here) is None:
        response.headers["Set-Cookie"] = set_session_cookie(port_here, secure=secure)


def handshake_session(client: viser.ClientHandle) -> str | None:
    """The browser session (cookie value, app/access.py) of a viser client's websocket handshake,
    None when it carried none (a program, or a browser refusing cookies)."""
    try:
        ws = client._viser_server._websock_server
        connection = ws._live_connections.get(client.client_id)
        if connection is None or connection.request is None:
            return None
        return session_cookie(connection.request.headers, connection.local_address[1])
    except (AttributeError, IndexError, TypeError):
        return None


_REASONS = {303: "See Other", 403: "Forbidden"}
_refusals = {"count": 0}
_refusal_lock = threading.Lock()


def _note_refusal(connection: ServerConnection, reason: str) -> None:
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

        def as_serializable_dict(
            self: infra_messages.Message, binary_buffers: list[memoryview] | None = None
        ) -> dict[str, Any]:
            out = original(self, binary_buffers)
            try:
                return _clean(out)
            except Exception:  # noqa: BLE001 - never lose a message to the guard itself
                return out

        as_serializable_dict.__eagle_guarded__ = True  # type: ignore[attr-defined]  # marker against a double patch; mypy allows no attributes on a def
        as_serializable_dict.__wrapped__ = original  # type: ignore[attr-defined]  # functools' unwrap convention, same reason
        infra_messages.Message.as_serializable_dict = as_serializable_dict  # type: ignore[method-assign]  # the patch of viser's method


# -- uploads: bounded by what arrives -------------------------------------------------------------


def _upload_guis(dispatcher: WebsockMessageHandler) -> list[viser.GuiApi]:
    """The GuiApis that buffer uploads for `dispatcher` (viser's server or one connection): the
    owners of its FileTransferStartUpload handlers (bound methods of GuiApi)."""
    out = []
    for cb in dispatcher._incoming_handlers.get(_messages.FileTransferStartUpload, ()):
        gui = getattr(cb, "__self__", None)
        if gui is not None and hasattr(gui, "_current_file_upload_states"):
            out.append(gui)
    return out


@dataclasses.dataclass
class _Transfer:
    gui: Any  #: the GuiApi buffering it (viser's `_current_file_upload_states[transfer_uuid]`)
    tid: str  #: the transfer's id
    filename: str
    declared: int  #: bytes the start message declared
    part_count: int
    arrived: int = 0  #: bytes of the parts passed to viser so far
    seen: set[int] = dataclasses.field(default_factory=set)


#: The smallest mean part an upload may declare: a start whose part_count exceeds
#: size / MIN_PART_BYTES + 1 is refused (viser's client sends 512 KiB parts; a million empty
#: parts would fill viser's index of parts with nothing the size limit counts).
MIN_PART_BYTES = 1024


class UploadLedger:
    """What the uploads of one server may still send, decided before viser buffers a part.

    Per transfer: the bytes that arrived against the size its start declared; the first part that
    would go beyond it drops the transfer (viser's buffer for it is freed at once) and the tab is
    told. Per client: the declared sizes of its unfinished uploads add up to at most `max_bytes`,
    so many small declarations cannot add up to more. On viser's event loop only (one thread)."""

    def __init__(self, max_bytes: int, on_refused: Callable[[int, str, str], None] | None = None):
        self.max_bytes = max_bytes
        self._on_refused = on_refused
        self._transfers: dict[tuple[int, str], _Transfer] = {}
        self._in_flight: dict[int, int] = {}  # client id -> declared bytes of its unfinished uploads
        self.dropped = 0  #: transfers dropped after their start was accepted (tests, logs)
        self.refused = 0  #: starts refused

    def in_flight(self, client_id: int) -> int:
        """Declared bytes of `client_id`'s unfinished uploads (tests)."""
        return self._in_flight.get(client_id, 0)

    def transfers(self) -> int:
        """Unfinished uploads being counted (tests)."""
        return len(self._transfers)

    def _tell(self, client_id: int, filename: str, reason: str) -> None:
        if self._on_refused is None:
            return
        try:
            self._on_refused(client_id, filename, reason)
        except Exception:  # noqa: BLE001 - a failed notice must not break the dispatch
            pass

    def _forget(self, key: tuple[int, str]) -> _Transfer | None:
        tr = self._transfers.pop(key, None)
        if tr is not None:
            left = self._in_flight.get(key[0], 0) - tr.declared
            if left > 0:
                self._in_flight[key[0]] = left
            else:
                self._in_flight.pop(key[0], None)
        return tr

    def start(
        self, client_id: int, message: _messages.FileTransferStartUpload, guis: list[viser.GuiApi]
    ) -> bool:
        """Whether viser may see this FileTransferStartUpload (False: refused, the tab told)."""
        uuid = message.source_component_uuid
        owner = next((g for g in guis if uuid in g._gui_input_handle_from_uuid), None)
        if owner is None:
            return True  # not this dispatcher's control: viser ignores it too
        name = str(message.filename)[:200]
        size, parts, tid = message.size_bytes, message.part_count, message.transfer_uuid
        if type(tid) is not str:
            self.refused += 1
            self._tell(client_id, name, f"transfer id {str(tid)[:40]!r}: expected text")
            return False
        key = (client_id, tid)
        self._forget(key)  # a start reusing a transfer id replaces it (viser's buffer does too)
        reason = None
        if type(size) is not int or type(parts) is not int or size < 0 or parts < 0:
            reason = f"size {size!r} B in {parts!r} parts: expected whole numbers"
        elif size > self.max_bytes:
            reason = f"is {size / 2**20:.1f} MiB; expected at most {self.max_bytes // 2**20} MiB"
        elif parts > size // MIN_PART_BYTES + 1:
            reason = (
                f"declares {size} B in {parts} parts; expected parts of {MIN_PART_BYTES} B or more "
                f"(at most {size // MIN_PART_BYTES + 1} parts)"
            )
        elif self.in_flight(client_id) + size > self.max_bytes:
            reason = (
                f"is {size / 2**20:.1f} MiB while {self.in_flight(client_id) / 2**20:.1f} MiB of this "
                f"tab's other uploads are still arriving; expected at most {self.max_bytes // 2**20} MiB in all"
            )
        if reason is not None:
            self.refused += 1
            self._tell(client_id, name, reason)
            return False
        self._transfers[key] = _Transfer(owner, tid, name, size, parts)
        self._in_flight[client_id] = self.in_flight(client_id) + size
        return True

    def part(self, client_id: int, message: _messages.FileTransferPart, guis: list[viser.GuiApi]) -> bool:
        """Whether viser may buffer this FileTransferPart (False: ignored, or its transfer dropped)."""
        tid = message.transfer_uuid
        if type(tid) is not str:
            return False  # no start with such an id was let through
        key = (client_id, tid)
        tr = self._transfers.get(key)
        if tr is None or not any(g is tr.gui for g in guis):
            return True  # a transfer viser does not know (it ignores the part) or another dispatcher's
        index, content = message.part_index, message.content
        if type(index) is not int or not 0 <= index < tr.part_count or index in tr.seen:
            return False  # viser would ignore it too; never let it count
        if not isinstance(content, bytes) or tr.arrived + len(content) > tr.declared:
            self.drop(key, f"sent more than the {tr.declared} B it declared; dropped")
            return False
        tr.arrived += len(content)
        tr.seen.add(index)
        if len(tr.seen) == tr.part_count:
            if tr.arrived != tr.declared:
                self.drop(key, f"sent {tr.arrived} B in all, not the {tr.declared} B it declared; dropped")
                return False
            self._forget(key)  # complete: viser assembles it and frees its buffer
        return True

    def drop(self, key: tuple[int, str], reason: str) -> None:
        """Forget an upload and free what viser buffered of it; the tab is told `reason`."""
        tr = self._forget(key)
        if tr is None:
            return
        tr.gui._current_file_upload_states.pop(tr.tid, None)
        self.dropped += 1
        self._tell(key[0], tr.filename, reason)

    def forget_client(self, client_id: int) -> None:
        """A closed connection: viser drops its buffers, the ledger its counts."""
        for key in [k for k in self._transfers if k[0] == client_id]:
            tr = self._forget(key)
            if tr is not None:  # viser frees a client's buffers only once it had a ClientHandle
                tr.gui._current_file_upload_states.pop(tr.tid, None)


def limit_uploads(
    handle_incoming: Dispatch, dispatcher: WebsockMessageHandler, ledger: UploadLedger
) -> Dispatch:
    """viser's incoming-message dispatch of `dispatcher` (the server, or one connection), with the
    upload messages judged by `ledger` first: what it refuses never reaches viser's buffers."""

    async def guarded(client_id: Any, message: infra_messages.Message) -> None:  # Any: viser's ClientId
        if isinstance(message, _messages.FileTransferStartUpload):
            if not ledger.start(int(client_id), message, _upload_guis(dispatcher)):
                return
        elif isinstance(message, _messages.FileTransferPart):
            if not ledger.part(int(client_id), message, _upload_guis(dispatcher)):
                return
        await handle_incoming(client_id, message)

    return guarded


def _guard_connections(
    server: viser.ViserServer,
    max_upload_bytes: int | None,
    on_upload_refused: Callable[[int, str, str], None] | None,
) -> None:
    ws = server._websock_server
    guard_text()
    if max_upload_bytes is None:
        return
    ledger = UploadLedger(max_upload_bytes, on_upload_refused)
    server._eagle_upload_ledger = ledger  # tests read its counts through upload_ledger()
    ws._handle_incoming_message = limit_uploads(ws._handle_incoming_message, ws, ledger)  # type: ignore[method-assign,assignment]  # the patch of viser's dispatch (an instance attribute over its method)

    async def on_connect(conn: WebsockClientConnection) -> None:
        # First of viser's own connect callbacks: before its ClientHandle (and our Tab) exist.
        conn._handle_incoming_message = limit_uploads(conn._handle_incoming_message, conn, ledger)  # type: ignore[method-assign,assignment]  # the patch of viser's dispatch (an instance attribute over its method), per connection

    def on_disconnect(conn: WebsockClientConnection) -> None:
        ledger.forget_client(int(conn.client_id))

    ws._client_connect_cb.insert(0, on_connect)
    ws._client_disconnect_cb.append(on_disconnect)


def upload_ledger(server: viser.ViserServer) -> UploadLedger | None:
    """The upload ledger `start_server` installed (None without an upload limit)."""
    return getattr(server, "_eagle_upload_ledger", None)


# -- small internals used by the page's script and its element ids -------------------------------


def run_javascript(client: viser.ClientHandle, source: str) -> bool:
    """Run `source` in one browser tab; False (one line said) with a viser that has no such message."""
    try:
        client.gui._websock_interface.queue_message(_messages.RunJavascriptMessage(source=source))
    except AttributeError as e:  # a viser without this message or queue: no script
        _log.warning("page script unavailable with this viser (%s)", e)
        return False
    return True


def element_id(handle: _GuiHandle[Any]) -> str:
    """The element id viser gives a GUI handle in the page's DOM."""
    return handle._impl.uuid


def backlog(server: viser.ViserServer, client_id: int) -> tuple[int, int]:
    """What the server holds for one tab, not yet taken by its websocket: (messages in viser's
    per-client buffer, bytes in the connection's write buffer); (0, 0) for a tab that is gone.
    viser keeps only the newest of each element's property updates in that buffer, and its sender
    waits for the socket to drain, so both stay bounded for a tab that never reads
    (tests/test_app_pacing.py checks it). Read from ``WebsockServer._client_state_from_id`` and
    ``_live_connections`` (the websockets ServerConnection's asyncio transport)."""
    ws = server._websock_server
    state = ws._client_state_from_id.get(client_id)
    conn = ws._live_connections.get(client_id)
    messages = 0 if state is None else len(state.message_buffer.message_from_id)
    transport = getattr(conn, "transport", None)
    written = 0 if transport is None or transport.is_closing() else int(transport.get_write_buffer_size())
    return messages, written
