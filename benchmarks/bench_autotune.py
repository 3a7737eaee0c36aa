"""Auto-tune optimisers on the same cost function: success rate and time over many seeds, in one run.

    python benchmarks/bench_autotune.py [--spec tight] [--robust 8] [--seeds 20] [--budget 10]
        [--peers cmaes,pycma] [--ga-budget 40]

Peers, all on eagle_tuner.autotune's cost for the same specification and preset (eagle-2018), the
same cases (each axis alone and the three together, the vehicle's limits) and the same budget,
all starting from the preset's weights (the GA has them as one individual of its first population):
- cmaes: the hand-written CMA-ES (autotune.optimisers, purecma's equations) with IPOP restarts;
- pycma: pycma's CMAEvolutionStrategy (``cma``, by the method's author) under the same driver,
  the same IPOP restarts and population;
- nelder-mead: scipy's Nelder-Mead with bounds in the same space, one candidate per evaluation;
- ga: a genetic algorithm with the original EAGLE team's settings, population 1024 and 50
  generations, cut off by --ga-budget seconds.
The peers run interleaved (seed 0 of each, then seed 1, ...) so the machine's load falls on all
alike; pycma is imported before the first timed run and its import time (a fresh interpreter,
median of 3) is printed on its own: a process pays it once, at its first search.

Specification (10 deg steps, margin 5 %), --spec standard: roll/pitch rise <= 0.2 s, overshoot
<= 5 %, settling <= 0.4 s, peak input <= u_max; yaw rise <= 0.5 s, overshoot <= 5 %, settling <= 1.0 s,
peak input <= u_max. --spec tight: 0.15 s / 2 % / 0.3 s and yaw 0.45 s / 2 % / 0.8 s. --spec hard:
0.12 s / 1 % / 0.22 s and yaw 0.2 s / 1 % / 0.3 s (yaw's fastest rise at u_max is 0.143 s). --spec
infeasible: the issue's 0.12 s rise on every axis, 2 % overshoot, 0.3 s settling (yaw cannot rise
that fast at its u_max): what matters there is how soon the search stops and says why.
Per peer: the share of seeds that met the spec within the budget, and the medians (and p90) over
seeds of the seconds until the spec was first met, until cost 0 (every limit with the margin: where
the search stops), and of the whole run; the simulations per second; ratios to cmaes.
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
import time

SPECS = {
    "standard": (
        dict(rise=0.2, overshoot=5.0, settling=0.4, peak_u=1.0),
        dict(rise=0.5, overshoot=5.0, settling=1.0, peak_u=1.0),
    ),
    "tight": (
        dict(rise=0.15, overshoot=2.0, settling=0.3, peak_u=1.0),
        dict(rise=0.45, overshoot=2.0, settling=0.8, peak_u=1.0),
    ),
    "hard": (
        dict(rise=0.12, overshoot=1.0, settling=0.22, peak_u=1.0),
        dict(rise=0.2, overshoot=1.0, settling=0.3, peak_u=1.0),
    ),
    "infeasible": (
        dict(rise=0.12, overshoot=2.0, settling=0.3),
        dict(rise=0.12, overshoot=2.0, settling=0.3),
    ),
}


def spec(which: str):
    from eagle_tuner.autotune import AxisSpec, Spec

    rp, yaw = SPECS[which]
    return Spec(AxisSpec(axis="roll", **rp), AxisSpec(axis="pitch", **rp), AxisSpec(axis="yaw", **yaw))


def reach(result, level):
    """Seconds at which the search first reached level ("met": every limit held; 0.0: cost 0), or None."""
    if level == "met":
        return None if result.first_met is None else result.first_met[1]
    for _sims, secs, best in result.history:
        if best <= level:
            return secs
    return None


def import_seconds(module: str) -> float:
    """Median of 3 fresh interpreters importing `module` after numpy and scipy.linalg (what the
    autotune process has loaded by then)."""
    code = (
        "import time, numpy, scipy.linalg; t = time.perf_counter(); "
        f"import {module}; print(time.perf_counter() - t)"
    )
    runs = [float(subprocess.check_output([sys.executable, "-c", code], text=True)) for _ in range(3)]
    return statistics.median(runs)


def _pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(math.ceil(q * len(xs))) - 1)]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--budget", type=float, default=10.0, help="seconds per run (cmaes, pycma, nelder-mead)")
    ap.add_argument("--ga-budget", type=float, default=40.0, help="seconds per run of the EAGLE GA")
    ap.add_argument(
        "--robust", type=int, default=None, help="worst case over N plants (I_xx, I_yy 0.032-0.034)"
    )
    ap.add_argument("--spec", choices=sorted(SPECS), default="tight")
    ap.add_argument("--peers", default="cmaes,pycma", help="comma-separated: cmaes, pycma, nelder-mead, ga")
    args = ap.parse_args()

    from eagle_tuner.autotune import Robustness, autotune
    from eagle_tuner.autotune.optimisers import GA_POPULATION
    from eagle_tuner.core.presets import load
    from eagle_tuner.sim import warm_up

    peers = [p.strip() for p in args.peers.split(",") if p.strip()]
    warm_up()
    if "pycma" in peers:
        print(f"import cma (fresh interpreter, after numpy + scipy.linalg): {import_seconds('cma'):.2f} s")
        import cma  # noqa: F401  # paid here, outside the timed runs

    preset = load("eagle-2018")
    sp = spec(args.spec)
    robust = Robustness(samples=args.robust) if args.robust else None
    print(f"spec {args.spec}: roll/pitch {SPECS[args.spec][0]}, yaw {SPECS[args.spec][1]}; cases {sp.cases}")
    print(
        f"eagle-2018, {f'robust over {args.robust} plants' if robust else 'nominal plant'}, seeds 0..{args.seeds - 1}, "
        f"budget {args.budget:g} s (ga {args.ga_budget:g} s)"
    )
    load_before = _load()
    runs: dict[str, list] = {p: [] for p in peers}
    for seed in range(args.seeds):
        for name in peers:
            budget = args.ga_budget if name == "ga" else args.budget
            kw = {"popsize": GA_POPULATION} if name == "ga" else {}
            t0 = time.perf_counter()
            r = autotune(preset, sp, robust=robust, method=name, seed=seed, max_time=budget, **kw)
            wall = time.perf_counter() - t0
            runs[name].append((r, wall))
            print(
                f"  seed {seed:2d} {name:11}: {'met' if r.met else 'NOT met':7} cost {r.cost:.3g}, "
                f"{r.sims} sims, {wall:.2f} s, stopped: {r.reason}, {r.sims / max(wall, 1e-9):.0f} sims/s",
                flush=True,
            )
    print(f"\nload average (1 min) before {load_before:.1f}, after {_load():.1f} on {_cores()} cores")
    print(
        f"{'peer':11} {'met':>7} {'cost 0':>7} {'met: median s':>14} {'p90':>6} {'cost 0: median s':>17} "
        f"{'run: median s':>14} {'sims/s':>7} {'met s / cmaes':>14} {'run s / cmaes':>14}"
    )
    base: dict[str, float] = {}
    for name in peers:
        rs = runs[name]
        budget = args.ga_budget if name == "ga" else args.budget
        met_s = [reach(r, "met") for r, _ in rs]
        zero_s = [reach(r, 0.0) for r, _ in rs]
        met_n = sum(1 for r, _ in rs if r.met)
        zero_n = sum(s is not None for s in zero_s)
        met_t = [budget if s is None else s for s in met_s]  # never met: counts as the budget
        zero_t = [budget if s is None else s for s in zero_s]
        wall = [w for _, w in rs]
        rate = sum(r.sims for r, _ in rs) / max(sum(wall), 1e-9)
        if not base:
            base = {"met": statistics.median(met_t), "wall": statistics.median(wall)}
        # ">": the median includes runs that never got there (counted as the budget)
        m1, m0 = ("" if n == len(rs) else ">" for n in (met_n, zero_n))
        print(
            f"{name:11} {met_n:3d}/{len(rs):<3d} {zero_n:3d}/{len(rs):<3d} {m1}{statistics.median(met_t):13.2f} "
            f"{_pct(met_t, 0.9):6.2f} {m0}{statistics.median(zero_t):16.2f} {statistics.median(wall):14.2f} "
            f"{rate:7.0f} {statistics.median(met_t) / base['met']:14.2f} {statistics.median(wall) / base['wall']:14.2f}"
        )
        reasons: dict[str, int] = {}
        for r, _ in rs:
            reasons[r.reason] = reasons.get(r.reason, 0) + 1
        print(f"{'':11} stopped: {reasons}; median final cost {statistics.median(r.cost for r, _ in rs):.3g}")
        if args.spec == "infeasible":
            why = {d for r, _ in rs for d in r.diagnosis}
            for d in sorted(why):
                print(f"{'':11} why: {d}")
    return 0


def _load() -> float:
    try:
        with open("/proc/loadavg") as f:
            return float(f.read().split()[0])
    except OSError:
        return math.nan


def _cores() -> int:
    import os

    return os.cpu_count() or 0


if __name__ == "__main__":
    sys.exit(main())
