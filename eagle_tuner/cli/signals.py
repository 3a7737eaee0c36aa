"""What the node subcommands (vehicle, telemetry, router) share: a stop event for SIGINT/SIGTERM."""

from __future__ import annotations

import signal
import threading
from types import FrameType

__all__ = ["stop_on_signals"]


def stop_on_signals() -> threading.Event:
    """An Event set by SIGINT or SIGTERM, so a node closes its session cleanly (tests stop it by pid)."""
    stop = threading.Event()

    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)
    return stop
