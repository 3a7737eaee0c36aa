"""simulate(): one closed-loop run of a Scenario in the compiled kernel.

`prepare` turns (params, controller, scenario, options) into the flat inputs of `kernel.run`,
noise included (drawn here, outside the kernel, from ``numpy.random.default_rng(seed)`` as one
(N, 9) standard-normal block scaled by the standard deviations: columns 0-5 measurement noise on
y = (q1..q3, w), 6-8 process noise on u). The same `Prepared` feeds `sim/reference.py`, so the
fast and the readable paths see identical inputs. LoopStepper draws the same stream in chunks, so a
stepper and `simulate` with the same seed fly the same flight.
"""

from __future__ import annotations

import functools
import math
import threading
import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..core.design import Design, ObserverSpec
from ..core.gainset import Controller
from ..core.params import Parameters
from .columns import N_METRICS
from .metrics import Metrics, from_array, metric_array
from .options import SimOptions
from .plant import SimError, observer_code, pack_controller, pack_plant, saturation_code
from .result import SimResult
from .scenario import Scenario, sample_scenario

__all__ = [
    "simulate",
    "simulate_attitudes",
    "prepare",
    "Prepared",
    "as_controller",
    "initial_states",
    "initial_state",
    "noise_block",
    "zero_noise",
]


@dataclass(frozen=True, eq=False)
class Prepared:
    """Everything one run needs, as the kernel takes it (module doc)."""

    params: Parameters
    controller: Controller
    x0: np.ndarray  # (10,) q0..q3, w, n
    xh0: np.ndarray  # (9,)
    ctrl: np.ndarray  # (193,)
    pc: np.ndarray  # (34,)
    obs: int
    sat: int
    delay: bool
    substeps: int
    Ts: float
    omega_limit: float
    t: np.ndarray
    qref: np.ndarray
    noise: np.ndarray  # (N, 9), already scaled
    torque: np.ndarray
    twin: bool = False  # fly the noise-free twin too and take the metrics on it (SimOptions.metrics_on)


def as_controller(controller: Controller | Design) -> tuple[Controller, ObserverSpec]:
    """A Controller and the ObserverSpec whose variances the noise uses (a Design's own, else defaults).

    Parameters
    ----------
    controller : Controller or Design
        The gains to fly.

    Returns
    -------
    controller : Controller
        The numbers the loop runs.
    spec : ObserverSpec
        The Design's Kalman variances, or ObserverSpec() for a bare Controller.

    Raises
    ------
    SimError
        If `controller` is neither a Controller nor a Design.
    """
    if isinstance(controller, Design):
        return controller.controller(), controller.observer_spec
    if isinstance(controller, Controller):
        return controller, ObserverSpec()
    raise SimError(
        "controller", type(controller).__name__, "a core.gainset.Controller or a core.design.Design"
    )


_CACHE_ROWS = 24_000  # 100 s at 238 Hz: 1.7 MB per cached block, at most 8 + 8 + 4 blocks


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _read_only(a: np.ndarray) -> np.ndarray:
    """`a` itself if read-only, else a read-only view of it (the caller's array stays writable)."""
    if not a.flags.writeable:
        return a
    v = a.view()
    v.setflags(write=False)
    return v


# What `prepare` derives from its immutable inputs is kept with them: a slider drag simulates one
# design several times (the step preview, its noise-free twin, the robustness band's plants), and
# packing the controller, the plant and the scenario cost 35 us of a 0.4 ms call with the caches
# cold. Design arrays are read-only (core.design), Parameters are hashable values, and Scenarios are
# immutable, so nothing cached can go stale; what is cached is read-only so that no caller changes
# it for the next run. Keyed weakly: a dropped design takes its entry with it.
_cache_lock = threading.Lock()
_designs: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_scenarios: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


@functools.lru_cache(maxsize=64)
def _plant_vector(params: Parameters) -> np.ndarray:
    return _frozen(pack_plant(params))


def _controller_parts(controller: Controller | Design) -> tuple[Controller, ObserverSpec, np.ndarray]:
    """as_controller and pack_controller, remembered per Design (a bare Controller is packed anew:
    its arrays may be the caller's, writable)."""
    if isinstance(controller, Design):
        with _cache_lock:
            hit = _designs.get(controller)
        if hit is not None:
            return hit
    c, spec = as_controller(controller)
    parts = (c, spec, _frozen(pack_controller(c)))
    if isinstance(controller, Design):
        with _cache_lock:
            _designs[controller] = parts
    return parts


def _sampled(scenario: Scenario, fs: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """sample_scenario, remembered per Scenario and rate, read-only."""
    with _cache_lock:
        hit = _scenarios.get(scenario, {}).get(fs)
    if hit is not None:
        return hit
    arrays = tuple(_frozen(a) for a in sample_scenario(scenario, fs))
    with _cache_lock:
        _scenarios.setdefault(scenario, {})[fs] = arrays
    return arrays  # type: ignore[return-value]  # sample_scenario's 3 arrays; tuple(gen) has no length for mypy


@functools.lru_cache(maxsize=8)
def _standard_normal(seed: int, n: int) -> np.ndarray:
    # Cached: a slider drag re-simulates with the same seed and length many times a second.
    return _frozen(np.random.default_rng(seed).standard_normal((n, 9)))


@functools.lru_cache(maxsize=8)
def _scaled(seed: int, n: int, std: tuple[float, ...]) -> np.ndarray:
    # Cached too: the (n, 9) x (9,) product alone cost 10 us, 3 % of a 5 s run.
    return _frozen(_standard_normal(seed, n) * np.array(std))


@functools.lru_cache(maxsize=4)
def zero_noise(n: int) -> np.ndarray:
    """A read-only (n, 9) block of zeros: the noise of a noise-free run or twin.

    Every noise block the kernels get is read-only, so that each kernel is compiled for one array
    type (numba specialises on writability) and a cached block cannot be changed by a caller.

    Parameters
    ----------
    n : int
        Number of samples.

    Returns
    -------
    ndarray (n, 9), read-only
        Zeros (sensor noise in 1 and rad/s, process noise in fractions of full throttle).
    """
    return _frozen(np.zeros((n, 9)))


def noise_block(options: SimOptions, spec: ObserverSpec, n: int) -> np.ndarray:
    """(n, 9) read-only noise: the seeded standard-normal block times the standard deviations.

    Parameters
    ----------
    options : SimOptions
        noise / process_noise switches, the seed, and variances that override `spec`'s.
    spec : ObserverSpec
        Default variances: sensor (6,) on q1..q3 (1) and wx..wz ((rad/s)^2), process (3,) on u.
    n : int
        Number of samples.

    Returns
    -------
    ndarray (n, 9), read-only
        Per sample the sensor noise (q1..q3, rad/s for w) and the process noise on u (fractions
        of full throttle); zeros when both kinds are off (module doc).
    """
    sv = options.sensor_var if options.sensor_var is not None else spec.sensor
    pv = options.process_var if options.process_var is not None else spec.process
    std = tuple(math.sqrt(v) for v in sv) if options.noise else (0.0,) * 6
    std += tuple(math.sqrt(v) for v in pv) if options.process_noise else (0.0,) * 3
    if not any(v > 0 for v in std):
        return zero_noise(int(n))
    if n > _CACHE_ROWS:  # long runs: draw afresh rather than keep megabytes in the cache
        return _frozen(np.random.default_rng(options.seed).standard_normal((n, 9)) * np.array(std))
    return _scaled(int(options.seed), int(n), std)


def initial_states(scenario: Scenario, options: SimOptions) -> tuple[np.ndarray, np.ndarray]:
    """The plant's and the observer's state at t = 0, for every run (simulate, batches).

    Parameters
    ----------
    scenario : Scenario
        Its q0 (w, x, y, z) and omega0 (rad/s); the motors start at hover (n = 0, rps).
    options : SimOptions
        observer_init "true": the estimate starts at the true reduced state, on the q0 >= 0 side
        of (2.12); "zero": at the equilibrium.

    Returns
    -------
    x0 : ndarray (10,)
        (q0, q1, q2, q3, wx, wy, wz, nx, ny, nz).
    xh0 : ndarray (9,)
        (q1, q2, q3, wx, wy, wz, nx, ny, nz).
    """
    return initial_state(scenario.q0, scenario.omega0, observer_init=options.observer_init)


def initial_state(
    q0: npt.ArrayLike, omega0: npt.ArrayLike, *, observer_init: str = "true"
) -> tuple[np.ndarray, np.ndarray]:
    """The one builder of (x0, xh0) from an attitude and rates: `initial_states` and LoopStepper.reset.

    Parameters
    ----------
    q0 : array_like (4,)
        Unit attitude quaternion (w, x, y, z).
    omega0 : array_like (3,)
        Body rates (rad/s); the motors start at hover (n = 0, rps).
    observer_init : {"true", "zero"}
        "true": the estimate starts at the true reduced state, on the q0 >= 0 side of (2.12);
        "zero": at the equilibrium.

    Returns
    -------
    x0 : ndarray (10,)
        (q0, q1, q2, q3, wx, wy, wz, nx, ny, nz).
    xh0 : ndarray (9,)
        (q1, q2, q3, wx, wy, wz, nx, ny, nz).
    """
    q = np.array(q0, dtype=float)
    w = np.asarray(omega0, dtype=float)
    x0 = np.concatenate([q, w, np.zeros(3)])
    if observer_init == "true":
        s = 1.0 if q[0] >= 0 else -1.0
        xh0 = np.concatenate([s * q[1:], w, np.zeros(3)])
    else:
        xh0 = np.zeros(9)
    return x0, xh0


def prepare(
    params: Parameters,
    controller: Controller | Design,
    scenario: Scenario | None = None,
    options: SimOptions | None = None,
) -> Prepared:
    """Check and assemble everything one run needs (the arrays the kernel reads), without flying it.

    Parameters
    ----------
    params : Parameters
        The plant (SI units).
    controller : Controller or Design
        The gains; a Design also brings its Kalman variances for the noise.
    scenario : Scenario, optional
        Setpoints, kicks, initial attitude and duration (s); Scenario() if None.
    options : SimOptions, optional
        Noise, observer, saturation, delay and substeps; SimOptions() if None.

    Returns
    -------
    Prepared
        The packed plant and controller, the sampled reference, torque and noise, and the initial
        states, for `simulate` and `sim.reference.simulate_reference`.

    Raises
    ------
    SimError
        (field, value, expected) on a bad scenario, options or controller.
    """
    scenario = Scenario() if scenario is None else scenario
    options = SimOptions() if options is None else options
    if not isinstance(scenario, Scenario):
        raise SimError("scenario", type(scenario).__name__, "a sim.Scenario")
    if not isinstance(options, SimOptions):
        raise SimError("options", type(options).__name__, "a sim.SimOptions")
    if not isinstance(params, Parameters):
        raise SimError("params", type(params).__name__, "a core.params.Parameters")
    c, spec, ctrl = _controller_parts(controller)
    pc = _plant_vector(params)
    fs = float(c.fs)
    t, qref, torque = _sampled(scenario, fs)
    x0, xh0 = initial_states(scenario, options)
    return Prepared(
        params=params,
        controller=c,
        x0=x0,
        xh0=xh0,
        ctrl=ctrl,
        pc=pc,
        obs=observer_code(options.observer, c.observer),
        sat=saturation_code(options.saturation),
        delay=bool(options.delay),
        substeps=options.substeps,
        Ts=1.0 / fs,
        omega_limit=float(options.omega_limit),
        t=t,
        qref=qref,
        noise=noise_block(options, spec, t.size),
        torque=torque,
        twin=options.metrics_on == "twin" and (options.noise or options.process_noise),
    )


def _rows(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Fresh output rows X, XH, U, S for a run of n samples."""
    return np.empty((n, 10)), np.empty((n, 9)), np.empty((n, 3)), np.empty(n, dtype=np.uint8)


def _kernel_args(pr: Prepared, pc: np.ndarray) -> tuple[tuple, tuple]:
    # Inputs read-only, whoever made them (prepare's caches, a what-if's own reference): numba
    # compiles a kernel once per array type, and a writable variant would be compiled on first use.
    args = (pr.x0, pr.xh0, _read_only(pr.ctrl), _read_only(pc), pr.obs, pr.sat, pr.delay, pr.substeps)
    return args, (pr.Ts, pr.omega_limit, _read_only(pr.qref))


def _run_kernel(
    pr: Prepared, pc: np.ndarray, *, measure: bool = False
) -> tuple[int, bool, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """kernel.run on fresh output rows for plant constants `pc`: (rows, diverged, X, XH, U, S, M).

    With `measure` the same compiled call also computes the (3, 7) metric array M of the rows
    flown (kernel.run_measured); else M is None.
    """
    from . import kernel  # lazy: numba + its first kernel load, ~1.2 s CPU; sim.native's users skip it

    X, XH, U, S = _rows(pr.t.size)
    args, args2 = _kernel_args(pr, pc)
    args2 += (_read_only(pr.noise), _read_only(pr.torque))
    if measure:
        M = np.empty((3, N_METRICS))
        rows, diverged = kernel.run_measured(*args, *args2, X, XH, U, S, M)
        return int(rows), bool(diverged), X, XH, U, S, M
    rows, diverged = kernel.run(*args, *args2, X, XH, U, S)
    return int(rows), bool(diverged), X, XH, U, S, None


def run_prepared(pr: Prepared) -> SimResult:
    """Fly a Prepared run (and, with `twin`, its noise-free twin for the metrics): `simulate`'s body.

    The twin is flown in the same compiled call as the noisy flight (kernel.run_twin), whose two
    independent loops the processor overlaps; only the twin's metrics are computed.
    """
    if not pr.twin:
        rows, diverged, X, XH, U, S, M = _run_kernel(pr, pr.pc, measure=True)
        return make_result(pr, X[:rows], XH[:rows], U[:rows], S[:rows], diverged, M)
    from . import kernel  # lazy: numba + its first kernel load, ~1.2 s CPU; sim.native's users skip it

    n = pr.t.size
    X, XH, U, S = _rows(n)
    X2, XH2, U2, S2 = _rows(n)
    M = np.empty((3, N_METRICS))
    args, args2 = _kernel_args(pr, pr.pc)
    args2 += (_read_only(pr.noise), zero_noise(n), _read_only(pr.torque))
    rows, diverged, rows2, diverged2 = kernel.run_twin(*args, *args2, X, XH, U, S, X2, XH2, U2, S2, M)
    # make_result reads only the grid, reference and plant of `pr`, which the twin shares
    twin = make_result(pr, X2[:rows2], XH2[:rows2], U2[:rows2], S2[:rows2], bool(diverged2), M)
    return make_result(pr, X[:rows], XH[:rows], U[:rows], S[:rows], bool(diverged), twin.metrics, twin)


def make_result(
    pr: Prepared,
    X: np.ndarray,
    XH: np.ndarray,
    U: np.ndarray,
    S: np.ndarray,
    diverged: bool,
    metrics: np.ndarray | Metrics | None = None,
    twin: SimResult | None = None,
) -> SimResult:
    """The SimResult of rows X, XH, U, S of `pr`; `metrics` if already computed: the kernel's (3, 7)
    array, or the Metrics of another result (a noisy run takes its `twin`'s)."""
    rows = X.shape[0]
    q = X[:, 0:4]
    if metrics is None:
        metrics = metric_array(q, pr.qref[:rows], U, S, pr.Ts)
    return SimResult(
        t=pr.t[:rows],
        q=q,
        omega=X[:, 4:7],
        n=X[:, 7:10],
        xhat=XH,
        u=U,
        q_ref=pr.qref[:rows],
        saturation_bits=S,
        metrics=metrics if isinstance(metrics, Metrics) else from_array(metrics),
        verdict="diverged" if diverged else "stable",
        diverged_at_s=float(rows * pr.Ts) if diverged else None,
        Ts=pr.Ts,
        n_hover=float(pr.pc[11]),
        motor_mix=pr.pc[13:25].reshape(4, 3),
        twin=twin,
    )


def simulate(
    params: Parameters,
    controller: Controller | Design,
    scenario: Scenario | None = None,
    options: SimOptions | None = None,
) -> SimResult:
    """One closed-loop run (sim/kernel.py) of `scenario` under `options`; controller: Controller or Design.

    Parameters
    ----------
    params : Parameters
        The plant (SI units).
    controller : Controller or Design
        The gains flown at the controller's fs (Hz).
    scenario : Scenario, optional
        Setpoints (w, x, y, z), kicks (N m, s), initial state and duration (s); Scenario() if None.
    options : SimOptions, optional
        Noise, observer, saturation, delay and integration substeps; SimOptions() if None.

    Returns
    -------
    SimResult
        Time (s), attitude (w, x, y, z), rates (rad/s), motor speeds (rev/s), estimate, input u
        (fractions of full throttle), reference and saturation per sample, the step metrics and
        the verdict.

    Raises
    ------
    SimError
        (field, value, expected) on a bad scenario, options or controller.
    """
    return run_prepared(prepare(params, controller, scenario, options))


def simulate_attitudes(
    params_list: Sequence[Parameters],
    controller: Controller | Design,
    scenario: Scenario | None = None,
    options: SimOptions | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The attitude trajectories of one controller on several plants: what a robustness band needs.

    Each row equals ``simulate(p, ...).q``; the scenario, noise and controller are prepared once and
    only the plant constants change, so k runs cost k kernel calls (~0.1 ms each for 1.5 s at
    238 Hz) and little Python.

    Parameters
    ----------
    params_list : sequence of Parameters
        The k plants (SI units).
    controller : Controller or Design
        The one set of gains every plant flies.
    scenario : Scenario, optional
        As for `simulate`.
    options : SimOptions, optional
        As for `simulate`.

    Returns
    -------
    q : ndarray (k, N, 4)
        (w, x, y, z) at t_k for each parameter set, NaN from the sample a run diverged at.
    diverged : ndarray (k,) of bool
        Whether each run diverged.

    Raises
    ------
    SimError
        (field, value, expected) on a bad input.
    """
    params_list = list(params_list)
    if not params_list:
        raise SimError("params_list", params_list, "at least one core.params.Parameters")
    pr = prepare(params_list[0], controller, scenario, options)
    Q = np.full((len(params_list), pr.t.size, 4), np.nan)
    diverged = np.zeros(len(params_list), dtype=bool)
    for i, p in enumerate(params_list):
        pc = _plant_vector(p) if isinstance(p, Parameters) else pack_plant(p)  # pack_plant: SimError
        rows, diverged[i], X, *_ = _run_kernel(pr, pc)
        Q[i, :rows] = X[:rows, 0:4]
    return Q, diverged
