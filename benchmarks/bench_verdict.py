"""What one metric definition and the nonlinear verdict cost, in one run.

    python benchmarks/bench_verdict.py        # ~10 s

- the Tune step (sim.tune_step: 1.5 s, all three axes, noise off) flown by sim.simulate, and
  sim.judge on its result: the verdict's cost next to the run it judges;
- a 5 s noisy run with its metrics on the noisy flight (metrics_on="flight") and on its noise-free
  twin (the default): the twin's price;
- the whole Tune preview (app.preview.NonlinearPreview: run, verdict and the 12-plant band) per
  slider event.
Medians of 200 interleaved calls (50 for the preview); compare ratios, not absolute numbers (2 shared cores).
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from eagle_tuner import sim  # noqa: E402
from eagle_tuner.app.preview import NonlinearPreview  # noqa: E402
from eagle_tuner.core import presets  # noqa: E402


def median_ms(*fs, repeat: int = 200) -> list[float]:
    """Medians (ms) of the calls, interleaved: a burst of the other sessions' load then hits each
    function alike, which keeps the ratios honest on a shared machine (sequential runs moved the
    twin's ratio between 2x and 3.7x; interleaved it stays at 2.0x)."""
    for f in fs:
        f()
    ts: list[list[float]] = [[] for _ in fs]
    for _ in range(repeat):
        for f, t in zip(fs, ts):
            t0 = time.perf_counter()
            f()
            t.append(time.perf_counter() - t0)
    return [1e3 * statistics.median(t) for t in ts]


def main() -> None:
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    sim.warm_up(batch=False)
    p = presets.load("eagle-2018")
    d = p.design()
    tune = sim.tune_step()
    r = tune.run(p.params, d).result
    run, judge = median_ms(
        lambda: sim.simulate(p.params, d, tune.scenario, tune.options), lambda: sim.judge(r)
    )
    print("\n== the Tune step, eagle-2018 (median) ==")
    print(f"sim.simulate (1.5 s, arrays + metrics)  {run:8.3f} ms")
    print(f"sim.judge on its result                 {judge:8.3f} ms   ({judge / run:.2f}x the run)")
    sc = sim.Scenario.step("roll", 10.0, at=0.5)
    flight, twin = median_ms(
        lambda: sim.simulate(p.params, d, sc, sim.SimOptions(metrics_on="flight")),
        lambda: sim.simulate(p.params, d, sc, sim.SimOptions()),
    )
    print("\n== 5 s, roll step, measurement noise (median) ==")
    print(f"metrics on the noisy flight             {flight:8.3f} ms")
    print(f"metrics on the noise-free twin (default){twin:8.3f} ms   ({twin / flight:.2f}x)")
    pv = NonlinearPreview(sim)
    (whole,) = median_ms(lambda: pv(d), repeat=50)
    print("\n== the Tune preview per slider event (median) ==")
    print(
        f"run + verdict + 12-plant band           {whole:8.3f} ms   (the verdict {100 * judge / whole:.0f} %)"
    )
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
