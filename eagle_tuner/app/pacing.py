"""Streamed updates to one tab paced by that tab's own rendering: acknowledged batches.

Why. viser's browser client reads its websocket in a worker as fast as the network delivers and
posts every batch to the page's main thread, which applies them when it gets to them; nothing
tells the server that a page is behind. A page that cannot keep up (a browser without a GPU on a
loaded machine: software WebGL frames of 20-40 ms, or many more on 2 cores shared by others) then
collects a growing backlog of scene poses and chart data in its task queue, and everything else
waits behind it: at load 17-23 on 2 cores a trivial script took 155 s to answer on the Fly tab.

How. The tab's streams (the Fly tab's scene poses and live charts, the Vehicle tab's telemetry
charts) ask `Pacer.ready()` before they build an update and call `Pacer.mark()` after it: `mark`
sends a token, a counter set as the value of a hidden text control, behind the update. The page script (web_assets/frame_cap.js, `pace`) sees the
token when viser applies its queue and, after the next browser frame has run (the page has
painted the update), sends it back to the same control as "ack:N". While `WINDOW` tokens are
unacknowledged the streams skip their update (a newer one follows at the next tick: a pose or a
chart is state, not history, so nothing is lost but frames). A slow page therefore gets fewer
updates, never a growing backlog: at most `WINDOW` batches (one more after a probe) are on their
way or waiting in it.
Answers to the user's own edits (K, the preview, a dialog, a notification) are never paced.

Safe defaults: a page that never acknowledged anything (a Python websocket client in the tests,
a viser without the viewer state the script needs) is not paced at all (what the server holds for
a client that does not read stays bounded anyway: viser keeps only the newest of each element's
property updates for it, and its sender waits for the socket; tests/test_app_pacing.py); and when tokens stay
unacknowledged for `PROBE_S`, one update goes through anyway (a page slower than that still
gets one update per `PROBE_S`, and it is told the newest token to acknowledge); never a second
before the page acknowledges. A page that applies nothing (a hidden browser tab runs no frames)
is sent nothing more until it does.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from ._viser_private import element_id
from .frame_cap import run_script

if TYPE_CHECKING:
    import viser

__all__ = ["Pacer", "WINDOW", "PROBE_S"]

#: Batches a page may have on their way or unapplied: two, so that one is in flight while the page
#: applies the other (a page that keeps up loses nothing to the round trip).
WINDOW = 2
#: How long unacknowledged tokens stop the streams before one update goes through anyway (s).
PROBE_S = 2.0


class Pacer:
    """The tab's paced streams' credits (module doc); thread-safe, one per tab."""

    def __init__(
        self,
        client: viser.ClientHandle,
        *,
        window: int = WINDOW,
        probe_s: float = PROBE_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._lock = threading.Lock()
        self._clock = clock
        self.window = int(window)
        self.probe_s = float(probe_s)
        self.sent = 0  #: tokens sent
        self.acked = 0  #: the newest token the page acknowledged
        self.skipped = 0  #: updates not sent because the page was behind
        self.probes = 0  #: updates sent after PROBE_S without an acknowledgement
        self.active = False  #: the page acknowledges (its script runs): pacing applies
        self._progress = clock()  # the last acknowledgement or probe
        self._reserved = 0  # tokens reserved by ready() and not yet sent by mark()
        self._client = client
        self.control = client.gui.add_text("pace", "0", visible=False)
        self.control.on_update(self._on_ack)

    @property
    def uuid(self) -> str:
        """The hidden control's element id (what the page script sends its acknowledgements to)."""
        return element_id(self.control)

    def install(self) -> bool:
        """Tell the page script which control carries the tokens (it then says hello: token 0)."""
        return run_script(
            self._client, f"window.__eagleFrameCap && window.__eagleFrameCap.pace({json.dumps(self.uuid)});"
        )

    def ready(self) -> bool:
        """Whether a stream may send an update now (module doc); counts a skip when not. True
        reserves the next token (so two streams asking at once cannot both pass the window): the
        caller then sends its update and calls `mark()`, whether or not it had anything to send."""
        with self._lock:
            behind = self.sent - self.acked
            if self.active and behind >= self.window:
                now = self._clock()
                if behind > self.window or now - self._progress < self.probe_s:
                    self.skipped += 1
                    return False
                self._progress = now
                self.probes += 1
            self.sent += 1
            self._reserved += 1
            return True

    def mark(self) -> int:
        """Send the newest reserved token behind the update just queued; its number."""
        with self._lock:
            self._reserved = max(0, self._reserved - 1)
            n = self.sent
        # fires _on_ack with client None: ignored
        self.control.value = str(n)  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
        return n

    def _on_ack(self, event: viser.GuiEvent[viser.GuiTextHandle]) -> None:
        if event.client is None:
            return  # our own token going out
        text = str(event.target.value)
        try:
            # "ack:N": a value other than the token N itself, the control's value when the page
            # acknowledges it (viser calls no callback for an unchanged value)
            if not text.startswith("ack:"):
                raise ValueError(text)
            n = int(text[4:])
        except (TypeError, ValueError):
            return  # not an acknowledgement: a hand-made message changes nothing
        with self._lock:
            if not 0 <= n <= self.sent:
                return
            if n == 0:  # the script's hello: it applies what came before it was told the control
                n = self.sent - self._reserved
            self.active = True
            if n > self.acked:
                self.acked = n
            self._progress = self._clock()

    def stats(self) -> dict:
        """sent, acked, outstanding, skipped, probes, active: for tests and benchmarks."""
        with self._lock:
            return {
                "sent": self.sent,
                "acked": self.acked,
                "outstanding": self.sent - self.acked,
                "skipped": self.skipped,
                "probes": self.probes,
                "active": self.active,
            }
