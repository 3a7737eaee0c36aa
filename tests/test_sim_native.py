"""sim.native: the simulator's loop built from C flies what numba's kernel flies, builds and loads
from the user cache, falls back to numba without a compiler, and is clean under the sanitizers."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from eagle_tuner.core.design import ControlSpec, design
from eagle_tuner.core.params import Parameters
from eagle_tuner.core.quaternion import from_rpy
from eagle_tuner.sim import Kick, Scenario, Setpoint, SimError, SimOptions, native
from eagle_tuner.sim.columns import METRIC_FIELDS
from eagle_tuner.sim.runner import prepare, run_prepared

pytestmark = pytest.mark.skipif(shutil.which(os.environ.get("CC") or "cc") is None, reason="no C compiler")

P = Parameters()
D = design(P, ControlSpec())
ROWS = ("t", "q", "omega", "n", "xhat", "u", "q_ref", "saturation_bits")
STEPS = Scenario(
    duration=3.0,
    setpoints=(
        Setpoint(0.2, tuple(from_rpy(np.radians(25.0), 0.0, 0.0))),
        Setpoint(1.2, tuple(from_rpy(np.radians(-10.0), np.radians(15.0), np.radians(40.0)))),
    ),
    kicks=(Kick(2.0, 0.1, (0.05, -0.08, 0.03)),),
)


def _gains(kind: str):
    """The design's controller in either observer form, or with small cross-axis gains: the kernels'
    general sums instead of the per-axis ones."""
    c = D.controller()
    if kind != "coupled":
        return dataclasses.replace(c, observer=kind)
    K, L, Ad = c.K.copy(), c.L.copy(), c.Ad.copy()
    K[0, 1] += 0.01
    K[2, 3] -= 0.002
    L[1, 0] += 1e-3
    Ad[0, 4] += 1e-6
    return dataclasses.replace(c, K=K, L=L, Ad=Ad)


def assert_same(a, b, atol=1e-12, rtol=0.0):
    """Every row of two SimResults within atol (+ rtol), the same rows and verdict, metrics within 1e-9
    (relative where they are large)."""
    assert a.verdict == b.verdict and a.diverged_at_s == b.diverged_at_s
    for name in ROWS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        np.testing.assert_allclose(x.astype(float), y.astype(float), rtol=rtol, atol=atol, err_msg=name)
    for ax in ("roll", "pitch", "yaw"):
        ma, mb = dataclasses.asdict(getattr(a.metrics, ax)), dataclasses.asdict(getattr(b.metrics, ax))
        assert list(ma) == list(METRIC_FIELDS)
        for k in ma:
            if ma[k] is None or mb[k] is None:
                assert ma[k] is mb[k], (ax, k)
            else:
                assert mb[k] == pytest.approx(ma[k], rel=1e-12, abs=1e-9), (ax, k)
    assert (a.twin is None) == (b.twin is None)
    if a.twin is not None:
        assert_same(a.twin, b.twin, atol, rtol)


@pytest.fixture(scope="module")
def lib():
    lib = native.library()
    assert lib is not None, native.status()
    return lib


@pytest.mark.parametrize(
    "options",
    [
        SimOptions(),  # noise on: the flight and its noise-free twin (metrics on the twin)
        SimOptions(noise=False),
        SimOptions(metrics_on="flight"),
        SimOptions(observer=False, saturation="none", noise=False),  # full-state feedback
        SimOptions(saturation="u_max", delay=True, observer_init="zero"),
        SimOptions(saturation="physical", substeps=4, process_noise=True),
        SimOptions(saturation="both", seed=7),
    ],
    ids=["twin", "quiet", "flight-metrics", "full-state", "u_max-delay", "physical-substeps", "both"],
)
@pytest.mark.parametrize("gains", ["predictor", "current", "coupled"])
def test_the_c_loop_flies_what_numba_flies(lib, options, gains):
    pr = prepare(P, _gains(gains), STEPS, options)
    assert_same(run_prepared(pr), native.fly(pr, lib))


@pytest.mark.parametrize("saturation", ["u_max", "physical", "both"])
def test_the_limits_are_applied_alike(lib, saturation):
    # a tight u_max, and an airframe so heavy that hovering takes 99.5 % throttle: both limits bind
    heavy = dataclasses.replace(P, airframe=dataclasses.replace(P.airframe, mass=5.8))
    tight = dataclasses.replace(D.controller(), u_max=np.array([0.01, 0.01, 0.005]))
    pr = prepare(heavy, tight, STEPS, SimOptions(saturation=saturation))
    a = run_prepared(pr)
    assert_same(a, native.fly(pr, lib))
    bits = np.bincount(a.saturation_bits, minlength=8)
    assert bits[1:].sum() > 10, bits  # the limits were exercised
    if saturation != "u_max":
        assert bits[7] > 10, bits  # a motor out of [0, 1]: every axis recovered


@pytest.mark.parametrize(
    "gain, options",
    [
        (-1.0, SimOptions(saturation="none")),  # positive feedback: |w| passes omega_limit
        (1e6, SimOptions(noise=False, saturation="none", omega_limit=1e300)),  # to inf and NaN
    ],
    ids=["rate-limit", "not-finite"],
)
def test_a_diverging_run_stops_at_the_same_sample(lib, gain, options):
    c = D.controller()
    pr = prepare(P, dataclasses.replace(c, K=c.K * gain), Scenario.tilt([0.01, 0, 0]), options)
    a, b = run_prepared(pr), native.fly(pr, lib)
    assert a.verdict == "diverged" and a.t.size < pr.t.size
    assert_same(a, b, atol=1e-12, rtol=1e-12)


def test_a_plant_that_rounds_to_zero_is_flushed_alike(lib):
    # 400 s noise-free from a small tilt: the states decay below TINY and are flushed to exact zeros
    sc = Scenario(duration=400.0, q0=tuple(from_rpy(0.01, 0.0, 0.0)))
    pr = prepare(P, D, sc, SimOptions(noise=False))
    a, b = run_prepared(pr), native.fly(pr, lib)
    assert_same(a, b)
    assert np.any(a.xhat[-1] == 0.0) and np.abs(a.xhat[-1]).max() < 1e-80  # flushed: not subnormal
    np.testing.assert_array_equal(a.xhat == 0.0, b.xhat == 0.0)  # the same entries, at the same sample


def test_run_prepared_flies_c_where_it_is_built():
    assert native.status().startswith("c: ")
    pr = prepare(P, D, STEPS, SimOptions())
    assert_same(run_prepared(pr), native.run_prepared(pr))


def test_inputs_of_the_wrong_shape_are_refused_before_the_c_code_reads_them(lib):
    pr = prepare(P, D, STEPS, SimOptions())
    short = dataclasses.replace(pr, qref=pr.qref[:-1])
    with pytest.raises(
        SimError, match=r"Prepared.qref = 'an array of shape \(714, 4\)': expected shape \(715, 4\)"
    ):
        native.fly(short, lib)


def test_the_library_is_built_once_into_the_cache(tmp_path):
    first = native.build(cache=tmp_path)
    assert first.parent == tmp_path and first.suffix == ".so"
    stamp = first.stat().st_mtime_ns
    assert native.build(cache=tmp_path) == first and first.stat().st_mtime_ns == stamp
    assert native.build(cache=tmp_path, flags=("-DEAGLE_UNUSED=1",)) != first  # another key, another file
    assert not [p for p in tmp_path.iterdir() if p.is_dir()]  # no build directory left behind


def test_no_compiler_or_a_failed_build_says_why(tmp_path):
    with pytest.raises(native.NativeError, match="no-such-cc"):
        native.build(cc="no-such-cc", cache=tmp_path)
    with pytest.raises(native.NativeError, match="failed"):
        native.build(flags=("-DEAGLE_TINY=",), cache=tmp_path)  # the source does not compile
    bad = tmp_path / "not-a-library.so"
    bad.write_bytes(b"\x7fELF but not really")
    with pytest.raises(native.NativeError, match="not-a-library"):
        native.load(bad)


def _fresh(code: str, **env: str) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", code], env={**os.environ, **env}, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


_FALLBACK = (
    "import json, numpy as np; from eagle_tuner.sim import native, Scenario, SimOptions; "
    "from eagle_tuner.sim.runner import prepare, run_prepared; from eagle_tuner.core.params import Parameters; "
    "from eagle_tuner.core.design import ControlSpec, design; p = Parameters(); "
    "pr = prepare(p, design(p, ControlSpec()), Scenario(duration=0.5), SimOptions()); "
    "a, b = native.run_prepared(pr), run_prepared(pr); "
    "print(json.dumps({'status': native.status(), 'same': bool(np.array_equal(a.q, b.q))}))"
)


def test_without_a_compiler_numba_flies_and_status_says_why(tmp_path):
    out = _fresh(_FALLBACK, CC="no-such-cc", EAGLE_TUNER_CACHE=str(tmp_path))
    assert out["status"].startswith("numba: ") and "no-such-cc" in out["status"], out
    assert out["same"]  # numba flew both: bit for bit the same
    out = _fresh(_FALLBACK, EAGLE_TUNER_NATIVE="0")
    assert out == {"status": "numba: EAGLE_TUNER_NATIVE=0", "same": True}


def test_a_review_of_a_flight_loads_neither_numba_nor_its_kernels():
    code = (
        "import sys, json, numpy as np; from eagle_tuner.core.presets import load; "
        "from eagle_tuner.review.report import review_log; from eagle_tuner.review import from_arrays; "
        "from eagle_tuner.sim import native; n = 400; t = 10 + np.arange(n) / 34.0; "
        "q = np.tile([1.0, 0, 0, 0], (n, 1)); z = np.zeros((n, 3)); "
        "log = from_arrays(t, q, z, z + 0.01, z, q, np.ones(n, bool), seq=np.arange(n) * 7, vehicle='v'); "
        "r = review_log(log, load('eagle-2018'), disturbance=True); "
        "print(json.dumps({'numba': 'numba' in sys.modules, 'kernel': 'eagle_tuner.sim.kernel' in sys.modules, "
        "'status': native.status()[:2], 'what_ifs': [f['what_if'] is not None for f in r['flights']], "
        "'with_disturbance': [f['with_disturbance'] is not None for f in r['flights']]}))"
    )
    assert _fresh(code) == {
        "numba": False,
        "kernel": False,
        "status": "c:",
        "what_ifs": [True],  # it did fly: the what-if, and the closed-loop gain and what-if of the
        "with_disturbance": [True],  # disturbance estimate (review.trim)
    }


SAN = ("-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all")
_SAN_RUN = """
import dataclasses, sys
from eagle_tuner.core.design import ControlSpec, design
from eagle_tuner.core.params import Parameters
from eagle_tuner.sim import Kick, Scenario, SimOptions, native
from eagle_tuner.sim.runner import prepare

lib = native.load(sys.argv[1])
p = Parameters()
c = design(p, ControlSpec()).controller()
K = c.K.copy()
K[0, 1] += 0.01
sc = Scenario(duration=1.0, kicks=(Kick(0.2, 0.1, (0.1, 0, 0)),))
for gains in (c, dataclasses.replace(c, observer="current"), dataclasses.replace(c, K=K)):
    for o in (SimOptions(), SimOptions(noise=False), SimOptions(saturation="both", delay=True, substeps=3)):
        native.fly(prepare(p, gains, sc, o), lib)
bad = dataclasses.replace(c, K=-c.K)
assert native.fly(prepare(p, bad, sc, SimOptions(saturation="none")), lib).verdict == "diverged"
print("clean")
"""


def _asan_env() -> dict:
    runtime = subprocess.run(
        ["cc", "-print-file-name=libasan.so"], capture_output=True, text=True
    ).stdout.strip()
    if not runtime or not Path(runtime).is_file():
        pytest.skip("no libasan for this compiler")
    return {**os.environ, "LD_PRELOAD": runtime, "ASAN_OPTIONS": "detect_leaks=0"}


def test_the_c_loop_is_clean_under_address_and_undefined_behaviour_sanitizers(tmp_path):
    lib = native.build(flags=SAN, cache=tmp_path)
    env = _asan_env()
    out = subprocess.run(
        [sys.executable, "-c", _SAN_RUN, str(lib)], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0 and "clean" in out.stdout, out.stderr[-3000:]
    # ... and the sanitizer is awake: rows past the end of the buffers are reported
    overrun = (
        "import sys, ctypes, numpy as np; from eagle_tuner.sim import native, Scenario, SimOptions; "
        "from eagle_tuner.sim.runner import prepare; from eagle_tuner.core.params import Parameters; "
        "from eagle_tuner.core.design import ControlSpec, design; import dataclasses; "
        "lib = native.load(sys.argv[1]); p = Parameters(); "
        "pr = prepare(p, design(p, ControlSpec()), Scenario(duration=0.5), SimOptions(noise=False)); "
        "n = pr.t.size; X = np.empty((n, 10)); XH = np.empty((n, 9)); U = np.empty((n, 3)); "
        "S = np.empty(n, np.uint8); M = np.empty((3, 7)); sc = np.empty(10 * n); rows = (ctypes.c_long * 2)(); "
        "f = lambda a: a.ctypes.data; "
        "lib.eagle_sim_fly(f(pr.x0), f(pr.xh0), f(pr.ctrl), f(pr.pc), pr.obs, pr.sat, 0, pr.substeps, pr.Ts, "
        "pr.omega_limit, n + 100, f(pr.qref), f(pr.noise), None, f(pr.torque), f(X), f(XH), f(U), f(S), "
        "None, None, None, None, f(M), f(sc), rows)"
    )
    out = subprocess.run(
        [sys.executable, "-c", overrun, str(lib)], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode != 0 and "AddressSanitizer" in out.stderr, out.stderr[-3000:]
