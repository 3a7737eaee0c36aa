"""Work that must not delay the first page: compile the simulator, bring up the Zenoh link."""

from __future__ import annotations

__all__ = ["warm_up"]


def warm_up(shared) -> None:
    from .. import sim

    warm = getattr(sim, "warm_up", None)
    if warm is not None:
        warm()
    shared.sim = sim
    if shared.stopping.is_set():
        return
    try:
        from .linkhub import start_link
    except ImportError:  # the link layer is not there yet: the tuner works without vehicles
        return
    shared.link = start_link(shared)
