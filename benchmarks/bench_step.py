"""The step response from a flight (review.step): how much flight it needs, how well it holds, and
what it costs.

    python benchmarks/bench_step.py [--seeds N] [--skip-needs]

1. Data needed: simulated flights (tests/step_flights.py: the eagle-2018 design on its plant, noise
   on, a pilot's stick as twice low-passed noise, one record every 5-8 control samples as the
   firmware logs; seeds 200 on, held out from setting the band) of 25-160 s and 1-4 deg RMS of
   stick on roll and pitch: per case the
   median over seeds of the band's half-width (fraction of the step), of the largest error against
   the design's own step (the truth), and how many curves were refused or had the truth outside
   the band at some lag.
2. The shared logs (../shared/flights, EAGLE_SHARED_FLIGHTS overrides): per flight and axis the
   estimate's rise time, overshoot, steady gain and band, or why it cannot.
3. Cost: median wall time of `flight_step` on a 60 s flight (200 bootstrap resamples) against the
   same call with 20 resamples (the least it accepts), measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from step_flights import decimated_flight  # noqa: E402

from eagle_tuner.review.step import flight_step, with_prediction  # noqa: E402

SHARED = Path(
    os.environ.get("EAGLE_SHARED_FLIGHTS")
    or Path(__file__).resolve().parents[1].parent / "shared" / "flights"
)


def data_needed(seeds: int) -> None:
    print("1. simulated flights decimated like the firmware's (roll and pitch, medians over seeds)")
    print(
        f"{'flown':>9} {'stick RMS':>10} {'band +-':>8} {'max error':>10} {'refused':>8} {'truth outside':>14}"
    )
    for dur in (25.0, 40.0, 80.0, 160.0):
        for rms in (1.0, 1.5, 2.0, 4.0):
            widths, errs, refused, outside, n = [], [], 0, 0, 0
            for seed in range(seeds):
                p, d, log = decimated_flight(dur, (rms, rms, 0.0), seed=200 + seed)
                fs = with_prediction(flight_step(log), p.params, d)
                for ax in ("roll", "pitch"):
                    s = fs.axes[ax]
                    n += 1
                    if s.refused:
                        refused += 1
                        continue
                    truth = np.interp(s.t, *fs.predicted[ax])
                    widths.append(s.half_width)
                    errs.append(float(np.max(np.abs(s.step - truth))))
                    outside += int(not np.all((truth >= s.lo) & (truth <= s.hi)))
            med = lambda v: f"{np.median(v):.3f}" if v else "-"  # noqa: E731
            print(
                f"{dur:8.0f}s {rms:8.1f}deg {med(widths):>8} {med(errs):>10} {refused:>5}/{n:<2} "
                f"{outside:>8}/{n - refused:<2}"
            )


def shared_logs() -> None:
    from eagle_tuner.core import presets
    from eagle_tuner.review.flight import load_dat

    if not SHARED.is_dir():
        print(f"2. {SHARED}: not present")
        return
    p = presets.load("eagle-2018")
    d = p.design()
    print("2. the shared logs (eagle-2018 predicts rise 0.40 s, overshoot 0 %, gain 1.00 at these lags)")
    print(f"{'flight':18} {'axis':6} {'rise (s)':>20} {'overshoot (%)':>16} {'gain':>18} {'band':>6}")
    for name in ("eagle1", "eagle3", "eagle-altitude"):
        log = load_dat(SHARED / f"{name}.dat")
        for i in range(len(log.flights)):
            fs = with_prediction(flight_step(log.flight(i)), p.params, d)
            for ax, s in fs.axes.items():
                if s.refused:
                    print(f"{name + ' #' + str(i):18} {ax:6} cannot, because {s.refused.split(': ', 1)[-1]}")
                    continue
                m, ci = s.metrics, s.metrics_ci
                r = ci["rise_s"] or (np.nan, np.nan)
                o = ci["overshoot_pct"] or (np.nan, np.nan)
                g = ci["final"] or (np.nan, np.nan)
                print(
                    f"{name + ' #' + str(i):18} {ax:6} {m['rise_s']:.2f} [{r[0]:.2f}, {r[1]:.2f}] "
                    f"{m['overshoot_pct']:5.0f} [{o[0]:.0f}, {o[1]:.0f}] {m['final']:.2f} [{g[0]:.2f}, {g[1]:.2f}] "
                    f"{s.half_width:6.2f}"
                )


def cost(repeats: int = 5) -> None:
    _p, _d, log = decimated_flight(60.0, (2.0, 2.0, 0.0), seed=1)
    times = {}
    for label, boot in (("flight_step (200 resamples)", 200), ("20 resamples (peer)", 20)):
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            flight_step(log, boot=boot)
            ts.append(time.perf_counter() - t0)
        times[label] = float(np.median(ts))
    base = times["20 resamples (peer)"]
    print(f"3. cost on a 60 s flight (3 axes), medians of {repeats}; load average {os.getloadavg()[0]:.0f}")
    for label, t in times.items():
        print(f"   {label:30} {1000 * t:8.1f} ms  ({t / base:.1f}x the peer)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--skip-needs", action="store_true")
    a = ap.parse_args()
    if not a.skip_needs:
        data_needed(a.seeds)
    shared_logs()
    cost()


if __name__ == "__main__":
    main()
