"""Panels besides tuning, one module each; `extra_panels()` lists (tab title, builder(tab))."""

from __future__ import annotations

import dataclasses

__all__ = ["extra_panels"]


def _autotune(tab):
    from ...core.design import ControlSpec
    from ..panels_autotune import build_autotune_panel

    def current():
        return tab.session.snapshot()[0]

    def apply_weights(weights):
        p = current()
        tab.load(
            dataclasses.replace(
                p, control=ControlSpec(fs=p.control.fs, weights=weights, u_max=p.control.u_max)
            )
        )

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
        apply_preset=tab.load,
    )


def extra_panels():
    from .fly import FlyPanel
    from .presets import PresetsPanel
    from .review import ReviewPanel
    from .vehicle import VehiclePanel

    return [
        ("Fly", FlyPanel),
        ("Vehicle", VehiclePanel),
        ("Presets", PresetsPanel),
        ("Auto-tune", _autotune),
        ("Fit", _fit),
        ("Review", ReviewPanel),
    ]
