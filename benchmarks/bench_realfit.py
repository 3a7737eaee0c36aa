"""The rate predictor on real logs, held out: log x axis x horizon, persistence, the rates' mean,
the preset's model and the fitted predictor; within each log and trained on the other logs.

    python benchmarks/bench_realfit.py [--logs DIR] [--markdown] [--windows]

Within a log (fit.predictor.validate): the airborne records in time order, the first 75 % trained
(the model for each axis chosen inside them), the rest tested. Across logs (cross_validate): trained
on every other log, tested on the whole log. RMS error of the body rates in rad/s and its ratio to
persistence ("rates stay as they are"); below 1 the predictor earns its place. Also the fit's
verdict per parameter (identified or not) and the CPU time of one validation. --windows: short
logs cut from every flight (1000, 1200 and 2000 records, half-overlapping), each validated as a log of
its own: how often the predictor is worse than persistence held out where it was not developed. The logs are
../shared/flights/*.dat (EAGLE_SHARED_FLIGHTS overrides); without them the script says so.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the command line runs (eagle_tuner.cli)

SHARED = Path(
    os.environ.get("EAGLE_SHARED_FLIGHTS")
    or Path(__file__).resolve().parents[1].parent / "shared" / "flights"
)
AXES = ("roll", "pitch", "yaw")


def _rows(name: str, v, kind: str):
    for z in v.horizons:
        for j, a in enumerate(AXES):
            r = z.ratio
            pre = f"{z.rms[PRESET][j]:.3f} ({r(PRESET)[j]:.2f}x)" if PRESET in z.rms else "-"
            yield (
                name,
                kind,
                f"{z.horizon_s:.3f}",
                a,
                f"{z.rms['persistence'][j]:.3f}",
                f"{z.rms['mean'][j]:.3f} ({r('mean')[j]:.2f}x)",
                pre,
                f"{z.rms['fitted'][j]:.3f} ({r('fitted')[j]:.2f}x)",
                z.chosen[j],
            )


PRESET = "preset's model"
HEAD = (
    "log",
    "judged",
    "horizon (s)",
    "axis",
    "persistence",
    "rates' mean",
    "preset's model",
    "fitted",
    "model",
)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--logs", default=str(SHARED), help="folder of firmware logs (*.dat)")
    ap.add_argument("--markdown", action="store_true", help="print the table as markdown")
    ap.add_argument("--windows", action="store_true", help="also validate short windows of every flight")
    args = ap.parse_args()
    logs = sorted(Path(args.logs).glob("*.dat"))
    if not logs:
        print(f"no logs in {args.logs}: nothing to measure")
        return 0

    from eagle_tuner.core import presets
    from eagle_tuner.fit.predictor import cross_validate
    from eagle_tuner.review.fitting import fit_log, predict_log, rate_record
    from eagle_tuner.review.flight import load_dat

    preset = presets.load("eagle-2018")
    print(
        f"logs: {', '.join(p.name for p in logs)}; load average {os.getloadavg()[0]:.1f}; preset eagle-2018"
    )
    loaded = {p.stem: load_dat(p) for p in logs}
    recs = {k: rate_record(v) for k, v in loaded.items()}
    rows = []
    worst = 0.0
    for name, log in loaded.items():
        t0 = time.process_time()
        v = predict_log(log, preset.params)
        cpu = time.process_time() - t0
        print(
            f"{name}: validation {cpu * 1e3:.0f} ms CPU; split at {v.split_s:.1f} s"
            + (f"; {v.refused}" if v.refused else "")
        )
        rows += list(_rows(name, v, "held out (75/25)"))
        for z in v.horizons:
            worst = max(worst, float(max(z.ratio("fitted"))))
        if len(recs) > 1:
            x = cross_validate([recs[k] for k in recs if k != name], recs[name])
            rows += list(_rows(name, x, "other logs"))
        res = fit_log(log, preset.params, horizons_s=())
        ids = [
            f"{n}{'' if e.identified else ' (not identifiable)'}"
            for n, e in zip(
                ("Gamma_n,x", "Gamma_n,y", "Gamma_n,z", "Ixx", "Iyy", "Izz"), res.Gamma_n + res.inertia
            )
        ]
        print(f"  fit: tau {'identified' if res.tau.identified else 'not identifiable'}; " + ", ".join(ids))
    widths = [max(len(str(r[i])) for r in rows + [HEAD]) for i in range(len(HEAD))]
    if args.markdown:
        print("| " + " | ".join(HEAD) + " |")
        print("|" + "---|" * len(HEAD))
        for r in rows:
            print("| " + " | ".join(r) + " |")
    else:
        print("  ".join(h.ljust(w) for h, w in zip(HEAD, widths)))
        for r in rows:
            print("  ".join(str(c).ljust(w) for c, w in zip(r, widths)))
    print(
        f"worst held-out ratio of the fitted predictor to persistence, any log, axis, horizon: {worst:.2f}x"
    )
    if args.windows:
        ratios, refused = [], 0
        for log in loaded.values():
            for f in log.flights:
                for n in (1000, 1200, 2000):
                    for a in range(f.start, f.stop - n, max(n // 2, 300)):
                        part = log.slice(a, a + n)
                        if not part.flights:
                            continue
                        v = predict_log(part, preset.params)
                        refused += v.refused is not None
                        ratios += [float(max(z.ratio("fitted"))) for z in v.horizons]
        r = sorted(ratios)
        print(
            f"windows: {len(r)} (window, horizon) cases, {refused} windows refused (under 25 s airborne); worst "
            f"axis {r[-1]:.3f}x persistence, {sum(x > 1.0 for x in r)} above 1.0x, {sum(x > 1.05 for x in r)} "
            f"above 1.05x; median of the worst axis {r[len(r) // 2]:.2f}x"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
