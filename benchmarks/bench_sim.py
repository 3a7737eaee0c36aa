"""Speed of the sampled-data simulator against its peers, measured in one run.

    python benchmarks/bench_sim.py            # warm figures and peer ratios (~20 s)
    python benchmarks/bench_sim.py --cold     # plus compile-from-scratch and read-only-install cache

Scenario for every single-run figure: eagle-2018, 5 s at 238 Hz, the simulator's default integration
(sim.SUBSTEPS = 1 step a sample: motors and rates' linear part exact, RK4 on the rest; within 1e-8
in q of the 4-substep RK4 the peers use, docs/simulator.md), predictor Kalman observer in the loop,
measurement noise, the vehicle's saturation, initial tilt q = (0.02, -0.01, 0.005).
Peers, same loop, integrating with classical RK4 at 4 substeps (the simulator's integrator before):
  (a) python-control: one discrete `control.nlsys` whose update runs controller, observer and 4 RK4
      substeps of core.model.full_dynamics over Ts, simulated by `control.input_output_response`;
  (b) `scipy.integrate.solve_ivp` (RK45, default tolerances) restarted at every sample.
Medians; compare ratios, not absolute numbers (2 shared cores).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from eagle_tuner.core import presets  # noqa: E402
from eagle_tuner.core.model import C_D, full_dynamics  # noqa: E402
from eagle_tuner.core.params import INERTIA_RANGE_XY  # noqa: E402
from eagle_tuner.core.quaternion import error  # noqa: E402

Q0 = [0.02, -0.01, 0.005]


MINIMA: dict[str, float] = {}


def median_time(f, repeat: int, name: str = "", clock=time.perf_counter) -> float:
    ts = []
    for _ in range(repeat):
        t0 = clock()
        f()
        ts.append(clock() - t0)
    if name:
        MINIMA[name] = min(ts)
    return statistics.median(ts)


def _loop_parts(d):
    der = d.params.derived
    Ts = d.Ts
    noise = np.random.default_rng(0).standard_normal((1191, 6)) * np.sqrt(d.observer_spec.sensor)
    mix = np.array([[1, -1, 1], [1, 1, -1], [-1, 1, 1], [-1, -1, -1]], dtype=float)

    def control(x, xh, k):
        y = np.concatenate([x[1:4], x[4:7]]) + noise[min(k, 1190)]
        qh = np.concatenate([[np.sqrt(max(0.0, 1 - xh[:3] @ xh[:3]))], xh[:3]])
        e = np.concatenate([error(np.array([1.0, 0, 0, 0]), qh)[1:], xh[3:]])
        u = -d.K @ e
        thr = np.clip(der.u_hover + mix @ u, 0, 1)
        u = mix.T @ (thr - der.u_hover) / 4
        xh_next = d.Ad @ xh + d.Bd @ u + d.L @ (y - C_D @ xh)
        return u, xh_next

    def rk4(x, u):
        h = Ts / 4
        for _ in range(4):
            k1 = full_dynamics(x, u, der)
            k2 = full_dynamics(x + 0.5 * h * k1, u, der)
            k3 = full_dynamics(x + 0.5 * h * k2, u, der)
            k4 = full_dynamics(x + h * k3, u, der)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return np.concatenate([x[:4] / np.linalg.norm(x[:4]), x[4:]])

    x0 = np.concatenate([[np.sqrt(1 - np.sum(np.square(Q0)))], Q0, np.zeros(6)])
    xh0 = np.concatenate([Q0, np.zeros(6)])
    return der, Ts, control, rk4, x0, xh0


def peer_python_control(d):
    import control as ct

    _, Ts, ctrl, rk4, x0, xh0 = _loop_parts(d)

    def update(t, z, u_in, params):
        k = int(round(t / Ts))
        x, xh = z[:10], z[10:]
        u, xh_next = ctrl(x, xh, k)
        return np.concatenate([rk4(x, u), xh_next])

    sys_ = ct.nlsys(update, lambda t, z, u, p: z[:4], inputs=0, outputs=4, states=19, dt=Ts, name="loop")
    T = np.arange(1191) * Ts

    def run():
        return ct.input_output_response(sys_, T, 0, X0=np.concatenate([x0, xh0]))

    return run


def peer_solve_ivp(d):
    from scipy.integrate import solve_ivp

    der, Ts, ctrl, _, x0, xh0 = _loop_parts(d)

    def run():
        x, xh = x0.copy(), xh0.copy()
        for k in range(1190):
            u, xh = ctrl(x, xh, k)
            sol = solve_ivp(lambda t, z, u=u: full_dynamics(z, u, der), (k * Ts, (k + 1) * Ts), x)
            x = sol.y[:, -1]
            x[:4] /= np.linalg.norm(x[:4])
        return x

    return run


def fresh_process(code: str, env=None, cwd=None) -> str:
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=cwd, timeout=300
    )
    if out.returncode != 0:
        raise RuntimeError(out.stderr)
    return out.stdout.strip()


WARM_CODE = """
import time; t0 = time.perf_counter()
import eagle_tuner.sim as sim; t1 = time.perf_counter()
w = sim.warm_up(); t2 = time.perf_counter()
from eagle_tuner.core import presets
p = presets.load('eagle-2018'); d = p.design()
t3 = time.perf_counter(); sim.simulate(p.params, d, sim.Scenario.tilt([0.02, -0.01, 0.005])); t4 = time.perf_counter()
print(f"import {t1-t0:.3f} s, warm_up {t2-t1:.3f} s ({', '.join(f'{k} {v:.3f}' for k, v in w.items())}), "
      f"first simulate after warm_up {1e3*(t4-t3):.2f} ms")
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--cold", action="store_true", help="also time compiling from scratch and a read-only install"
    )
    ap.add_argument("--repeat", type=int, default=3, help="runs of each slow peer (default 3)")
    args = ap.parse_args()

    import eagle_tuner.sim as sim
    from eagle_tuner.sim import kernel
    from eagle_tuner.sim.runner import prepare

    p = presets.load("eagle-2018")
    d = p.design()
    sc = sim.Scenario.tilt(Q0)
    # observer in the loop, noise, the vehicle's saturation, default substeps; metrics on this run itself: the
    # default ("twin") flies the noise-free twin too for its metrics, timed separately below
    opts = sim.SimOptions(metrics_on="flight")
    print(
        f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (others' work skews medians)"
    )
    print("warm-up in this process:", {k: round(v, 3) for k, v in sim.warm_up().items()}, "s")

    pr = prepare(p.params, d, sc, opts)
    n = pr.t.size
    bufs = (np.empty((n, 10)), np.empty((n, 9)), np.empty((n, 3)), np.empty(n, np.uint8))
    kargs = (pr.x0, pr.xh0, pr.ctrl, pr.pc, pr.obs, pr.sat, pr.delay, pr.substeps, pr.Ts, pr.omega_limit)
    kargs += (pr.qref, pr.noise, pr.torque)
    M = np.empty((3, kernel.N_METRICS))
    # In rounds: 20 rounds of 50 calls of each in turn. Bursts of other work on the host (these are
    # shared virtual machines) then hit all four alike, so the shares below are taken under one
    # load, while each block runs back to back as a slider drag does (one call after another:
    # interleaving single calls instead made each call pay for the others' cache misses).
    calls = {
        "ours": lambda: sim.simulate(p.params, d, sc, opts),
        "twin": lambda: sim.simulate(p.params, d, sc, sim.SimOptions()),
        "kern": lambda: kernel.run(*kargs, *bufs),
        "measured": lambda: kernel.run_measured(*kargs, *bufs, M),
    }
    laps: dict[str, list[float]] = {k: [] for k in calls}
    for _ in range(20):
        for k, f in calls.items():
            for _ in range(50):
                t0 = time.perf_counter()
                f()
                laps[k].append(time.perf_counter() - t0)
    ours, twin, kern, measured = (statistics.median(laps[k]) for k in calls)
    MINIMA["ours"] = min(laps["ours"])
    p10 = float(np.percentile(laps["ours"], 10))
    t_pc = median_time(peer_python_control(d), args.repeat)
    t_ivp = median_time(peer_solve_ivp(d), args.repeat)
    print(
        f"\n== one 5 s closed loop, 238 Hz, {pr.substeps} integration step(s) a sample, observer + noise (median) =="
    )
    print(
        f"sim.simulate (arrays + metrics)    {1e3 * ours:9.3f} ms   target <= 0.3 ms (before: 0.4 ms)  "
        f"(fastest {1e3 * MINIMA['ours']:.3f} ms, p10 {1e3 * p10:.3f} ms)"
    )
    print(
        f"  of which kernel.run (the flight) {1e3 * kern:9.3f} ms   ({100 * kern / ours:.0f} % of the call)"
    )
    print(
        f"  of which the metrics            {1e3 * (measured - kern):9.3f} ms   ({100 * (measured - kern) / ours:.0f} %; "
        "kernel.run_measured minus kernel.run)"
    )
    print(
        f"  the rest (prepare, result)       {1e3 * (ours - measured):9.3f} ms   ({100 * (ours - measured) / ours:.0f} %, Python)"
    )
    print(
        f"  default metrics_on='twin'        {1e3 * twin:9.3f} ms   ({twin / ours:.2f}x: the noise-free twin "
        "flown in the same loop for the metrics; target < 2x)"
    )
    # Cost per 5 s of flight must not depend on the run's length: a noise-free
    # full-state run decays towards subnormal floats unless the kernel flushes them (sim/kernel.py).
    # CPU time of this thread, not wall time: a 0.15 s run is preempted by other processes far more
    # often than a 0.4 ms one, which skewed the ratio on a loaded machine (5x at load 8, 1.2x idle).
    nf = sim.SimOptions(noise=False, observer=False)
    per5 = {}
    for dur, rep in ((5.0, 100), (500.0, 5)):
        sc_nf = sim.Scenario(duration=dur, q0=sc.q0)
        per5[dur] = median_time(lambda s=sc_nf: sim.simulate(p.params, d, s, nf), rep, clock=time.thread_time)
        per5[dur] *= 5.0 / dur
    print("\n== noise-free full-state run from the same tilt: CPU cost per 5 s of flight (median) ==")
    print(f"5 s run                            {1e3 * per5[5.0]:9.3f} ms per 5 s")
    print(
        f"500 s run                          {1e3 * per5[500.0]:9.3f} ms per 5 s   ratio {per5[500.0] / per5[5.0]:.2f}x "
        "(before the subnormal flush: 36x)"
    )
    print(
        f"python-control nlsys + io_response {1e3 * t_pc:9.1f} ms   ratio {t_pc / ours:7.0f}x  (target >= 300x)"
    )
    print(
        f"solve_ivp restarted per sample     {1e3 * t_ivp:9.1f} ms   ratio {t_ivp / ours:7.0f}x  (target >= 300x)"
    )

    ps = sim.sample_params(
        p.params,
        {
            "airframe.Ixx": INERTIA_RANGE_XY,
            "airframe.Iyy": INERTIA_RANGE_XY,
            "motor.tau": (0.03, 0.04),
            "propeller.CT": (0.095, 0.105),
            "motor.V_max": (10.5, 12.6),
        },
        1000,
        seed=0,
    )
    sim.simulate_batch(ps, d, sc, opts)
    c0 = time.process_time()
    t_batch = median_time(lambda: sim.simulate_batch(ps, d, sc, opts), 7, "batch")
    cpu_batch = (time.process_time() - c0) / 7  # CPU seconds of all threads: what contention does not change
    t_red = median_time(lambda: sim.simulate_batch(ps, d, sc, opts, mode="redesign"), 3)
    print("\n== 1000 parameter sets x 5 s (Ixx, Iyy, tau, CT, V_max sampled; median) ==")
    print(
        f"simulate_batch fixed gains         {t_batch:9.3f} s    target <= 0.15 s wall on 2 cores; "
        f"{1e3 * t_batch / 1000:.3f} ms/run = {1000 * ours / t_batch:.2f}x the single-run rate "
        f"(fastest {MINIMA['batch']:.3f} s)"
    )
    print(
        f"  CPU time per batch (all threads) {cpu_batch:9.3f} s    -> on 2 idle cores about {cpu_batch / 2:.3f} s wall"
    )
    print(f"simulate_batch redesign (1000 designs + runs) {t_red:6.3f} s")
    print(
        f"serial estimate from the peers: python-control {1000 * t_pc:7.0f} s, solve_ivp {1000 * t_ivp:7.0f} s"
    )

    st = sim.LoopStepper(p.params, d, q0=Q0)
    for _ in range(100):
        st.step()
    n_steps = 2000
    t_step = median_time(lambda: [st.step() for _ in range(n_steps)], 5) / n_steps
    print("\n== LoopStepper.step (one sample, Sample built) ==")
    print(
        f"per sample {1e6 * t_step:7.2f} us; 8 vehicles x 238 Hz use {100 * 8 * 238 * t_step:5.2f} % of one core"
    )

    print("\n== fresh process (kernels cached on disk) ==")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    print(fresh_process(WARM_CODE, env=env))
    if args.cold:
        with tempfile.TemporaryDirectory() as tmp:
            pkg = Path(tmp) / "site"
            shutil.copytree(
                ROOT / "eagle_tuner", pkg / "eagle_tuner", ignore=shutil.ignore_patterns("__pycache__")
            )
            # what a wheel carries (pyproject force-include): the shipped presets inside the package
            shutil.copytree(ROOT / "presets", pkg / "eagle_tuner" / "_data" / "presets")
            # root ignores permissions: a plain file where numba would create sim/__pycache__ makes
            # the in-tree cache fail the same way (numba then falls back, as for a read-only dir)
            (pkg / "eagle_tuner" / "sim" / "__pycache__").write_text("not a directory\n")
            for path in (pkg).rglob("*"):
                path.chmod(path.stat().st_mode & ~0o222)  # like a root-owned site-packages
            cache = Path(tmp) / "numba-cache"
            env2 = dict(
                os.environ, PYTHONPATH=str(pkg), NUMBA_CACHE_DIR=str(cache), PYTHONDONTWRITEBYTECODE="1"
            )
            print(
                "read-only package, empty NUMBA_CACHE_DIR (compiles):",
                fresh_process(WARM_CODE, env=env2, cwd=tmp),
            )
            print(
                "read-only package, second process (loads the cache):",
                fresh_process(WARM_CODE, env=env2, cwd=tmp),
            )
            n_files = sum(1 for _ in cache.rglob("*.nbi"))
            print(f"cache index files written to NUMBA_CACHE_DIR: {n_files}")
            # No NUMBA_CACHE_DIR at all: numba falls back to the user cache ($XDG_CACHE_HOME/numba).
            xdg = Path(tmp) / "xdg-cache"
            env3 = {k: v for k, v in env2.items() if k != "NUMBA_CACHE_DIR"}
            env3["XDG_CACHE_HOME"] = str(xdg)
            print(
                "read-only package, no NUMBA_CACHE_DIR, first process: ",
                fresh_process(WARM_CODE, env=env3, cwd=tmp),
            )
            print(
                "read-only package, no NUMBA_CACHE_DIR, second process:",
                fresh_process(WARM_CODE, env=env3, cwd=tmp),
            )
            print(
                f"cache index files in the user cache {xdg.name}/numba: {sum(1 for _ in xdg.rglob('*.nbi'))}"
            )
            for path in pkg.rglob("*"):
                path.chmod(path.stat().st_mode | 0o200)
    return 0


if __name__ == "__main__":
    sys.exit(main())
