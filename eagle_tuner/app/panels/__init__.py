"""Panels besides tuning, one module each; `extra_panels()` lists (tab title, builder(tab))."""

from __future__ import annotations

__all__ = ["extra_panels"]


def _autotune(tab):
    from ..panels_autotune import build_autotune_panel

    def current():
        return tab.session.snapshot()[0]

    def apply_weights(weights):
        # Applied on top of the loaded preset, not loaded as a new one: Compare and Reset still
        # refer to the file (issue 12 item 7).
        tab.apply_preset(current().with_value("control.Q", weights.Q).with_value("control.R", weights.R))

    return build_autotune_panel(
        tab.client.gui,
        get_preset=current,
        apply_weights=apply_weights,
        save_preset=lambda preset: tab.shared.store.save(preset),
    )


def _fit(tab):
    from ..panels_fit import build_fit_panel

    return build_fit_panel(
        tab.client.gui,
        get_preset=lambda: tab.session.snapshot()[0],
        get_recording_path=lambda: getattr(tab.panels.get("Vehicle"), "last_recording", None),
        apply_preset=tab.apply_preset,  # on top of the loaded preset, as auto-tune's weights
    )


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
