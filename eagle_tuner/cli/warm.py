"""`eagle-tuner warm`: build numba's cache of the simulator's kernels, so the app's first start
loads them (about a second) instead of compiling them (minutes on a loaded 2-core machine), and
the simulator's C library that `review` flies its what-ifs with (sim.native)."""

from __future__ import annotations

import argparse
import os
import time


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "warm",
        help="compile the simulator's kernels into numba's cache (once; the app then starts warm)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    # lazy: the simulator (~0.35 s) and numba, which only this command and the app's warm-up load
    from ..sim import native, warm

    where = (
        os.environ.get("NUMBA_CACHE_DIR")
        or "beside the sources (eagle_tuner/sim/__pycache__) or ~/.cache/numba"
    )
    state = warm.cache_ready()
    if state is True:
        print(f"numba cache {where}: complete; loading it")
    else:
        lo, hi = (round(x / 60) for x in warm.COMPILE_S)
        print(
            f"numba cache {where}: {'incomplete' if state is False else 'unknown'}; compiling the kernels "
            f"(about {lo}-{hi} min on a loaded 2-core machine, once)",
            flush=True,
        )
    parts = warm.warm_up(batch=True)
    total = time.perf_counter() - t0
    print(", ".join(f"{k} {v:.1f} s" for k, v in parts.items()) + f"; {total:.1f} s in all")
    # what flies the what-ifs of `review` and the Review tab
    print(f"the C build of the simulator (sim.native): {native.status()}")
    if warm.cache_ready() is False:
        print(
            "the cache could not be written (a read-only install?): set NUMBA_CACHE_DIR to a writable directory"
        )
        return 1
    print("the app's simulator now loads from the cache at its start")
    return 0
