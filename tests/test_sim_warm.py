"""warm_up() and the import boundary of eagle_tuner.sim (real fresh interpreters)."""

import json
import subprocess
import sys
import threading

from eagle_tuner.sim import warm_up, warm_up_async


def test_warm_up_reports_each_kernel_and_is_idempotent():
    first = warm_up()
    assert set(first) == {"run", "sample_step", "native", "batch"}
    assert all(v >= 0.0 for v in first.values())
    assert warm_up() == first


def test_warm_up_async_returns_a_started_thread():
    t = warm_up_async()
    assert isinstance(t, threading.Thread)
    t.join(timeout=120)
    assert not t.is_alive()


def test_sim_imports_neither_viser_nor_zenoh_nor_numba_and_loads_cached_kernels():
    code = (
        "import sys, json, time; t0 = time.perf_counter(); import eagle_tuner.sim as s; "
        "numba_at_import = 'numba' in sys.modules; w = s.warm_up(batch=False); "
        "print(json.dumps({'viser': 'viser' in sys.modules, 'zenoh': 'zenoh' in sys.modules, "
        "'control': 'control' in sys.modules, 'warm': w, 'numba_at_import': numba_at_import, "
        "'numba_after_warm_up': 'numba' in sys.modules}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert not data["viser"] and not data["zenoh"] and not data["control"]
    assert set(data["warm"]) == {"run", "sample_step", "native"}
    # numba is loaded where a numba kernel is first called, not by the import (sim.native's users skip it)
    assert not data["numba_at_import"] and data["numba_after_warm_up"]
