"""A client of Foxglove's WebSocket protocol for the tests (the messages of foxglove.websocket.v1
under the subprotocol name foxglove.sdk.v1, which foxglove-sdk's server asks for), written with
the `websockets` package: it reads the advertised channels, subscribes, and decodes the binary
message frames (opcode 1, subscription id u32, log time u64 ns, payload)."""

from __future__ import annotations

import json
import struct
import time

from websockets.sync.client import connect

from eagle_tuner.link.foxglove_live import SUBPROTOCOL

__all__ = ["FoxgloveClient"]


class FoxgloveClient:
    """The client side of foxglove.websocket.v1, enough to subscribe and receive message data."""

    def __init__(self, url: str, timeout: float = 30.0):
        self.ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=timeout, max_size=2**24)
        self.channels: dict[str, dict] = {}  # topic -> the advertised channel
        self.server_info: dict | None = None
        self._subs: dict[int, str] = {}  # subscription id -> topic

    def _read(self, timeout: float):
        msg = self.ws.recv(timeout=timeout)
        if isinstance(msg, str):
            op = json.loads(msg)
            if op.get("op") == "serverInfo":
                self.server_info = op
            elif op.get("op") == "advertise":
                for ch in op["channels"]:
                    self.channels[ch["topic"]] = ch
            elif op.get("op") == "unadvertise":
                gone = set(op["channelIds"])
                self.channels = {t: c for t, c in self.channels.items() if c["id"] not in gone}
            return None
        assert msg[0] == 0x01, f"binary opcode {msg[0]}: expected 1 (message data)"
        sub, log_ns = struct.unpack_from("<IQ", msg, 1)
        return self._subs[sub], log_ns, json.loads(msg[13:])

    def wait_channel(self, topic: str, timeout: float) -> dict:
        end = time.monotonic() + timeout
        while topic not in self.channels:
            left = end - time.monotonic()
            assert left > 0, f"{topic} not advertised within {timeout} s; seen {sorted(self.channels)}"
            try:
                self._read(left)
            except TimeoutError:
                pass
        return self.channels[topic]

    def subscribe(self, topic: str, sub_id: int) -> None:
        self._subs[sub_id] = topic
        ch = self.channels[topic]
        self.ws.send(
            json.dumps({"op": "subscribe", "subscriptions": [{"id": sub_id, "channelId": ch["id"]}]})
        )

    def messages(self, count: int, timeout: float) -> list[tuple[str, int, dict]]:
        out: list = []
        end = time.monotonic() + timeout
        while len(out) < count and time.monotonic() < end:
            try:
                m = self._read(max(0.01, end - time.monotonic()))
            except TimeoutError:
                break
            if m is not None:
                out.append(m)
        return out

    def close(self) -> None:
        self.ws.close()
