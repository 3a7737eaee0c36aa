"""Panels besides tuning, one module each; `extra_panels()` lists (tab title, builder(tab))."""

from __future__ import annotations

__all__ = ["extra_panels"]


def extra_panels():
    from .fly import FlyPanel

    out = [("Fly", FlyPanel)]
    try:
        from .vehicle import VehiclePanel

        out.append(("Vehicle", VehiclePanel))
    except ImportError:  # pragma: no cover - panel not written yet
        pass
    try:
        from .presets import PresetsPanel

        out.append(("Presets", PresetsPanel))
    except ImportError:  # pragma: no cover
        pass
    return out
