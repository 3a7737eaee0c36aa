"""Live telemetry in Foxglove: the vehicles' topics served over Foxglove's WebSocket protocol.

`FoxgloveBridge(host, port)` starts the `foxglove-sdk` WebSocket server (the SDK's own server,
in its own `foxglove.Context` so that two bridges in one process do not share channels) and
advertises, per vehicle it is given samples of, the same channels an MCAP recording has
(link/recorder.py): ``<prefix>/<vehicle>/telemetry`` with the ``eagle.telemetry/1`` JSON Schema and
``<prefix>/<vehicle>/gains/active`` with ``eagle.gains/1`` (protocol.schemas), message encoding
``json``. Foxglove (the app or desktop) connects to ``ws://HOST:PORT`` and plots the fields by name,
as it does a recording.

The protocol is Foxglove's WebSocket protocol, whose messages are those of
``foxglove.websocket.v1``; foxglove-sdk 0.30 negotiates it under the subprotocol's current name
``foxglove.sdk.v1`` only, so a client that asks for the old name alone (an old Foxglove Studio, an
old Lichtblick) is refused at the handshake.

It is a sink like the recorder: `write_telemetry(tm)` per received sample (the telemetry CLI's
loop, the app's feed pump) and `write_gains(vehicle, gainset)`. A message is encoded only while a
client is subscribed to its channel (`Channel.has_sinks`), so an idle bridge costs one check per
sample. The active gains change seldom: a client that subscribes to them later gets the newest set
with the next sample the bridge handles (the protocol itself keeps no last message). Bad input is
never fatal: a sample the protocol's encoder refuses, or whose vehicle name is not a key chunk, is
counted in ``skipped`` (the first reason in ``last_skip``) and left out.

Channels known in advance (``vehicles=``, the telemetry command's one vehicle) are made before the
server starts: foxglove-sdk 0.30 sometimes advertises a channel made while a client's handshake is
under way and then answers that client's subscription with "Unknown channel ID" (seen about one
run in three of the telemetry command, a client connecting as the first sample arrived). A channel
that appears later (a vehicle the app discovers) can still meet that race; the client then sees the
topic without data until it reconnects.

Binds 127.0.0.1 by default; another host only where the caller asks (`allow_remote`), since the
protocol has no authentication: anyone who reaches the port sees the telemetry.
"""

from __future__ import annotations

import ipaddress
import threading
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import foxglove

from ..core.errors import FieldError
from ..protocol.messages import TELEMETRY, Keys, MessageError, Telemetry, encode
from ..protocol.schemas import GAINS_SCHEMA, TELEMETRY_SCHEMA

if TYPE_CHECKING:
    from foxglove.websocket import ChannelView, Client

__all__ = ["FoxgloveBridge", "FoxgloveError", "parse_address", "DEFAULT_ADDRESS", "SUBPROTOCOL"]

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765  #: Foxglove's own default port
DEFAULT_ADDRESS = f"{DEFAULT_HOST}:{DEFAULT_PORT}"
#: The WebSocket subprotocol a client asks for (the foxglove.websocket.v1 messages under their
#: current name; foxglove-sdk 0.30 accepts only this one).
SUBPROTOCOL = "foxglove.sdk.v1"


class FoxgloveError(FieldError, ValueError):
    """A bad bridge option: the field, the value and what was expected."""

    _show = staticmethod(lambda value: ascii(value)[:80])


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def parse_address(text: str | None, *, allow_remote: bool = False) -> tuple[str, int]:
    """(host, port) of "HOST:PORT", ":PORT", "PORT" or None (the default 127.0.0.1:8765).

    Parameters
    ----------
    text : str or None
        The address; port 0 picks a free one.
    allow_remote : bool
        Accept a host that is not loopback (the protocol has no login: module doc).

    Returns
    -------
    (str, int)
        Host and port.

    Raises
    ------
    FoxgloveError
        On a port outside 0..65535, an empty host, or a remote host without `allow_remote`.
    """
    if text is None or text == "":
        return DEFAULT_HOST, DEFAULT_PORT
    host, sep, port_s = text.rpartition(":")
    if not sep:
        host, port_s = "", text
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_s)
    except ValueError:
        raise FoxgloveError("foxglove", text, "HOST:PORT, :PORT or PORT with a port in 0..65535") from None
    if not 0 <= port <= 65535:
        raise FoxgloveError("foxglove port", port, "0..65535 (0 picks a free port)")
    if not allow_remote and not _is_loopback(host):
        raise FoxgloveError(
            "foxglove host",
            host,
            "a loopback address such as 127.0.0.1 (give --allow-remote to serve other machines: "
            "the protocol has no login)",
        )
    return host, port


class _Subscriptions(foxglove.ServerListener):
    """Notes the topics a client subscribes to (called on the SDK's thread: only a set is touched)."""

    def __init__(self) -> None:
        self.fresh: set[str] = set()
        self.lock = threading.Lock()

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        with self.lock:
            self.fresh.add(str(channel.topic))

    def take(self) -> set[str]:
        with self.lock:
            out, self.fresh = self.fresh, set()
            return out


class FoxgloveBridge:
    """``with FoxgloveBridge("127.0.0.1", 0) as fx: fx.write_telemetry(tm)`` (module doc).

    Thread-safe: the app's feed pumps of several vehicles may call it at once.
    """

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        *,
        prefix: str = "eagle",
        name: str = "eagle_tuner",
        allow_remote: bool = False,
        vehicles: tuple[str, ...] = (),
    ):
        host, port = parse_address(f"{host}:{port}", allow_remote=allow_remote)
        self.prefix = prefix
        self._ctx = foxglove.Context()
        self._lock = threading.Lock()
        self._channels: dict[str, foxglove.Channel] = {}
        self._keys: dict[str, Keys] = {}
        self._gains: dict[str, tuple[bytes, int]] = {}  #: topic -> the newest gains (encoded, ns)
        self._subs = _Subscriptions()
        self.messages = 0  #: messages sent to a subscribed client
        self.idle = 0  #: samples received while nobody was subscribed to their channel
        self.skipped = 0
        self.last_skip = ""
        self._closed = False
        try:
            for v in vehicles:
                keys = self._keys_of(v)
                self._channel(keys.telemetry, "telemetry")
                self._channel(keys.gains_active, "gains")
        except (MessageError, ValueError) as e:
            raise FoxgloveError("vehicle", v, f"a vehicle name that is one key chunk ({e})") from None
        try:
            self._server = foxglove.start_server(
                name=name,
                host=host,
                port=port,
                context=self._ctx,
                server_listener=self._subs,
                message_backlog_size=4096,
            )
        except Exception as e:  # the SDK raises its own error for a port in use
            raise FoxgloveError("foxglove address", f"{host}:{port}", f"a free port to bind ({e})") from None
        self.host = host
        self.port = int(self._server.port)

    @property
    def url(self) -> str:
        """The WebSocket URL a Foxglove client opens (ws://host:port)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def _channel(self, topic: str, kind: str) -> foxglove.Channel:
        ch = self._channels.get(topic)
        if ch is None:
            schema = foxglove.Schema(
                name=TELEMETRY if kind == "telemetry" else "eagle.gains/1",
                encoding="jsonschema",
                data=encode(TELEMETRY_SCHEMA if kind == "telemetry" else GAINS_SCHEMA),
            )
            ch = foxglove.Channel(topic, schema=schema, message_encoding="json", context=self._ctx)
            self._channels[topic] = ch
        return ch

    def _keys_of(self, vehicle: str) -> Keys:
        keys = self._keys.get(vehicle)
        if keys is None:
            keys = self._keys[vehicle] = Keys(self.prefix, vehicle)
        return keys

    def _skip(self, e: Exception) -> bool:
        self.skipped += 1
        if not self.last_skip:
            self.last_skip = str(e)[:200]
        return False

    def channels(self) -> list[str]:
        """The topics advertised so far."""
        with self._lock:
            return sorted(self._channels)

    def _resend_gains(self) -> None:
        """The newest gains again on every gains channel a client subscribed to since the last call."""
        for topic in self._subs.take():
            held = self._gains.get(topic)
            if held is not None:
                self._channels[topic].log(held[0], log_time=held[1])
                self.messages += 1

    def write_telemetry(self, tm: Telemetry) -> bool:
        """Serve one sample (False, counted, if it cannot be encoded: module doc)."""
        with self._lock:
            if self._closed:
                return False
            self._resend_gains()
            try:
                ch = self._channel(self._keys_of(tm.vehicle).telemetry, "telemetry")
                if not ch.has_sinks():
                    self.idle += 1
                    return True
                data = encode(tm.message())
            except (MessageError, ValueError, TypeError) as e:
                return self._skip(e)
            ch.log(data, log_time=int((tm.recv or time.time()) * 1e9))
            self.messages += 1
            return True

    def write_gains(self, vehicle: str, gainset: Mapping[str, Any], *, t: float | None = None) -> bool:
        """Serve an active GainSet (False, counted, if it cannot be encoded)."""
        with self._lock:
            if self._closed:
                return False
            try:
                topic = self._keys_of(vehicle).gains_active
                ch = self._channel(topic, "gains")
                data = encode(dict(gainset))
            except (MessageError, ValueError, TypeError) as e:
                return self._skip(e)
            ns = int((time.time() if t is None else t) * 1e9)
            self._gains[topic] = (data, ns)
            ch.log(data, log_time=ns)
            self.messages += 1
            return True

    def close(self) -> None:
        """Stop the server and close the channels (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            channels, self._channels = list(self._channels.values()), {}
        for ch in channels:
            ch.close()
        self._server.stop()

    def __enter__(self) -> FoxgloveBridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
