"""Derivative-free minimisers of a batch cost f(X (P, d)) -> (P,) inside a box, with one driver.

- ``cmaes``: (mu/mu_w, lambda)-CMA-ES (Hansen, "The CMA Evolution Strategy: A Tutorial", 2016,
  eqs. of the "purecma" reference) with IPOP restarts (population doubled after stagnation). Each
  generation's lambda points go to f in one batch. Points outside the box are evaluated at their
  projection plus the squared distance to it (a smooth boundary penalty).
- ``pycma``: the same strategy from pycma (``cma``, N. Hansen's own implementation: active
  covariance update, bounds by its BoundTransform), with the same IPOP restarts and our seeded
  generator; one generation per batch.
- ``nelder-mead``: scipy.optimize.minimize(method="Nelder-Mead") with bounds; one point per call.
- ``ga``: a real-coded genetic algorithm with the original EAGLE team's settings, population 1024
  and 50 generations, operators as MATLAB's ``ga`` defaults: 5 % elite, crossover fraction 0.8
  (scattered crossover), tournament selection of 2, Gaussian mutation shrinking linearly to zero
  over the generations (initial scale 10 % of the box).

`minimise` runs one of them under a budget (wall time, evaluations), a target cost (stops as soon
as a point reaches it), a stop flag (threading.Event) and a progress callback; it always returns
the best point seen, and the history (evaluations, seconds, best cost) for benchmarks.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from .spec import AutotuneError

__all__ = ["Method", "METHODS", "OptResult", "minimise", "GA_POPULATION", "GA_GENERATIONS"]

Method = Literal["cmaes", "pycma", "nelder-mead", "ga"]
METHODS: tuple[str, ...] = ("cmaes", "pycma", "nelder-mead", "ga")
GA_POPULATION = 1024
GA_GENERATIONS = 50
#: IPOP stops doubling here so one generation stays short (a stop button answers within ~0.2 s)
_LAMBDA_CAP = 128

StopReason = Literal["target", "time", "evals", "stopped", "stagnated", "finished"]
#: Stagnation (see `minimise`): an improvement smaller than this share of the best cost does not count
STALL_TOL = 0.01


@dataclass(frozen=True, eq=False)
class OptResult:
    #: the best point; None when nothing finite was evaluated (stopped before the first batch, or
    #: every cost was inf/NaN)
    x: np.ndarray | None
    f: float
    evals: int
    iterations: int
    reason: StopReason
    seconds: float
    history: tuple = field(default=())  #: (evals, seconds, best cost) after each batch that improved


class _Stop(Exception):
    pass


class _Driver:
    def __init__(
        self,
        f: Callable[[np.ndarray], np.ndarray],
        *,
        max_time: float | None,
        max_evals: int | None,
        target: float | None,
        stop: threading.Event | None,
        on_iter: Callable[..., None] | None,
        min_interval: float,
        stall_evals: int | None = None,
    ) -> None:
        self.f, self.max_time, self.max_evals, self.target = f, max_time, max_evals, target
        self.stop, self.on_iter, self.min_interval = stop, on_iter, min_interval
        self.stall_evals = stall_evals
        self._ref_f = math.inf  # the best cost at the last improvement by more than STALL_TOL
        self._ref_evals = 0
        self.t0 = time.perf_counter()
        self.evals = 0
        self.calls = 0
        self.best_x: np.ndarray | None = None
        self.best_f = math.inf
        self.history: list[tuple[int, float, float]] = []
        self.reason: StopReason = "finished"
        self._last_cb = -math.inf

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def check(self) -> None:
        if self.stop is not None and self.stop.is_set():
            self.reason = "stopped"
            raise _Stop
        if self.max_time is not None and self.elapsed() >= self.max_time:
            self.reason = "time"
            raise _Stop
        if self.max_evals is not None and self.evals >= self.max_evals:
            self.reason = "evals"
            raise _Stop

    def __call__(self, X: np.ndarray) -> np.ndarray:
        self.check()
        X = np.atleast_2d(X)
        F = np.asarray(self.f(X), dtype=float).reshape(-1)
        F = np.where(np.isfinite(F), F, np.inf)
        self.evals += X.shape[0]
        self.calls += 1
        i = int(np.argmin(F))
        if F[i] < self.best_f:
            self.best_f, self.best_x = float(F[i]), X[i].copy()
            self.history.append((self.evals, self.elapsed(), self.best_f))
        now = self.elapsed()
        hit = self.target is not None and self.best_f <= self.target
        if self.on_iter is not None and (hit or now - self._last_cb >= self.min_interval):
            self._last_cb = now
            self.on_iter(self.calls, self.best_x, self.best_f, self.evals)
        if hit:
            self.reason = "target"
            raise _Stop
        if self.best_f < self._ref_f * (1.0 - STALL_TOL) or not math.isfinite(self._ref_f):
            self._ref_f, self._ref_evals = self.best_f, self.evals
        elif self.stall_evals is not None and self.evals - self._ref_evals >= max(
            self.stall_evals, self._ref_evals
        ):
            self.reason = "stagnated"
            raise _Stop
        return F


def _cmaes(
    f: _Driver,
    x0: np.ndarray,
    sigma0: float,
    lo: np.ndarray,
    hi: np.ndarray,
    rng: np.random.Generator,
    popsize: int | None,
) -> None:
    n = x0.size
    lam0 = popsize or max(16, 4 + int(3 * math.log(n)))
    lam = lam0
    start = x0.copy()
    while True:
        mu = lam // 2
        w = math.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
        w /= w.sum()
        mueff = 1.0 / np.sum(w**2)
        cc = (4 + mueff / n) / (n + 4 + 2 * mueff / n)
        cs = (mueff + 2) / (n + mueff + 5)
        c1 = 2 / ((n + 1.3) ** 2 + mueff)
        cmu = min(1 - c1, 2 * (mueff - 2 + 1 / mueff) / ((n + 2) ** 2 + mueff))
        damps = 1 + 2 * max(0.0, math.sqrt((mueff - 1) / (n + 1)) - 1) + cs
        chin = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))
        m, sigma = start.copy(), float(sigma0)
        C, pc, ps = np.eye(n), np.zeros(n), np.zeros(n)
        best_here, stall, g = math.inf, 0, 0
        while True:
            d2, B = np.linalg.eigh(C)
            D = np.sqrt(np.maximum(d2, 1e-20))
            Z = rng.standard_normal((lam, n))
            Y = (Z * D) @ B.T
            X = m + sigma * Y
            Xc = np.clip(X, lo, hi)
            F = f(Xc) + np.sum((X - Xc) ** 2, axis=1)
            order = np.argsort(F)
            sel = Y[order[:mu]]
            yw = w @ sel
            m = m + sigma * yw
            inv_sqrt = B @ np.diag(1 / D) @ B.T
            ps = (1 - cs) * ps + math.sqrt(cs * (2 - cs) * mueff) * (inv_sqrt @ yw)
            g += 1
            hsig = np.linalg.norm(ps) / math.sqrt(1 - (1 - cs) ** (2 * g)) / chin < 1.4 + 2 / (n + 1)
            pc = (1 - cc) * pc + hsig * math.sqrt(cc * (2 - cc) * mueff) * yw
            C = (
                (1 - c1 - cmu) * C
                + c1 * (np.outer(pc, pc) + (1 - hsig) * cc * (2 - cc) * C)
                + cmu * (sel.T * w) @ sel
            )
            C = 0.5 * (C + C.T)
            sigma *= math.exp(min(1.0, (cs / damps) * (np.linalg.norm(ps) / chin - 1)))
            fbest = float(F[order[0]])
            if not math.isfinite(best_here) or fbest < best_here - 1e-12 * max(1e-300, abs(best_here)):
                best_here, stall = fbest, 0
            else:
                stall += 1
            if sigma * D.max() < 1e-6 or stall > 10 + int(30 * n / lam) or sigma > 1e3:
                break
        lam = min(2 * lam, max(lam0, _LAMBDA_CAP))  # IPOP restart from a random point of the box
        start = lo + (hi - lo) * rng.random(n)


def _cma() -> Any:
    """pycma, imported on first use (before the search's clock starts, so the budget is the search's)."""
    # lazy: `import cma` loads scipy.stats and matplotlib.pyplot, 1.3 s on a quiet host and 4-13 s
    # at load 15-25 here (measured 2026-12-21 after numpy and scipy.linalg); only this method needs it
    import cma

    return cma


def _pycma(
    f: _Driver,
    x0: np.ndarray,
    sigma0: float,
    lo: np.ndarray,
    hi: np.ndarray,
    rng: np.random.Generator,
    popsize: int | None,
) -> None:
    cma = _cma()
    n = x0.size
    lam0 = popsize or max(16, 4 + int(3 * math.log(n)))
    lam = lam0
    start = x0.copy()
    while True:
        es = cma.CMAEvolutionStrategy(
            start,
            float(sigma0),
            {
                "popsize": lam,
                "bounds": [lo.tolist(), hi.tolist()],
                # our generator, so no global numpy seed is set or read (and a seed replays)
                "randn": lambda *shape: rng.standard_normal(shape),
                "verbose": -9,
                "verb_log": 0,
                "verb_disp": 0,
                "signals_filename": "",  # no signals file is read from the working directory
                "tolx": 1e-6,
            },
        )
        while not es.stop():
            X = np.asarray(es.ask())
            F = f(X)
            es.tell(list(X), np.where(np.isfinite(F), F, 1e300).tolist())
        lam = min(2 * lam, max(lam0, _LAMBDA_CAP))  # IPOP restart from a random point of the box
        start = lo + (hi - lo) * rng.random(n)


def _nelder_mead(
    f: _Driver,
    x0: np.ndarray,
    sigma0: float,
    lo: np.ndarray,
    hi: np.ndarray,
    rng: np.random.Generator,
    popsize: int | None,
) -> None:
    # lazy: scipy.optimize costs ~130 ms on top of eagle_tuner.autotune (python -X importtime,
    # 2026-12-15) and only this non-default method uses it
    import scipy.optimize

    n = x0.size
    while True:
        simplex = np.vstack([x0] + [np.clip(x0 + sigma0 * np.eye(n)[i], lo, hi) for i in range(n)])
        scipy.optimize.minimize(
            lambda x: float(f(x[None, :])[0]),
            x0,
            method="Nelder-Mead",
            bounds=list(zip(lo, hi)),
            options={
                "initial_simplex": simplex,
                "xatol": 1e-4,
                "fatol": 1e-9,
                "maxfev": 100000,
                "adaptive": True,
            },
        )
        x0 = lo + (hi - lo) * rng.random(n)  # converged without reaching the target: restart


def _ga(
    f: _Driver,
    x0: np.ndarray,
    sigma0: float,
    lo: np.ndarray,
    hi: np.ndarray,
    rng: np.random.Generator,
    popsize: int | None,
    generations: int = GA_GENERATIONS,
) -> None:
    N = popsize or GA_POPULATION
    n = x0.size
    pop = lo + (hi - lo) * rng.random((N, n))
    pop[0] = x0
    n_elite = int(math.ceil(0.05 * N))
    n_cross = int(round(0.8 * (N - n_elite)))
    n_mut = N - n_elite - n_cross
    for g in range(generations):
        F = f(pop)
        order = np.argsort(F)

        # pop and F are this generation's: bound as defaults so pick never sees a later generation.
        def pick(k: int, pop: np.ndarray = pop, F: np.ndarray = F) -> np.ndarray:
            a, b = rng.integers(0, N, k), rng.integers(0, N, k)
            return pop[np.where(F[a] <= F[b], a, b)]

        elite = pop[order[:n_elite]]
        p1, p2 = pick(n_cross), pick(n_cross)
        mask = rng.random((n_cross, n)) < 0.5
        kids = np.where(mask, p1, p2)
        scale = 0.1 * (hi - lo) * (1.0 - g / generations)
        mutants = np.clip(pick(n_mut) + rng.standard_normal((n_mut, n)) * scale, lo, hi)
        pop = np.vstack([elite, kids, mutants])


_IMPLS = {"cmaes": _cmaes, "pycma": _pycma, "nelder-mead": _nelder_mead, "ga": _ga}


def minimise(
    f: Callable[[np.ndarray], np.ndarray],
    x0: npt.ArrayLike,
    bounds: tuple[npt.ArrayLike, npt.ArrayLike],
    *,
    method: Method = "cmaes",
    sigma0: float = 1.0,
    popsize: int | None = None,
    seed: int = 0,
    max_time: float | None = 10.0,
    max_evals: int | None = None,
    target: float | None = 0.0,
    stop: threading.Event | None = None,
    on_iter: Callable[[int, np.ndarray, float, int], None] | None = None,
    min_interval: float = 0.1,
    stall_evals: int | None = None,
) -> OptResult:
    """Minimise the batch cost f over the box `bounds` = (lo, hi) from x0 (module doc).

    on_iter(iteration, best_x, best_f, evals) is called at most every `min_interval` seconds and
    when the target is reached; it runs on the caller's thread. stall_evals: stop with reason
    "stagnated" once the best cost has not improved by more than STALL_TOL (1 %) of itself for
    max(stall_evals, evaluations before that last improvement) evaluations (so a plateau must
    last as long as the search that reached it); None never stops for that.
    """
    if method not in _IMPLS:
        raise AutotuneError("method", method, f"one of {METHODS}")
    lo, hi = (np.asarray(b, dtype=float) for b in bounds)
    start = np.clip(np.asarray(x0, dtype=float), lo, hi)
    rng = np.random.default_rng(seed)
    if method == "pycma":
        _cma()
    drv = _Driver(
        f,
        max_time=max_time,
        max_evals=max_evals,
        target=target,
        stop=stop,
        on_iter=on_iter,
        min_interval=min_interval,
        stall_evals=stall_evals,
    )
    try:
        drv(start[None, :])
        _IMPLS[method](drv, start, sigma0, lo, hi, rng, popsize)
    except _Stop:
        pass
    if on_iter is not None and drv.best_x is not None:
        on_iter(drv.calls, drv.best_x, drv.best_f, drv.evals)
    return OptResult(
        x=drv.best_x,
        f=drv.best_f,
        evals=drv.evals,
        iterations=drv.calls,
        reason=drv.reason,
        seconds=drv.elapsed(),
        history=tuple(drv.history),
    )
