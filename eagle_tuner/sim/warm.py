"""Compile or load the numba kernels (and build sim.native's C library) off the request path: `warm_up()`.

With ``cache=True`` numba stores machine code next to the sources (``eagle_tuner/sim/__pycache__``)
or, when the installed package directory is not writable (a non-editable install into a system
or read-only site-packages), in its user-wide cache: ``$NUMBA_CACHE_DIR`` if set, else the user
cache directory (``~/.cache/numba`` on Linux). Either way a fresh process loads instead of
compiling: about 0.2-0.6 s here instead of 3-10 s. The app calls `warm_up` in a background thread
after the page is up; the first `simulate` then costs what every later one costs.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from ..core.design import ControlSpec, design
from ..core.params import Parameters
from ..core.vehicle_loop import LOOP_HZ
from . import native
from .batch import simulate_batch
from .metrics import metric_array
from .options import SimOptions
from .runner import simulate, simulate_attitudes
from .scenario import Scenario
from .stepper import LoopStepper

__all__ = ["warm_up", "warm_up_async", "cache_ready", "COMPILE_S"]

#: The first compile of every kernel (no numba cache yet), s of wall-clock time: 64 s measured with
#: `eagle-tuner warm` on a fresh NUMBA_CACHE_DIR on this project's 2-core machine at load 5-7
#: (24 s of CPU time), 2.5-3 min reported at load 10-13 (README, "First start"); what the page
#: says the first start takes. Loading the cache afterwards takes about a second.
COMPILE_S = (60.0, 180.0)
#: The kernels `warm_up` compiles (sim/kernel.py's entry points; the rest are inlined into them)
#: The kernels the package calls from Python (each has its own cache entry; the helpers they call
#: are compiled into them): what warm_up compiles and cache_ready checks.
_ENTRY_KERNELS = ("run_twin", "run_measured", "run", "run_metrics", "step_packed", "run_batch")

_lock = threading.Lock()
_done: dict[str, float] = {}


def warm_up(*, batch: bool = True) -> dict[str, float]:
    """Compile (first ever) or load (cached) every kernel specialisation the package calls.

    A second call returns the same numbers at once. Thread-safe.

    Parameters
    ----------
    batch : bool
        Also the parallel batch kernel (simulate_batch, auto-tune); it costs the most to load.

    Returns
    -------
    dict of str to float
        The seconds each took (s), e.g. ``{"run": 0.2, "sample_step": 0.05, "native": 0.01,
        "batch": 0.3}``; "native" is the C library of sim.native (built on the first call ever,
        about a second; `native.status()` says whether it is in use).
    """
    with _lock:
        if _done and ("batch" in _done or not batch):
            return dict(_done)

        p = Parameters()
        c = design(p, ControlSpec()).controller()
        sc = Scenario(duration=0.05)
        if "run" not in _done:
            t0 = time.perf_counter()
            simulate(p, c, sc)  # kernel.run_twin: the default, metrics on the noise-free twin
            simulate(p, c, sc, SimOptions(metrics_on="flight"))  # kernel.run_measured
            simulate_attitudes([p], c, sc)  # kernel.run alone: the robustness band
            metric_array(
                np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)),
                np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)),
                np.zeros((3, 3)),
                np.zeros(3, np.uint8),
                1.0 / LOOP_HZ,
            )  # kernel.run_metrics
            _done["run"] = time.perf_counter() - t0
        if "sample_step" not in _done:
            t0 = time.perf_counter()
            LoopStepper(p, c).step(np.array([1.0, 0.0, 0.0, 0.0]))
            _done["sample_step"] = time.perf_counter() - t0
        if "native" not in _done:
            t0 = time.perf_counter()
            native.library()  # built once per machine into the user cache; None where no compiler is found
            _done["native"] = time.perf_counter() - t0
        if batch and "batch" not in _done:
            t0 = time.perf_counter()
            simulate_batch([p, p], c, sc)
            _done["batch"] = time.perf_counter() - t0
        return dict(_done)


def cache_ready() -> bool | None:
    """Whether numba's cache holds every kernel of the package, valid for these sources.

    Reads each dispatcher's cache index (numba's FunctionCache, private to numba; its index is
    stamped with the source file's time and size, so an edited kernel reads False).

    Returns
    -------
    bool or None
        True: a start loads them in about a second; False: it compiles them (`COMPILE_S`); None if
        this numba does not say.
    """
    from . import kernel  # lazy: numba's import, ~0.5 s; `import eagle_tuner.sim` stays without it

    try:
        for name in _ENTRY_KERNELS:
            if not getattr(kernel, name)._cache._cache_file._load_index():
                return False
        return True
    except Exception:  # another numba: unknown, not an error
        return None


def warm_up_async(*, batch: bool = True) -> threading.Thread:
    """`warm_up` in a daemon thread (started); join it if you need to wait.

    Parameters
    ----------
    batch : bool
        Passed to `warm_up`.

    Returns
    -------
    threading.Thread
        The started thread.
    """
    t = threading.Thread(target=warm_up, kwargs={"batch": batch}, name="eagle-sim-warm-up", daemon=True)
    t.start()
    return t
