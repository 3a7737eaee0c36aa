"""The simulator's loop compiled from C (sim/c/eagle_sim.c), for a process that flies a few runs.

`run_prepared(pr)` flies a `runner.Prepared` as `runner.run_prepared` does (the noisy flight and,
with ``pr.twin``, its noise-free twin; the metrics on the twin) and returns the same SimResult,
within 1e-12 in every row and 1e-9 in the metrics (tests/test_sim_native.py);
`runner.run_prepared` flies numba (sim/kernel.py).

Why a second build of one loop: a fresh process pays about 1.2 s of CPU before numba's first cached
kernel has run (numba's import ~0.5 s, then its lowering registries and the cached machine code
~0.7 s, measured with cProfile on this project's machine), and `eagle-tuner review` of a 30 s
flight flies one what-if and, with the disturbance, three 4 s runs: 0.03 s of work. The C library
loads in about a millisecond and flies a what-if as fast as numba does (benchmarks/bench_review.py).
The review flies it (review.whatif, review.trim, review.step), in the shell and in the app's Review
tab; everything else (the Tune page, the live stepper, batches, auto-tune) keeps numba.

The library is built on first use with the system C compiler (``$CC``, else ``cc``; C99,
``-Wall -Wextra -Werror -O3``; tests also build it under ``-fsanitize=address,undefined``) into the
user cache: ``$EAGLE_TUNER_CACHE/sim``, else ``~/.cache/eagle_tuner/sim``, named by a hash of the
source, the flags and the compiler, built in a temporary file and moved into place so that two
processes building at once both load a whole library. `eagle-tuner warm` builds it too. Where there
is no compiler, or the build fails, or ``EAGLE_TUNER_NATIVE=0``, `run_prepared` flies numba and
`status()` says why.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import TypedDict

import numpy as np

from .columns import (
    M_OVERSHOOT,
    M_PEAK_ERR,
    M_PEAK_U,
    M_RISE,
    M_SATURATED,
    M_SETTLING,
    M_SSE,
    N_METRICS,
    TINY,
)
from .plant import CTRL_SIZE, PLANT_SIZE, SimError
from .result import SimResult
from .runner import Prepared, make_result, zero_noise
from .runner import run_prepared as run_prepared_numba

__all__ = ["SOURCE", "CFLAGS", "NativeError", "run_prepared", "library", "build", "status", "cache_dir"]

log = logging.getLogger(__name__)

SOURCE = Path(__file__).resolve().parent / "c" / "eagle_sim.c"
#: The flags of every build: the project's C standard (firmware/build.py's), a shared library, and
#: -O3 -fno-math-errno (sqrt without errno's branch), which fly a whole 341 s log's what-if as fast
#: as numba does (benchmarks/bench_review.py; -O2 was ~10 % slower). No -march=native: one build
#: serves every machine that shares the cache. ISO C99 contracts nothing into FMA, numba's kernel
#: does: the two differ in the last bits (1e-15 on the shared logs' what-ifs).
CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O3", "-fno-math-errno", "-shared", "-fPIC")
#: The interface version the library must answer (eagle_sim_abi in the C source).
ABI = 1


class NativeError(RuntimeError):
    """The C library could not be built or loaded (the compiler's output or the reason inside)."""


def _defines() -> tuple[str, ...]:
    """The numbers the C source compiles in, from sim/columns.py (stated there once)."""
    cols = {
        "RISE": M_RISE,
        "OVERSHOOT": M_OVERSHOOT,
        "SETTLING": M_SETTLING,
        "SSE": M_SSE,
        "PEAK_ERR": M_PEAK_ERR,
        "PEAK_U": M_PEAK_U,
        "SATURATED": M_SATURATED,
    }
    return (
        *(f"-DEAGLE_M_{k}={v}" for k, v in cols.items()),
        f"-DEAGLE_N_METRICS={N_METRICS}",
        f"-DEAGLE_TINY={TINY!r}",
    )


def cache_dir() -> Path:
    """Where the built library is kept: ``$EAGLE_TUNER_CACHE/sim``, else ``~/.cache/eagle_tuner/sim``.

    Returns
    -------
    Path
        The directory (not created here; `build` creates it).
    """
    env = os.environ.get("EAGLE_TUNER_CACHE")
    if env:
        return Path(env) / "sim"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "eagle_tuner" / "sim"


def build(
    *, cc: str | None = None, flags: Sequence[str] = (), cache: str | os.PathLike | None = None
) -> Path:
    """The shared library of sim/c/eagle_sim.c, compiled once per source, flags and compiler.

    Parameters
    ----------
    cc : str, optional
        The C compiler (default ``$CC``, else ``cc``).
    flags : sequence of str
        Added to CFLAGS (the tests add the sanitizers).
    cache : path, optional
        The directory of built libraries (default `cache_dir()`).

    Returns
    -------
    Path
        The library, built now or found built.

    Raises
    ------
    NativeError
        No compiler, or it failed (its output in the message).
    """
    cc = cc or os.environ.get("CC") or "cc"
    args = (*CFLAGS, *_defines(), *flags)
    h = hashlib.sha256(SOURCE.read_bytes() + b"\0" + repr((cc, args)).encode())
    root = Path(cache) if cache is not None else cache_dir()
    lib = root / f"eagle_sim-{h.hexdigest()[:20]}.so"
    if lib.is_file():
        return lib
    if shutil.which(cc) is None:
        raise NativeError(f"C compiler {cc!r} not found (install gcc, or set CC)")
    root.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="eagle-sim-build-", dir=root) as tmp:
        out = Path(tmp) / lib.name
        try:
            r = subprocess.run(
                [cc, *args, "-o", str(out), str(SOURCE), "-lm"], capture_output=True, text=True, timeout=120
            )
        except (OSError, subprocess.TimeoutExpired) as e:
            raise NativeError(f"{cc} could not build {SOURCE.name}: {e}") from None
        if r.returncode != 0:
            raise NativeError(f"{cc} {' '.join(args[:3])} ... {SOURCE.name} failed:\n{r.stdout}{r.stderr}")
        os.replace(out, lib)
    log.info("built %s", lib)
    return lib


_P = ctypes.c_void_p
_I = ctypes.c_int
_D = ctypes.c_double
_L = ctypes.c_long


def load(path: str | os.PathLike) -> ctypes.CDLL:
    """The library at `path` with its function's argument types declared; NativeError if it is not ours."""
    try:
        lib = ctypes.CDLL(str(path))
        abi = lib.eagle_sim_abi()
    except (OSError, AttributeError) as e:
        raise NativeError(f"{path}: not loadable as the simulator's library ({e})") from None
    if abi != ABI:
        raise NativeError(f"{path}: interface {abi}, expected {ABI}")
    fn = lib.eagle_sim_fly
    # x0 xh0 ctrl pc obs sat delay substeps Ts wlim n qref noise quiet torque
    # X XH U S X2 XH2 U2 S2 M scratch rows
    fn.argtypes = [_P, _P, _P, _P, _I, _I, _I, _I, _D, _D, _L, _P, _P, _P, _P, *([_P] * 11)]
    fn.restype = _I
    return lib


_lock = threading.Lock()


class _State(TypedDict, total=False):
    lib: ctypes.CDLL  #: the loaded library, once built and loaded
    why: str  #: why there is none (no compiler, a failed build, EAGLE_TUNER_NATIVE=0)


_state: _State = {}


def library() -> ctypes.CDLL | None:
    """The loaded library (built on first use), or None where it cannot be (`status` says why).

    Returns
    -------
    ctypes.CDLL or None
        The C simulator, loaded once per process; None when there is no compiler, the build
        failed or ``EAGLE_TUNER_NATIVE=0`` (numba flies instead).
    """
    lib = _state.get("lib")
    if lib is not None or "why" in _state:
        return lib
    with _lock:
        if "lib" not in _state and "why" not in _state:
            if os.environ.get("EAGLE_TUNER_NATIVE", "1") == "0":
                _state["why"] = "EAGLE_TUNER_NATIVE=0"
            else:
                try:
                    _state["lib"] = load(build())
                except NativeError as e:
                    _state["why"] = str(e)
                    log.warning("the simulator's C library is not available, numba flies instead: %s", e)
    return _state.get("lib")


def status() -> str:
    """Which simulator flies `run_prepared`, for `eagle-tuner warm` and the logs.

    Returns
    -------
    str
        ``c: <path of the library>`` when the C library flies, else ``numba: <the reason>``.
    """
    lib = library()
    return f"c: {lib._name}" if lib is not None else f"numba: {_state.get('why')}"


def _ptr(a: np.ndarray) -> int:
    return a.ctypes.data


def _in(name: str, a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """`a` as the C-contiguous float64 array of `shape` the library reads (no copy when it is one):
    the C code trusts the shapes, so they are checked here."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.shape != shape:
        raise SimError(f"Prepared.{name}", f"an array of shape {a.shape}", f"shape {shape}")
    return a


def fly(pr: Prepared, lib: ctypes.CDLL) -> SimResult:
    """`pr` flown by the C library `lib` (the module doc); the result of `runner.run_prepared`."""
    n = int(pr.t.size)
    x0, xh0 = _in("x0", pr.x0, (10,)), _in("xh0", pr.xh0, (9,))
    ctrl, pc = _in("ctrl", pr.ctrl, (CTRL_SIZE,)), _in("pc", pr.pc, (PLANT_SIZE,))
    qref, noise = _in("qref", pr.qref, (n, 4)), _in("noise", pr.noise, (n, 9))
    torque = _in("torque", pr.torque, (n, 3))
    X, XH, U, S = np.empty((n, 10)), np.empty((n, 9)), np.empty((n, 3)), np.empty(n, dtype=np.uint8)
    if pr.twin:
        quiet = zero_noise(n)
        X2, XH2, U2, S2 = np.empty((n, 10)), np.empty((n, 9)), np.empty((n, 3)), np.empty(n, dtype=np.uint8)
        twin_ptrs: list[int | None] = [_ptr(quiet), _ptr(X2), _ptr(XH2), _ptr(U2), _ptr(S2)]
    else:
        twin_ptrs = [None] * 5
    M = np.empty((3, N_METRICS))
    scratch = np.empty(10 * n)
    rows = (ctypes.c_long * 2)()
    # fmt: off
    flags = lib.eagle_sim_fly(
        _ptr(x0), _ptr(xh0), _ptr(ctrl), _ptr(pc), int(pr.obs), int(pr.sat), int(bool(pr.delay)),
        int(pr.substeps), float(pr.Ts), float(pr.omega_limit), n, _ptr(qref), _ptr(noise),
        twin_ptrs[0], _ptr(torque), _ptr(X), _ptr(XH), _ptr(U), _ptr(S),
        *twin_ptrs[1:], _ptr(M), _ptr(scratch), rows,
    )
    # fmt: on
    r1 = int(rows[0])
    if not pr.twin:
        return make_result(pr, X[:r1], XH[:r1], U[:r1], S[:r1], bool(flags & 1), M)
    r2 = int(rows[1])
    twin = make_result(pr, X2[:r2], XH2[:r2], U2[:r2], S2[:r2], bool(flags & 2), M)
    return make_result(pr, X[:r1], XH[:r1], U[:r1], S[:r1], bool(flags & 1), twin.metrics, twin)


def run_prepared(pr: Prepared) -> SimResult:
    """`runner.run_prepared(pr)`, flown by the C library where it is available, else by numba.

    Parameters
    ----------
    pr : runner.Prepared
        The prepared run (`runner.prepare`): parameters, gains, grid, references and noise.

    Returns
    -------
    SimResult
        The same result as `runner.run_prepared(pr)` (equal to 1e-12 per sample,
        tests/test_sim_native.py).
    """
    lib = library()
    if lib is None or pr.t.size == 0:
        return run_prepared_numba(pr)
    return fly(pr, lib)
