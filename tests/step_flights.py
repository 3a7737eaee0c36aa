"""Simulated flights for the step-response tests and benchmark: a pilot's reference flown by the
simulator (the eagle-2018 design on its plant, noise on, the vehicle's loop), recorded one sample in
5-8 as the firmware's log is (~34 Hz, its uneven spacing), as a review.FlightLog."""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from eagle_tuner.core import presets
from eagle_tuner.core import quaternion as quat
from eagle_tuner.review import from_arrays
from eagle_tuner.review.whatif import what_if

FS = 238.0


def pilot(duration: float, rms_deg=(2.0, 2.0, 0.0), *, seed: int = 0, fc_hz: float = 1.0) -> np.ndarray:
    """(N, 3) deg: stick moves as twice low-passed noise (fc_hz), held at the RC's 50 Hz, scaled to
    rms_deg per axis (roll, pitch, yaw); 0 keeps an axis still."""
    rng = np.random.default_rng(seed)
    n = int(duration * FS)
    a = float(np.exp(-2 * np.pi * fc_hz / FS))
    out = np.zeros((n, 3))
    hold = (np.arange(n) // 5) * 5
    for j in range(3):
        if not rms_deg[j]:
            continue
        x = lfilter([1 - a], [1, -a], lfilter([1 - a], [1, -a], rng.standard_normal(n)))[hold]
        out[:, j] = x / x.std() * rms_deg[j]
    return out


def decimated_flight(duration: float, rms_deg=(2.0, 2.0, 0.0), *, seed: int = 0, preset: str = "eagle-2018"):
    """(preset, design, FlightLog): the pilot's reference flown on the preset's plant by its design,
    one record every 5-8 control samples (module doc)."""
    p = presets.load(preset)
    d = p.design()
    ang = pilot(duration, rms_deg, seed=seed)
    q_ref = np.array([quat.from_rpy(*np.radians(a)) for a in ang])
    n = ang.shape[0]
    t = np.arange(n) / FS
    z = np.zeros((n, 3))
    wi = what_if(from_arrays(t, q_ref, z, z, z, q_ref, np.ones(n, bool)), p.params, d)
    rng = np.random.default_rng(seed + 1000)
    k = np.cumsum(rng.choice([5, 7, 8], p=[0.15, 0.7, 0.15], size=n // 5))  # 21, 29, 34 ms as logged
    k = k[k < wi.t.size]
    log = from_arrays(
        20.0 + wi.t[k],
        wi.q[k],
        wi.omega[k],
        wi.u[k],
        np.zeros((k.size, 3)),
        wi.q_ref[k],
        np.ones(k.size, bool),
        seq=k,
    )
    return p, d, log


def write_mcap(log, path, *, gains_id: str = "abc", vehicle: str = "sim-1") -> None:
    """The log as the link's recorder writes telemetry (an MCAP the review and the page open)."""
    from eagle_tuner.link.recorder import Recorder
    from eagle_tuner.protocol.messages import Telemetry

    with Recorder(path) as rec:
        for k in range(len(log)):
            rec.write_telemetry(
                Telemetry(
                    vehicle=vehicle,
                    seq=int(log.seq[k]),
                    t=float(log.t[k]),
                    q=tuple(log.q[k]),
                    w=tuple(log.w[k]),
                    n_hat=tuple(log.n_hat[k]),
                    u=tuple(log.u[k]),
                    q_ref=tuple(log.q_ref[k]),
                    gains_id=gains_id,
                    armed=True,
                    thrust=0.5,
                    recv=1e9 + k,
                )  # fmt: skip
            )
