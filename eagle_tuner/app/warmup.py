"""Work that must not delay the first page: compile the simulator, bring up the Zenoh link."""

from __future__ import annotations

import threading
from collections.abc import Sequence
from types import ModuleType
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:  # types only: app.linkhub brings the link (zenoh), which the first page must not wait for
    from .linkhub import HubHost, LinkHub, LinkListener

    class WarmTab(LinkListener, Protocol):
        """What the warm-up tells a tab (app/tab.py's Tab)."""

        def show_warming(self) -> None: ...

    class WarmHost(HubHost, Protocol):
        """What the warm-up uses of the app (server.Shared; a Protocol because the server imports
        this module); the link it starts uses the rest (linkhub.HubHost)."""

        warm_note: str
        sim: ModuleType | None
        link: LinkHub | None
        stopping: threading.Event

        def each_tab(self) -> Sequence[WarmTab]: ...


__all__ = ["warm_app", "warming_note"]


def warming_note(cached: bool | None, compile_s: tuple[float, float]) -> str:
    """The page's warming-up line: what is happening and how long it takes (sim.warm.cache_ready)."""
    if cached:
        return "⏳ **warming up**: loading the compiled simulator (about a second) and the link…"
    lo, hi = (round(x / 60) for x in compile_s)
    return (
        "⏳ **warming up**: compiling the simulator (numba), the first start only: about "
        f"{lo}-{hi} min on a shared 2-core machine (25 s of CPU time). Tuning works "
        "meanwhile (linear preview); the live simulation, the nonlinear verdicts and sim-1 follow. "
        "`eagle-tuner warm` does this once ahead of time."
    )


def warm_app(shared: WarmHost) -> None:
    """Compile or load the simulator (`sim.warm_up`), then start the link: the app's warm-up thread."""
    # lazy: imported here, in the warm-up thread, on purpose: `import eagle_tuner.sim` costs
    # 0.15 s (warm file cache) to ~1.3 s (2 loaded cores) after app.server's imports and the link
    # brings zenoh (`python -X importtime`, 2026-12-15), which would otherwise delay the first page.
    from .. import sim
    from .linkhub import start_link

    shared.warm_note = warming_note(sim.warm.cache_ready(), sim.warm.COMPILE_S)
    for tab in shared.each_tab():
        tab.show_warming()
    sim.warm_up()
    shared.sim = sim
    if shared.stopping.is_set():
        return
    link = start_link(shared)
    if shared.stopping.is_set():  # the app was stopped while the link came up: do not leak it
        link.close()
        return
    shared.link = link
