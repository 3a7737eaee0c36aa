"""Work that must not delay the first page: compile the simulator, bring up the Zenoh link."""

from __future__ import annotations

__all__ = ["warm_up"]


def warm_up(shared) -> None:
    # lazy: imported here, in the warm-up thread, on purpose: `import eagle_tuner.sim` costs
    # 0.15 s (warm file cache) to ~1.3 s (2 loaded cores) after app.server's imports and the link
    # brings zenoh (`python -X importtime`, 2026-12-15), which would otherwise delay the first page.
    from .. import sim
    from .linkhub import start_link

    sim.warm_up()
    shared.sim = sim
    if shared.stopping.is_set():
        return
    link = start_link(shared)
    if shared.stopping.is_set():  # the app was stopped while the link came up: do not leak it
        link.close()
        return
    shared.link = link
