"""Design pipeline speed: eagle_tuner.core.design against plain python-control, in one run.

    python benchmarks/bench_design.py [--repeat N]

Peers, on the same eagle-2018 inputs:
- eagle_tuner: core.design.design (ZOH, controllability/observability, LQR, Kalman, poles);
- python-control default: control.c2d + control.dlqr + control.dlqe with their default methods
  (slycot when it is installed);
- python-control scipy: the same with method="scipy".
Prints medians and the ratio of each peer to eagle_tuner. Targets: eagle_tuner median <= 1 ms,
>= 10x faster than python-control's default.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _timing import fmt, median_seconds  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=300)
    args = ap.parse_args()

    import control

    from eagle_tuner.core.design import design
    from eagle_tuner.core.model import C_D, linearise
    from eagle_tuner.core.params import Parameters
    from eagle_tuner.core.presets import load

    preset = load("eagle-2018")
    Q = np.diag(preset.control.weights.Q)
    R = np.diag(preset.control.weights.R)
    W = np.diag(preset.observer.process)
    V = np.diag(preset.observer.sensor)

    def ours():
        # A fresh Parameters each call: a slider event changes a parameter, so nothing is cached.
        params = Parameters.from_dict(preset.params.as_dict())
        return design(params, preset.control, preset.observer)

    def python_control(method):
        def run():
            A, B = linearise(Parameters.from_dict(preset.params.as_dict()).derived)
            sysd = control.c2d(control.ss(A, B, C_D, np.zeros((6, 3))), 1 / preset.control.fs, method="zoh")
            kw = {} if method is None else {"method": method}
            K, _, _ = control.dlqr(sysd.A, sysd.B, Q, R, **kw)
            L, _, _ = control.dlqe(sysd.A, sysd.B, sysd.C, W, V, **kw)
            return K, L

        return run

    K_ref, L_ref = python_control("scipy")()
    d = ours()
    assert np.allclose(d.K, K_ref, rtol=1e-8, atol=1e-11) and np.allclose(d.L, L_ref, rtol=1e-8, atol=1e-11)

    try:
        import slycot  # noqa: F401

        default_name = "python-control default (slycot)"
    except ImportError:
        default_name = "python-control default (no slycot: scipy)"
    t_ours = median_seconds(ours, repeat=args.repeat, warmup=5)
    t_default = median_seconds(python_control(None), repeat=max(20, args.repeat // 5), warmup=2)
    t_scipy = median_seconds(python_control("scipy"), repeat=max(20, args.repeat // 5), warmup=2)
    print(f"design pipeline, eagle-2018, median of {args.repeat} (same inputs, gains agree to 1e-8)")
    print(
        f"  eagle_tuner core.design            {fmt(t_ours)}   1.0x   (target <= 1 ms: {'met' if t_ours <= 1e-3 else 'MISSED'})"
    )
    ratio = t_default / t_ours
    print(
        f"  {default_name:<34} {fmt(t_default)}  {ratio:5.1f}x slower   "
        f"(target >= 10x: {'met' if ratio >= 10 else 'MISSED'})"
    )
    print(f"  python-control method='scipy'      {fmt(t_scipy)}  {t_scipy / t_ours:5.1f}x slower")


if __name__ == "__main__":
    main()
