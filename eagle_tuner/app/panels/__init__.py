"""The page's panels besides tuning, one module each; `extra_panels()` lists (tab title, builder(ctx)).

Every builder takes the tab's `PanelContext` (panels/context.py), never the tab.
"""

from __future__ import annotations

from collections.abc import Callable

from .context import Panel, PanelContext

__all__ = ["extra_panels", "Panel", "PanelContext"]


def extra_panels() -> list[tuple[str, Callable[[PanelContext], Panel]]]:
    # lazy: the panels load eagle_tuner.sim (fly -> live -> sim.clock), +0.15 s after app.server's
    # imports (python -X importtime, 2026-12-15); here they load when the first tab is built, after
    # the server is bound, instead of before it (app/server.py imports this package)
    from .autotune import AutotunePanel
    from .fit import FitPanel
    from .fly import FlyPanel
    from .presets import PresetsPanel
    from .review import ReviewPanel
    from .vehicle import VehiclePanel

    return [
        ("Fly", FlyPanel),
        ("Vehicle", VehiclePanel),
        ("Presets", PresetsPanel),
        ("Auto-tune", AutotunePanel),
        ("Fit", FitPanel),
        ("Review", ReviewPanel),
    ]
