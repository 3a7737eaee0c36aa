"""Work that must not delay the first page: compile the simulator, bring up the Zenoh link."""

from __future__ import annotations

__all__ = ["warm_up"]


def _warm_stepper(sim) -> None:
    """Compile the one kernel the live view needs by stepping a throw-away loop once."""
    from ..core.presets import Preset

    d = Preset().design()
    sim.LoopStepper(d.params, d.controller()).step()


def warm_up(shared) -> None:
    from .. import sim

    try:
        sim.warm_up()
    except ImportError:  # simulate/batch not importable: the live view still works
        _warm_stepper(sim)
    shared.sim = sim
    if shared.stopping.is_set():
        return
    try:
        from .linkhub import start_link
    except ImportError:  # the link layer is not there yet: the tuner works without vehicles
        return
    link = start_link(shared)
    if shared.stopping.is_set():  # the app was stopped while the link came up: do not leak it
        link.close()
        return
    shared.link = link
