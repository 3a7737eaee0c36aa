"""Panels besides tuning, one module each; `extra_panels()` lists (tab title, builder(ctx)).

Every builder takes the tab's `PanelContext` (panels/context.py), never the tab.
"""

from __future__ import annotations

from .context import PanelContext

__all__ = ["extra_panels", "PanelContext"]


def _autotune(ctx: PanelContext):
    from ..panels_autotune import build_autotune_panel

    def apply_weights(weights):
        # Applied on top of the loaded preset, not loaded as a new one: Compare and Reset still
        # refer to the file (issue 12 item 7).
        ctx.apply_preset(ctx.preset().with_value("control.Q", weights.Q).with_value("control.R", weights.R))

    return build_autotune_panel(
        ctx.gui,
        get_preset=ctx.preset,
        apply_weights=apply_weights,
        save_preset=ctx.store.save,
    )


def _fit(ctx: PanelContext):
    from ..panels_fit import build_fit_panel

    return build_fit_panel(
        ctx.gui,
        get_preset=ctx.preset,
        get_recording_path=ctx.values.recording.get,
        apply_preset=ctx.apply_preset,  # on top of the loaded preset, as auto-tune's weights
    )


def _legacy(builder):
    """A panel not yet on the contract: built from the tab (until its owner's work lands)."""

    def build(tab):
        return builder(tab)

    build.wants_tab = True  # type: ignore[attr-defined]
    return build


def extra_panels():
    from .fly import FlyPanel
    from .presets import PresetsPanel
    from .vehicle import VehiclePanel

    return [
        ("Fly", FlyPanel),
        ("Vehicle", VehiclePanel),
        ("Presets", PresetsPanel),
        ("Auto-tune", _autotune),
        ("Fit", _fit),
    ]
