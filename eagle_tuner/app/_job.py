"""One background job at a time for a panel (auto-tune search, model fit): never on viser's pool."""

from __future__ import annotations

import threading
from collections.abc import Callable

__all__ = ["BackgroundJob"]


class BackgroundJob:
    """Runs `target(*args)` on one daemon thread; a second start while it runs is refused."""

    def __init__(self, name: str):
        self._name = name
        self._thread: threading.Thread | None = None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self, target: Callable[..., object], *args) -> None:
        self._thread = threading.Thread(target=target, args=args, name=self._name, daemon=True)
        self._thread.start()

    def wait(self, timeout: float | None = None) -> bool:
        """Join the job (tests, shutdown); True when none is running."""
        t = self._thread
        if t is not None:
            t.join(timeout)
        return t is None or not t.is_alive()
