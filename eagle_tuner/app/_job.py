"""Background work for a panel (auto-tune search, model fit): never on viser's pool.

`BackgroundJob` runs one job at a time on a daemon thread. `run_in_worker` runs a function in a
separate, limited process: what a file from the browser makes us do (an uploaded MCAP's
decompression and fit) must not take the memory, the GIL or the cores the other tabs' answers
need (a 33 KB upload that inflates to 1 GiB added 1 GB to the app and other tabs'
round trips rose from 13 ms to 90-350 ms). The worker is a fresh interpreter (spawn), at the lowest priority,
with an address-space and a CPU-time limit, killed at a wall-clock limit; at most `MAX_WORKERS`
run at once in the app, so uploads from many tabs queue nowhere: the next is refused at once.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import resource
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import TypeVar

__all__ = ["BackgroundJob", "WorkerLimits", "WorkerFailed", "run_in_worker", "MAX_WORKERS"]

_log = logging.getLogger(__name__)

#: Limited worker processes running at once in one app (two cores: one stays for the tabs).
MAX_WORKERS = 1
_slots = threading.BoundedSemaphore(MAX_WORKERS)


class BackgroundJob:
    """Runs `target(*args)` on one daemon thread; a second start while it runs is refused.

    A target that raises does not end silently: `on_error(exception)` is called on the job's thread
    (the panel shows it on the page) and one line is logged. The panels catch what they expect;
    this is for what nobody expected (an OverflowError from a recording's extreme times)."""

    def __init__(self, name: str, *, on_error: Callable[[Exception], None] | None = None):
        self._name = name
        self._on_error = on_error
        self._thread: threading.Thread | None = None
        self.failures = 0  #: targets that raised (tests)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self, target: Callable[..., object], *args: object) -> None:
        self._thread = threading.Thread(target=self._run, args=(target, args), name=self._name, daemon=True)
        self._thread.start()

    def _run(self, target: Callable[..., object], args: tuple) -> None:
        try:
            target(*args)
        except Exception as e:  # noqa: BLE001 - told to the page, never a silent dead thread
            _log.warning("%s: the job failed: %s: %s", self._name, type(e).__name__, str(e)[:200])
            _log.debug("%s: the job's traceback", self._name, exc_info=True)
            self.failures += 1  # counted before the page is told: whoever sees the message sees the count
            if self._on_error is not None:
                try:
                    self._on_error(e)
                except Exception as e2:  # noqa: BLE001 - a closed tab cannot be told
                    _log.warning("%s: could not show the failure: %s: %s", self._name, type(e2).__name__, e2)

    def wait(self, timeout: float | None = None) -> bool:
        """Join the job (tests, shutdown); True when none is running."""
        t = self._thread
        if t is not None:
            t.join(timeout)
        return t is None or not t.is_alive()


@dataclass(frozen=True)
class WorkerLimits:
    memory_bytes: int = 1536 * 2**20  #: address space of the worker (numpy and matplotlib need ~0.6 GiB)
    cpu_s: int = 120  #: CPU seconds before the kernel stops it
    wall_s: float = 180.0  #: seconds before it is killed
    nice: int = 19  #: scheduling: the lowest priority, the app's own threads (the tabs) come first


class WorkerFailed(RuntimeError):
    """The worker could not finish: a one-line reason for the page (limit hit, busy, crashed, or
    the target raised: then `kind` is its exception's class name, e.g. "FitError")."""

    def __init__(self, message: str, kind: str = ""):
        super().__init__(message)
        self.kind = kind


def _child(
    conn: Connection, target: Callable[..., object], args: tuple[object, ...], limits: WorkerLimits
) -> None:
    try:
        os.nice(limits.nice)
        resource.setrlimit(resource.RLIMIT_AS, (limits.memory_bytes, limits.memory_bytes))
        resource.setrlimit(resource.RLIMIT_CPU, (limits.cpu_s, limits.cpu_s + 5))
    except (OSError, ValueError):  # a platform without these limits: the wall limit still holds
        pass
    try:
        outcome = ("ok", target(*args))
    except MemoryError:
        outcome = ("memory", f"more than {limits.memory_bytes // 2**20} MiB of memory needed")
    except BaseException as e:  # noqa: BLE001 - everything reaches the page as one line
        outcome = ("error", (type(e).__name__, str(e).splitlines()[0] if str(e) else ""))
    # Out of the except blocks: the failed job's frames (and the memory they hold) are released.
    try:
        conn.send(outcome)
    except MemoryError:
        os._exit(_NO_MEMORY)
    finally:
        conn.close()


#: The worker's exit code when even its answer did not fit in its memory limit.
_NO_MEMORY = 3


R = TypeVar("R")


def run_in_worker(
    target: Callable[..., R],
    *args: object,
    limits: WorkerLimits = WorkerLimits(),
    progress: Callable[[float], None] | None = None,
    cancel: threading.Event | None = None,
) -> R:
    """`target(*args)` in a limited worker process (module doc); its result, or its exception
    re-raised here, or WorkerFailed with a one-line reason. `target` and `args` must pickle
    (a module-level function). `progress(seconds)` is called about once a second while it runs;
    `cancel` set (the tab closed) kills the worker within about a second (WorkerFailed)."""
    if not _slots.acquire(blocking=False):
        raise WorkerFailed("another upload or fit is being processed in this app; try again when it ends")
    try:
        ctx = multiprocessing.get_context("spawn")
        parent, child = ctx.Pipe(duplex=False)
        proc = ctx.Process(target=_child, args=(child, target, args, limits), daemon=True)
        proc.start()
        child.close()
        t0 = time.monotonic()
        try:
            while not parent.poll(0.5):
                elapsed = time.monotonic() - t0
                if cancel is not None and cancel.is_set():
                    raise WorkerFailed("cancelled")
                if not proc.is_alive():
                    raise WorkerFailed(_died(proc.exitcode, limits))
                if elapsed > limits.wall_s:
                    raise WorkerFailed(f"stopped after {limits.wall_s:.0f} s (the limit for one job)")
                if progress is not None:
                    progress(elapsed)
            try:
                kind, value = parent.recv()
            except EOFError:
                proc.join(5.0)
                raise WorkerFailed(_died(proc.exitcode, limits)) from None
        finally:
            if proc.is_alive():
                proc.kill()
            proc.join(5.0)
            parent.close()
    finally:
        _slots.release()
    if kind == "ok":
        return value
    if kind == "memory":
        raise WorkerFailed(value, "MemoryError")
    raise WorkerFailed(value[1], value[0])


def _died(code: int | None, limits: WorkerLimits) -> str:
    if code is not None and code < 0:
        sig = -code
        if sig in (signal.SIGXCPU, signal.SIGKILL):
            return (
                f"stopped: more than {limits.cpu_s} s of CPU or {limits.memory_bytes // 2**20} MiB of memory"
            )
        return f"the worker died ({signal.Signals(sig).name})"
    if code == _NO_MEMORY:
        return f"more than {limits.memory_bytes // 2**20} MiB of memory needed"
    return f"the worker ended without an answer (exit code {code})"
