"""uPlot charts of one tab: attitude with reference, body rates, motor speeds, inputs with limits.

One `TimePlots` set exists per data source (preview, live simulation, vehicle telemetry). uPlot
resends every point on each update (field notes), so callers decimate to about 1000 points per
series and update at 30 Hz or less. Optional overlays: the model's prediction on the attitude
chart and a min-max band (robustness) drawn with uPlot bands.
"""

from __future__ import annotations

import numpy as np

__all__ = ["TimePlots", "decimate"]

_RGB = ("#d62728", "#2ca02c", "#1f77b4", "#9467bd")
_AXES = ("roll", "pitch", "yaw")


def decimate(n: int, limit: int = 1000) -> slice:
    return slice(None, None, max(1, -(-n // limit)))


_SCALES = {"x": {"time": False}}  # seconds since the start, not wall-clock dates
_LEGEND = {"live": False}


def _s(label, colour, *, dash=None, width=1.5):
    s = {"label": label, "stroke": colour, "width": width, "points": {"show": False}}
    if dash:
        s["dash"] = dash
    return s


class TimePlots:
    """Four charts in the current GUI container of `gui` (client.gui)."""

    def __init__(self, gui, title: str, *, overlay: bool = False, band: bool = False, height: int = 170):
        self._gui = gui
        self._overlay = overlay
        self._band = band
        z = np.zeros(2)
        t = np.array([0.0, 1.0])
        att = [_s("t (s)", "#000")] + [_s(a, c) for a, c in zip(_AXES, _RGB)]
        att += [_s(f"{a} ref", c, dash=(6, 4), width=1.0) for a, c in zip(_AXES, _RGB)]
        if overlay:
            att += [_s(f"{a} model", c, dash=(2, 3), width=1.0) for a, c in zip(_AXES, _RGB)]
        bands = None
        if band:
            # Min and max of the batch for roll, pitch, yaw, drawn as filled bands between pairs.
            for a, c in zip(_AXES, _RGB):
                att += [_s(f"{a} min", c + "55", width=0.5), _s(f"{a} max", c + "55", width=0.5)]
            first = 7 + (3 if overlay else 0)
            bands = tuple({"series": (first + 2 * j + 1, first + 2 * j), "fill": _RGB[j] + "22"} for j in range(3))
        self.attitude = gui.add_uplot(tuple([t] + [z] * (len(att) - 1)), tuple(att), title=f"{title}: attitude (deg)",
                                      height=height, bands=bands, aspect=2.0,
                                      scales=_SCALES, legend=_LEGEND)
        self.rates = gui.add_uplot((t, z, z, z), tuple([_s("t (s)", "#000")] + [_s(n, c) for n, c in zip(("wx", "wy", "wz"), _RGB)]),
                                   title=f"{title}: body rates (rad/s)", height=height, aspect=2.0,
                                   scales=_SCALES, legend=_LEGEND)
        self.motors = gui.add_uplot((t, z, z, z, z), tuple([_s("t (s)", "#000")] + [_s(f"m{i}", c) for i, c in enumerate(_RGB)]),
                                    title=f"{title}: motor speeds (rps)", height=height, aspect=2.0,
                                    scales=_SCALES, legend=_LEGEND)
        useries = [_s("t (s)", "#000")] + [_s(n, c) for n, c in zip(("ux", "uy", "uz"), _RGB)]
        useries += [_s(f"±{n} max", c, dash=(3, 3), width=0.8) for n, c in zip(("ux", "uy", "uz"), _RGB)]
        useries += [_s("", c, dash=(3, 3), width=0.8) for c in _RGB[:3]]
        self.inputs = gui.add_uplot(tuple([t] + [z] * 9), tuple(useries), title=f"{title}: inputs (-)",
                                    height=height, aspect=2.0, scales=_SCALES, legend=_LEGEND)

    def update(self, t, angles_deg, ref_deg, omega, motor_rps, u, u_max, *, model_deg=None, band=None) -> None:
        """Arrays (n,), (n,3), (n,3), (n,3), (n,4), (n,3), (3,); optional model (n,3), band (min (n,3), max (n,3))."""
        sl = decimate(len(t))
        t = np.asarray(t, dtype=float)[sl]
        a = np.asarray(angles_deg)[sl]
        r = np.broadcast_to(np.asarray(ref_deg, dtype=float), (len(np.asarray(angles_deg)), 3))[sl]
        cols = [t] + [a[:, j] for j in range(3)] + [r[:, j] for j in range(3)]
        if self._overlay:
            m = np.asarray(model_deg)[sl] if model_deg is not None else np.full_like(a, np.nan)
            cols += [m[:, j] for j in range(3)]
        if self._band:
            lo, hi = (np.asarray(band[0])[sl], np.asarray(band[1])[sl]) if band is not None else (a, a)
            for j in range(3):
                cols += [lo[:, j], hi[:, j]]
        self.attitude.data = tuple(np.ascontiguousarray(c, dtype=float) for c in cols)
        w = np.asarray(omega)[sl]
        self.rates.data = (t, w[:, 0].copy(), w[:, 1].copy(), w[:, 2].copy())
        mo = np.asarray(motor_rps)[sl]
        self.motors.data = (t,) + tuple(mo[:, j].copy() for j in range(4))
        uu = np.asarray(u)[sl]
        lim = np.asarray(u_max, dtype=float)
        ones = np.ones_like(t)
        self.inputs.data = ((t,) + tuple(uu[:, j].copy() for j in range(3)) + tuple(lim[j] * ones for j in range(3))
                            + tuple(-lim[j] * ones for j in range(3)))
