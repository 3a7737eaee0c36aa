"""Auto-tune optimisers on the same cost function: time and simulations to reach a cost, in one run.

    python benchmarks/bench_autotune.py [--seeds 3] [--budget 10] [--ga-budget 40] [--robust N]

Peers, all on eagle_tuner.autotune's cost for the same specification and preset (eagle-2018) and
all starting from the preset's weights (the GA has them as one individual of its first population):
- cmaes: CMA-ES in log10 weight space (autotune.optimisers), a generation per batch simulation;
- nelder-mead: scipy's Nelder-Mead with bounds in the same space, one candidate per evaluation;
- ga-eagle: a genetic algorithm with the original EAGLE team's settings, population 1024 and
  50 generations (about 51,000 candidates, 154,000 closed-loop step responses), cut off by
  --ga-budget seconds if it has not reached the target by then.

Specification (10 deg steps, margin 5 %), --spec standard: roll/pitch rise <= 0.2 s, overshoot
<= 5 %, settling <= 0.4 s, peak input <= u_max; yaw rise <= 0.5 s, overshoot <= 5 %, settling <= 1.0 s,
peak input <= u_max. --spec tight: 0.15 s / 2 % / 0.3 s and yaw 0.45 s / 2 % / 0.8 s.
Levels: "met" (every limit held, worst case over the plants), cost 0.01, and cost 0 (every limit
held with the 5 % margin: where the search stops). For each peer and level: the median over seeds
of the seconds and of the simulations (3 step responses per candidate per plant) until it was
first reached, and the ratios to cmaes. A peer that never reached a level in its budget counts as
its budget (marked ">"); its final cost is printed. Target: cmaes meets the spec in <= 10 s.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

LEVELS = ("met", 0.01, 0.0)


SPECS = {
    "standard": (
        dict(rise=0.2, overshoot=5.0, settling=0.4, peak_u=1.0),
        dict(rise=0.5, overshoot=5.0, settling=1.0, peak_u=1.0),
    ),
    "tight": (
        dict(rise=0.15, overshoot=2.0, settling=0.3, peak_u=1.0),
        dict(rise=0.45, overshoot=2.0, settling=0.8, peak_u=1.0),
    ),
}


def spec(which: str):
    from eagle_tuner.autotune import AxisSpec, Spec

    rp, yaw = SPECS[which]
    return Spec(AxisSpec(axis="roll", **rp), AxisSpec(axis="pitch", **rp), AxisSpec(axis="yaw", **yaw))


def reach(result, level):
    """(sims, seconds) at which the best cost first reached level ("met": every limit held), or None."""
    if level == "met":
        return result.first_met
    for sims, secs, best in result.history:
        if best <= level:
            return sims, secs
    return None


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--budget", type=float, default=10.0, help="seconds for cmaes and nelder-mead")
    ap.add_argument("--ga-budget", type=float, default=40.0, help="seconds for the EAGLE GA")
    ap.add_argument(
        "--robust", type=int, default=None, help="worst case over N plants (I_xx, I_yy 0.032-0.034)"
    )
    ap.add_argument("--spec", choices=sorted(SPECS), default="standard")
    args = ap.parse_args()

    from eagle_tuner.autotune import Robustness, autotune
    from eagle_tuner.autotune.optimisers import GA_GENERATIONS, GA_POPULATION
    from eagle_tuner.core.presets import load
    from eagle_tuner.sim import warm_up

    warm_up()
    preset = load("eagle-2018")
    sp = spec(args.spec)
    robust = Robustness(samples=args.robust) if args.robust else None
    peers = [
        ("cmaes", "cmaes", {}, args.budget),
        ("nelder-mead", "nelder-mead", {}, args.budget),
        ("ga-eagle", "ga", {"popsize": GA_POPULATION}, args.ga_budget),
    ]
    print(f"spec {args.spec}: roll/pitch {SPECS[args.spec][0]}, yaw {SPECS[args.spec][1]}")
    print(
        f"eagle-2018, {f'robust over {args.robust} plants' if robust else 'nominal plant'}, "
        f"seeds 0..{args.seeds - 1}; GA: population {GA_POPULATION}, {GA_GENERATIONS} generations"
    )
    rows = {}
    for name, method, kw, budget in peers:
        runs = []
        for seed in range(args.seeds):
            t0 = time.perf_counter()
            r = autotune(preset, sp, robust=robust, method=method, seed=seed, max_time=budget, **kw)
            wall = time.perf_counter() - t0
            runs.append((r, wall))
            print(
                f"  {name:12} seed {seed}: cost {r.cost:.4g} ({'met' if r.met else 'NOT met'}), {r.sims} sims, "
                f"{wall:.2f} s, stopped: {r.reason}, {r.sims / max(wall, 1e-9):.0f} sims/s",
                flush=True,
            )
        rows[name] = runs
    print()
    print(
        f"{'peer':12} {'level':>6} {'median s':>10} {'median sims':>12} {'s / cmaes':>10} {'sims / cmaes':>13}  reached"
    )
    base = {}
    for name, runs in rows.items():
        budget = dict((p[0], p[3]) for p in peers)[name]
        for level in LEVELS:
            secs, sims, hit = [], [], 0
            for r, _ in runs:
                got = reach(r, level)
                if got is None:
                    secs.append(budget)
                    sims.append(r.sims)
                else:
                    hit += 1
                    sims.append(got[0])
                    secs.append(got[1])
            ms, mn = statistics.median(secs), statistics.median(sims)
            mark = "" if hit == len(runs) else ">"
            if name == "cmaes":
                base[level] = (ms, mn)
            b = base.get(level, (math.nan, math.nan))
            print(
                f"{name:12} {level!s:>6} {mark}{ms:9.2f} {mark}{mn:11.0f} {ms / b[0]:10.1f} {mn / b[1]:13.1f}  "
                f"{hit}/{len(runs)}"
            )
        best = statistics.median(r.cost for r, _ in runs)
        print(
            f"{'':12} median final cost {best:.4g}, median wall {statistics.median(w for _, w in runs):.2f} s"
        )
    met = [reach(r, "met") for r, _ in rows["cmaes"]]
    ok = all(m is not None and m[1] <= 10.0 for m in met)
    print()
    print(
        f"target: cmaes meets the spec in <= 10 s: median {base['met'][0]:.2f} s, "
        f"{sum(m is not None for m in met)}/{len(met)} seeds met -> {'OK' if ok else 'MISSED'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
