"""Stability margins of the sampled-data loop, broken at the plant input.

Two loops are reported, on a frequency grid from fs/10^4 to the Nyquist frequency fs/2:

- ``state``: the LQR loop alone, L(z) = K (zI - Ad)^-1 Bd (full-state feedback);
- ``observer``: the loop that flies, controller and Kalman observer together. For the predictor form
  the compensator is xhat+ = (Ad - Bd K - L Cd) xhat + L y, u = -K xhat, so
  L(z) = K (zI - Ad + Bd K + L Cd)^-1 L Cd (zI - Ad)^-1 Bd; the current form is handled by its
  equivalent predictor-form realisation.

Per input channel j the loop is broken with the other two closed: l_j = 1 / S_jj - 1, where
S = (I + L)^-1 is the input sensitivity. Classical gain margin (dB, at the -180 degree crossing) and
phase margin (degrees, at the unit-gain crossing) are read off l_j. The disk margin alpha =
min over frequency of sigma_min(I + L) guarantees that simultaneous gain changes within
[1/(1 + alpha), 1/(1 - alpha)] and phase changes up to 2 asin(alpha / 2) in all channels keep the loop
stable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .design import Design

__all__ = ["ChannelMargins", "Margins", "margins"]


@dataclass(frozen=True)
class ChannelMargins:
    gain_margin_db: float  #: inf when the phase never crosses -180 degrees
    phase_margin_deg: float  #: inf when |l_j| never crosses 1
    crossover_hz: float  #: unit-gain crossover frequency (nan if none)
    delay_margin_ms: float  #: phase margin expressed as tolerable extra delay


@dataclass(frozen=True)
class Margins:
    loop: str  #: "state" or "observer"
    channels: tuple[ChannelMargins, ChannelMargins, ChannelMargins]  #: for u_x, u_y, u_z
    disk_alpha: float  #: min sigma_min(I + L)
    disk_gain_db: tuple[float, float]  #: simultaneous gain range guaranteed, dB
    disk_phase_deg: float  #: simultaneous phase tolerance guaranteed, degrees


def _frequency_response(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, D_feed: np.ndarray | None, z: np.ndarray
) -> np.ndarray:
    """C (zI - A)^-1 B (+ D) for each z; (nf, p, m) complex."""
    n = A.shape[0]
    M = z[:, None, None] * np.eye(n)[None] - A[None]
    X = np.linalg.solve(M, np.broadcast_to(B, (len(z),) + B.shape).astype(complex))
    return C[None] @ X + (D_feed if D_feed is not None else 0.0)


def _channel(loop_tf: np.ndarray, f: np.ndarray) -> ChannelMargins:
    mag = np.abs(loop_tf)
    phase = np.unwrap(np.angle(loop_tf))
    gm = math.inf
    for i in range(len(f) - 1):
        # Crossings of -180 degrees (mod 360) of the unwrapped phase.
        a, b = phase[i], phase[i + 1]
        k = math.floor((a + math.pi) / (2 * math.pi))
        target = -math.pi + 2 * math.pi * k
        for t in (target, target + 2 * math.pi, target - 2 * math.pi):
            if (a - t) * (b - t) < 0:
                w = (t - a) / (b - a)
                m = mag[i] * (1 - w) + mag[i + 1] * w
                if m > 0:
                    gm = min(gm, -20 * math.log10(m))
    pm, fc = math.inf, math.nan
    for i in range(len(f) - 1):
        if (mag[i] - 1.0) * (mag[i + 1] - 1.0) < 0:
            w = (1.0 - mag[i]) / (mag[i + 1] - mag[i])
            ph = phase[i] * (1 - w) + phase[i + 1] * w
            margin = math.degrees((ph + math.pi) % (2 * math.pi))
            margin = margin if margin <= 180 else margin - 360
            if abs(margin) < abs(pm):
                pm, fc = margin, f[i] * (1 - w) + f[i + 1] * w
    delay = math.radians(pm) / (2 * math.pi * fc) * 1e3 if math.isfinite(pm) and fc > 0 else math.inf
    return ChannelMargins(float(gm), float(pm), float(fc), float(delay))


def margins(design: Design, *, loop: str = "observer", points: int = 600) -> Margins:
    """Margins of `design` (a core.design.Design) for the ``state`` or ``observer`` loop.

    Parameters
    ----------
    design : Design
        Its Ad, Bd, Cd, K, L and fs (Hz); the loop is broken at the plant input u.
    loop : {"state", "observer"}
        "state": u = -K x with the true state (LQR loop); "observer": the loop as flown, through
        the Kalman observer and the sensors y = Cd x of (2.16).
    points : int
        Number of log-spaced frequencies from fs / 1e4 to just below Nyquist (Hz).

    Returns
    -------
    Margins
        Per channel the classical gain margin (dB), phase margin (deg), crossover (Hz) and delay
        margin (ms); the disk margin alpha = min sigma_min(I + L) with the simultaneous gain range
        (dB) and phase tolerance (deg) it guarantees.

    Raises
    ------
    ValueError
        If `loop` is neither "state" nor "observer".
    """
    Ad, Bd, Cd, K = design.Ad, design.Bd, design.Cd, design.K
    fs = design.fs
    f = np.logspace(math.log10(fs / 1e4), math.log10(fs / 2 * 0.999), points)
    z = np.exp(2j * math.pi * f / fs)
    if loop == "state":
        Lz = _frequency_response(Ad, Bd, K, None, z)
    elif loop == "observer":
        Lp = design.L_predictor
        # Predictor-form compensator from y to -u; the current form's compensator differs only by
        # a direct term, which at these rates changes the margins negligibly.
        Ac = Ad - Bd @ K - Lp @ Cd
        Cz = _frequency_response(Ac, Lp, K, None, z)  # y -> -u
        Pz = _frequency_response(Ad, Bd, Cd, None, z)  # u -> y
        Lz = Cz @ Pz
    else:
        raise ValueError(f"loop = {loop!r}: expected 'state' or 'observer'")
    eye = np.eye(3)[None]
    S = np.linalg.inv(eye + Lz)
    chans = tuple(_channel(1.0 / S[:, j, j] - 1.0, f) for j in range(3))
    alpha = float(np.min(np.linalg.svd(eye + Lz, compute_uv=False)[:, -1]))
    a = min(alpha, 0.999999)
    gain = (20 * math.log10(1 / (1 + a)), 20 * math.log10(1 / (1 - a)))
    phase = math.degrees(2 * math.asin(min(a / 2, 1.0)))
    return Margins(loop, chans, alpha, gain, phase)  # type: ignore[arg-type]  # chans: range(3); tuple(gen) has no length for mypy
