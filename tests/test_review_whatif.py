"""review.whatif and the open-loop prediction: a simulated flight, decimated like the firmware's log,
replayed by the simulator on its own references."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from review_records import FLIGHTS

from eagle_tuner.core import presets
from eagle_tuner.core.quaternion import from_rpy
from eagle_tuner.fit.decimated import RateModel
from eagle_tuner.review import FlightError, from_arrays, load_dat
from eagle_tuner.review import whatif as whatif_module
from eagle_tuner.review.report import prediction
from eagle_tuner.review.whatif import tracking_error_deg, what_if
from eagle_tuner.sim import Scenario, SimOptions, native, simulate
from eagle_tuner.sim import runner as sim_runner

DECIMATION = 7  # one record per 7 control samples, as the firmware's log


@pytest.fixture(scope="module")
def eagle():
    return presets.load("eagle-2018")


@pytest.fixture(scope="module")
def flown(eagle):
    """12 s of reference steps on all axes, at record instants, noise-free."""
    rng = np.random.default_rng(1)
    sps, ang = [], np.zeros(3)
    for k in range(48):
        ang = np.where(rng.random(3) < 0.5, rng.uniform(-1, 1, 3) * [10, 10, 15], ang)
        sps.append((k * 3 * DECIMATION / 238, from_rpy(*np.radians(ang))))
    opts = SimOptions(noise=False)
    r = simulate(eagle.params, eagle.design(), Scenario.sequence(sps, duration=12.0), opts)
    assert r.verdict == "stable"
    return r, opts


def _log(r, every=DECIMATION, t0=50.0):
    k = np.arange(0, r.t.size, every)
    return from_arrays(
        t0 + r.t[k],
        r.q[k],
        r.omega[k],
        r.u[k],
        r.xhat[k, 6:9],
        r.q_ref[k],
        np.ones(k.size, bool),
        seq=k,
        vehicle="sim",
    )


def test_tracking_error_is_the_rotation_vector_of_the_error_quaternion():
    ref = np.array([[1.0, 0, 0, 0]] * 3)
    q = np.array(
        [
            from_rpy(math.radians(10), 0, 0),
            from_rpy(0, math.radians(-20), 0),
            from_rpy(0, 0, math.radians(170)),
        ]
    )
    e = tracking_error_deg(ref, q)
    np.testing.assert_allclose(e, [[10, 0, 0], [0, -20, 0], [0, 0, 170]], atol=1e-9)
    # the double cover: -q is the same attitude, the same error (no 360 deg jump)
    np.testing.assert_allclose(tracking_error_deg(ref, -q), e, atol=1e-9)


def test_the_flights_own_design_replayed_on_its_references_is_the_flight(eagle, flown):
    r, opts = flown
    log = _log(r)
    wi = what_if(log, eagle.params, eagle.design(), options=opts)
    assert wi.verdict == "stable" and wi.t[0] == pytest.approx(50.0)
    n = min(wi.q.shape[0], r.q.shape[0])
    # same start, same references (held between records, which the steps fall on), same plant: same flight
    np.testing.assert_allclose(wi.q[:n], r.q[:n], atol=1e-9)
    # the recorded metrics (on 34 Hz records) and the simulated (on 238 Hz) describe the same flight
    np.testing.assert_allclose(wi.recorded.rms_err_deg, wi.simulated.rms_err_deg, rtol=0.15)
    assert np.all(wi.simulated.peak_err_deg >= wi.recorded.peak_err_deg - 1e-9)
    assert np.all(wi.recorded.rms_u > 0) and np.all(wi.simulated.saturated_share <= 1)
    d = wi.as_dict()
    assert set(d["recorded"]) >= {"roll", "pitch", "yaw"} and d["verdict"] == "stable"


def test_another_design_and_a_disturbance_change_the_answer(eagle, flown):
    r, opts = flown
    log = _log(r)
    base = what_if(log, eagle.params, eagle.design(), options=opts)
    soft = presets.load("first-flight")
    other = what_if(log, eagle.params, soft.design(), options=opts)
    assert not np.allclose(other.simulated.rms_err_deg, base.simulated.rms_err_deg, rtol=0.05)
    pushed = what_if(log, eagle.params, eagle.design(), options=opts, disturbance_Nm=[0.2, 0.0, 0.0])
    grew = pushed.simulated.rms_err_deg - base.simulated.rms_err_deg
    assert grew[0] > 0.2 and abs(grew[2]) < grew[0]  # a roll torque: a roll error the LQR leaves
    np.testing.assert_allclose(pushed.disturbance_Nm, [0.2, 0, 0])


def _what_ifs_by_c_and_numba(monkeypatch, flight, eagle, **kw):
    """(by sim.native's C loop, by numba's kernel) of the same what-if."""
    assert native.status().startswith("c: "), native.status()
    by_c = what_if(flight, eagle.params, eagle.design(), **kw)
    with monkeypatch.context() as m:
        m.setattr(whatif_module, "run_prepared", sim_runner.run_prepared)
        by_numba = what_if(flight, eagle.params, eagle.design(), **kw)
    return by_c, by_numba


def _assert_same_what_if(a, b):
    for name in ("t", "q", "omega", "u", "q_ref", "saturated"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-12, err_msg=name)
    assert a.verdict == b.verdict and a.diverged_at_s == b.diverged_at_s
    for name in ("rms_err_deg", "peak_err_deg", "rms_u", "saturated_share"):
        np.testing.assert_allclose(
            getattr(a.simulated, name), getattr(b.simulated, name), rtol=1e-12, atol=1e-12
        )
        np.testing.assert_array_equal(getattr(a.recorded, name), getattr(b.recorded, name))
    for ax in ("roll", "pitch", "yaw"):
        ma, mb = getattr(a.sim.metrics, ax), getattr(b.sim.metrics, ax)
        for k, v in dataclasses.asdict(ma).items():
            w = getattr(mb, k)
            assert (v is None and w is None) or w == pytest.approx(v, abs=1e-9), (ax, k, v, w)


def test_the_what_if_flown_in_c_is_the_one_numba_flies(monkeypatch, eagle, flown):
    r, _ = flown
    log = _log(r)
    _assert_same_what_if(*_what_ifs_by_c_and_numba(monkeypatch, log, eagle))  # noise on: with its twin
    _assert_same_what_if(
        *_what_ifs_by_c_and_numba(monkeypatch, log, eagle, disturbance_Nm=[0.02, -0.01, 0.0])
    )


@pytest.mark.skipif(not (FLIGHTS / "eagle-altitude.dat").is_file(), reason="../shared/flights not present")
def test_the_what_if_of_a_real_flight_flown_in_c_is_the_one_numba_flies(monkeypatch, eagle):
    log = load_dat(str(FLIGHTS / "eagle-altitude.dat"))
    for i in range(len(log.flights)):
        _assert_same_what_if(*_what_ifs_by_c_and_numba(monkeypatch, log.flight(i), eagle))


def test_bad_input_is_refused_with_the_field(eagle, flown):
    r, opts = flown
    with pytest.raises(FlightError, match="disturbance_Nm"):
        what_if(_log(r), eagle.params, eagle.design(), disturbance_Nm=[1, 2])
    with pytest.raises(FlightError, match="flight"):
        what_if(_log(r).slice(0, 1), eagle.params, eagle.design())


def test_open_loop_prediction_at_full_rate_and_on_decimated_records(eagle, flown):
    r, _ = flown
    model = RateModel.from_params(eagle.params)
    full = _log(r, every=1)
    p = prediction(full, [model], 0.25)
    assert p["horizon_records"] == 60 and p["horizon_s"] == pytest.approx(60 / 238)
    for a in ("roll", "pitch", "yaw"):  # the plant's own model, from its own inputs: near exact
        assert p["models"]["preset"][a] < 0.1 * p["hold"][a]
    dec = prediction(_log(r), [model], 0.25)
    # decimated, the same model from the same inputs seen every 7th sample does far worse: the inputs
    # between records are unknown (what the review shows for the firmware's logs)
    assert dec["models"]["preset"]["roll"] > 10 * p["models"]["preset"]["roll"]
