"""`eagle-tuner warm` and what the page says while the simulator warms up."""

from __future__ import annotations

import os
import subprocess
import sys

from eagle_tuner.app.warmup import warming_note
from eagle_tuner.sim import warm


def _env(**extra) -> dict:
    env = dict(os.environ)
    env.update(extra)
    return env


def test_an_empty_numba_cache_reads_incomplete(tmp_path):
    code = "from eagle_tuner.sim import warm; print(warm.cache_ready())"
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=_env(NUMBA_CACHE_DIR=str(tmp_path)),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_warm_with_a_complete_cache_loads_it_and_says_so():
    warm.warm_up(batch=True)  # the suite's usual state: the cache beside the sources, complete
    assert warm.cache_ready() is True
    out = subprocess.run(
        [sys.executable, "-m", "eagle_tuner", "warm"], env=_env(), capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert "complete; loading it" in out.stdout and "s in all" in out.stdout, out.stdout
    assert "the C build of the simulator (sim.native): c: " in out.stdout, out.stdout  # review's what-ifs


def test_the_page_says_how_long_warming_takes():
    cold = warming_note(False, warm.COMPILE_S)
    lo, hi = (round(x / 60) for x in warm.COMPILE_S)
    assert f"about {lo}-{hi} min" in cold and "first start only" in cold and "eagle-tuner warm" in cold
    assert "about a second" in warming_note(True, warm.COMPILE_S)
