"""The app's live telemetry in Foxglove (`eagle-tuner app --foxglove [HOST:PORT]`).

`LiveFoxglove(hub, host, port)` runs one link.foxglove_live.FoxgloveBridge for the page's link: every
vehicle the link sees alive gets its telemetry feed attached to the bridge (the feed's pump writes
each drained sample to it, as it does to a recording), and its active gains are served whenever
their id changes (asked for once when the vehicle appears, then read from the link's cache, which
gains/active keeps current). A thread looks for new vehicles
every `SCAN_S`; a vehicle that goes away keeps its channel (Foxglove shows where it stopped).
"""

from __future__ import annotations

import logging
import threading
from typing import TYPE_CHECKING, Protocol

from ..link.foxglove_live import FoxgloveBridge

if TYPE_CHECKING:  # Protocols, not app.linkhub's classes: the hub starts this bridge (no import circle)

    class _Prefixed(Protocol):
        @property
        def prefix(self) -> str: ...

    class _Feed(Protocol):
        def attach(self, sink: FoxgloveBridge, *, history: bool = False) -> None: ...
        def detach(self, sink: FoxgloveBridge) -> None: ...

    class FeedHub(Protocol):
        """What the bridge uses of the page's link (app/linkhub.py's LinkHub)."""

        @property
        def client(self) -> _Prefixed: ...
        def vehicles(self) -> list[str]: ...
        def feed(self, name: str) -> _Feed: ...
        def active_gains(self, name: str, *, refresh: bool = False, timeout: float = 1.0) -> dict | None: ...


__all__ = ["LiveFoxglove", "SCAN_S"]

SCAN_S = 0.5  #: how often the bridge looks for vehicles that came alive and gains that changed
log = logging.getLogger(__name__)


class LiveFoxglove:
    """The bridge of the module doc, bound on construction (FoxgloveError if it cannot bind)."""

    def __init__(
        self,
        hub: FeedHub,
        host: str,
        port: int,
        *,
        allow_remote: bool = False,
        vehicles: tuple[str, ...] = (),
    ) -> None:
        self.hub = hub
        # the embedded vehicle's channels before the server starts (link/foxglove_live.py: a channel
        # made during a client's handshake may be answered "Unknown channel ID")
        self.bridge = FoxgloveBridge(
            host, port, prefix=hub.client.prefix, allow_remote=allow_remote, vehicles=vehicles
        )
        self._attached: set[str] = set()
        self._gains_ids: dict[str, str] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="eagle-foxglove", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        """ws://host:port, what Foxglove opens."""
        return self.bridge.url

    def vehicles(self) -> list[str]:
        """The vehicles whose telemetry the bridge serves."""
        return sorted(self._attached)

    def scan(self) -> None:
        """Attach new vehicles' feeds and serve changed gains (the thread's step; tests call it too)."""
        for name in self.hub.vehicles():
            new = name not in self._attached
            if new:
                self.hub.feed(name).attach(self.bridge)
                self._attached.add(name)
            gs = self.hub.active_gains(name, refresh=new)  # then the link's cache (gains/active)
            if isinstance(gs, dict) and gs.get("id") != self._gains_ids.get(name):
                self._gains_ids[name] = str(gs.get("id"))
                self.bridge.write_gains(name, gs)

    def _run(self) -> None:
        while not self._stop.wait(SCAN_S):
            try:
                self.scan()
            except Exception as e:  # noqa: BLE001 - a vehicle that vanished mid-scan: next time
                log.debug("foxglove scan: %s", e)

    def close(self) -> None:
        """Stop scanning, detach the feeds, stop the server."""
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        for name in list(self._attached):
            try:
                self.hub.feed(name).detach(self.bridge)
            except Exception as e:  # noqa: BLE001 - the link closing already
                log.debug("foxglove detach %s: %s", name, e)
        self.bridge.close()
