"""Real flights told truthfully: parameters only where the data identify them (fit.identify), a rate
predictor judged held out (fit.predictor), a disturbance estimated with the plant it is added to,
trim and bias (review.trim), the airborne part and the frame changes of a log (review.flight)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from review_records import FLIGHTS

from eagle_tuner.core import presets
from eagle_tuner.core import quaternion as quat
from eagle_tuner.core.quaternion import from_rpy
from eagle_tuner.fit import Estimate
from eagle_tuner.fit.identify import inertia_limit, judge
from eagle_tuner.fit.predictor import RateRecord, cross_validate, validate
from eagle_tuner.review import find_flights
from eagle_tuner.review import from_arrays as log_from_arrays
from eagle_tuner.review.fitting import fit_file, fit_log, rate_record
from eagle_tuner.review.flight import frame_jumps, load_dat, without_frame_jumps
from eagle_tuner.review.report import review_log
from eagle_tuner.review.trim import bias, closed_loop_gain, disturbance_torque, trim
from eagle_tuner.sim import Scenario, SimOptions, simulate
from eagle_tuner.sim.runner import prepare, run_prepared

LOGS = ("eagle1", "eagle3", "eagle-altitude")
shared = pytest.mark.skipif(not FLIGHTS.is_dir(), reason="../shared/flights not present")


@pytest.fixture(scope="module")
def eagle():
    return presets.load("eagle-2018")


def _decimated(r, every: int, t0: float = 20.0):
    k = np.arange(0, r.t.size, every)
    return log_from_arrays(
        t0 + r.t[k], r.q[k], r.omega[k], r.u[k], r.xhat[k, 6:9], r.q_ref[k], np.ones(k.size, bool), seq=k
    )


def _sines(duration: float, dt: float = 0.02) -> Scenario:
    """Smooth references: 1.0 / 1.3 / 0.6 Hz sines of 10 / 10 / 15 deg on roll / pitch / yaw."""
    sps = []
    for k in range(int(duration / dt)):
        t = k * dt
        a = np.array(
            [
                10 * math.sin(2 * math.pi * t),
                10 * math.sin(2 * math.pi * 1.3 * t + 1),
                15 * math.sin(1.2 * math.pi * t + 2),
            ]
        )
        sps.append((t, from_rpy(*np.radians(a))))
    return Scenario.sequence(sps, duration=duration)


def _steps(duration: float, every: float = 0.25, seed: int = 0) -> Scenario:
    rng = np.random.default_rng(seed)
    ang, sps = np.zeros(3), []
    for k in range(int(duration / every)):
        ang = np.where(rng.random(3) < 0.5, rng.uniform(-1, 1, 3) * [10.0, 10.0, 15.0], ang)
        sps.append((k * every, from_rpy(*np.radians(ang))))
    return Scenario.sequence(sps, duration=duration)


# -- 1. honest parameters ---------------------------------------------------------------------------


def test_a_decimated_flight_identifies_the_inertias_where_the_records_resolve_n_hat(eagle):
    """Smooth references, every 3rd control sample (79 Hz): n_hat is smooth between records, Gamma_n
    and the roll/pitch inertias come out bounded, physical and near the truth; tau and the yaw pair,
    told apart only by the motor's lag, are refused with the reason."""
    r = simulate(eagle.params, eagle.design(), _sines(30.0), SimOptions(noise=True, seed=0))
    res = fit_log(_decimated(r, 3), eagle.params, horizons_s=())
    truth = eagle.params.derived
    for j in range(2):
        g, inertia = res.Gamma_n[j], res.inertia[j]
        assert g.identified and inertia.identified, (g, inertia)
        assert g.value == pytest.approx(truth.Gamma_n[j], rel=0.02)
        assert inertia.value == pytest.approx(truth.inertia[j], rel=0.02)
        assert 0.02 < inertia.lo <= inertia.hi < 0.05
    assert not res.tau.identified and "decorrelates between records" in res.tau.why
    assert not res.Gamma_u[2].identified and "motor's lag" in res.Gamma_u[2].why
    assert not res.inertia[2].identified
    d = res.as_dict()
    assert d["inertia"]["Ixx"]["identified"] and d["inertia"]["Izz"]["value"] is None
    assert "motor's lag" in d["inertia"]["Izz"]["why"] or "Gamma_n,z" in d["inertia"]["Izz"]["why"]


def test_the_firmwares_decimation_under_steps_identifies_no_inertia_and_says_why(eagle):
    """Every 7th sample under reference steps (the shared logs' rate and flying): n_hat decorrelates
    between records, so Gamma_n and the inertias are refused, each with its reason."""
    r = simulate(eagle.params, eagle.design(), _steps(30.0), SimOptions(noise=True, seed=0))
    res = fit_log(_decimated(r, 7), eagle.params, horizons_s=())
    for j in range(3):
        assert not res.inertia[j].identified and res.inertia[j].why
        assert not math.isfinite(res.inertia[j].lo)
    assert "n_hat_x decorrelates between records" in res.Gamma_n[0].why
    assert "follows from Gamma_n,x" in res.inertia[0].why


def test_judge_refuses_what_is_not_physically_possible_or_where_the_halves_disagree(eagle):
    r = simulate(eagle.params, eagle.design(), _sines(30.0), SimOptions(noise=True, seed=1))
    base = fit_log(_decimated(r, 3), eagle.params, horizons_s=())
    assert base.inertia[0].identified
    limit = inertia_limit(eagle.params)
    assert limit == pytest.approx(1.85 * (0.27 + 0.1524) ** 2)
    # an inertia beyond the preset's triangle inequality (Ixx <= Iyy + Izz) is refused
    big = dataclasses.replace(base, inertia=(Estimate(0.25, 0.2, 0.3, 0.01, "kg m^2"),) + base.inertia[1:])
    out = judge(dataclasses.replace(big, notes=()), ())
    assert not out.inertia[0].identified and "range check" in out.inertia[0].why
    # Gamma_u,z below zero (the model's sign is +): refused
    neg = dataclasses.replace(
        base,
        tau_identified=True,
        checks={**base.checks, "regressor_corr": [0.0, 0.0, 0.5]},
        Gamma_u=base.Gamma_u[:2] + (Estimate(-4.1, -6.0, -2.0, 1.0, "rad/s^2"),),
    )
    out = judge(neg, ())
    assert not out.Gamma_u[2].identified and "positive" in out.Gamma_u[2].why
    # halves whose intervals exclude each other: no interval for the whole log either
    a = dataclasses.replace(base, Gamma_n=(Estimate(3.0, 2.9, 3.1, 0.05),) + base.Gamma_n[1:])
    b = dataclasses.replace(base, Gamma_n=(Estimate(3.6, 3.5, 3.7, 0.05),) + base.Gamma_n[1:])
    fresh = dataclasses.replace(base, Gamma_n=(Estimate(3.3, 3.2, 3.4, 0.05),) + base.Gamma_n[1:])
    out = judge(fresh, (a, b))
    assert not out.Gamma_n[0].identified and "halves disagree" in out.Gamma_n[0].why
    assert not out.inertia[0].identified  # it follows from Gamma_n,x
    out = judge(fresh, (a, a))
    assert out.Gamma_n[0].identified


@shared
@pytest.mark.parametrize("name", LOGS)
def test_the_shared_logs_give_no_inertia_with_a_bounded_interval_outside_the_airframes(eagle, name):
    res = fit_file(FLIGHTS / f"{name}.dat", eagle.params, fs=eagle.control.fs)
    for e in res.inertia:
        if math.isfinite(e.lo) or math.isfinite(e.hi) or e.identified:
            assert 0.02 <= e.lo <= e.hi <= 0.05, e
        else:
            assert e.why  # refused with a reason
    for e in res.Gamma_n + res.Gamma_u:
        assert e.identified or e.why or "fixed" in e.unit
    assert not res.tau.identified and res.tau.why


# -- 2. the rate predictor ----------------------------------------------------------------------------


def _record(n: int, rng, *, predictable: bool) -> RateRecord:
    """n records 30 ms apart: the rates driven by n_hat (predictable), or a random walk that nothing
    recorded explains (persistence is the best one can do)."""
    t = np.arange(n) * 0.03
    nh = np.zeros((n, 3))
    w = np.zeros((n, 3))
    for k in range(1, n):
        nh[k] = 0.9 * nh[k - 1] + rng.standard_normal(3)
        w[k] = (0.8 * w[k - 1] + 0.05 * nh[k - 1] if predictable else w[k - 1]) + 0.02 * rng.standard_normal(
            3
        )
    zeros = np.zeros((n, 3))
    return RateRecord(t, w, nh, zeros, zeros, np.zeros((n, 2)), name="synthetic")


def test_the_predictor_beats_persistence_held_out_where_the_records_explain_the_rates():
    v = validate(_record(6000, np.random.default_rng(0), predictable=True))
    assert v.refused is None and len(v.horizons) == 3
    for z in v.horizons:
        assert np.all(z.ratio("fitted") < 0.9) and all(c != "persistence" for c in z.chosen)
        assert z.train_rows > 3 * z.test_rows - 50  # 75 / 25, no training target in the test part


def test_the_predictor_falls_back_to_persistence_where_nothing_recorded_explains_the_rates():
    v = validate(_record(6000, np.random.default_rng(1), predictable=False))
    for z in v.horizons:
        assert z.chosen == ("persistence",) * 3 and z.deployed == ("persistence",) * 3
        np.testing.assert_allclose(z.ratio("fitted"), 1.0)
        assert np.all(z.ratio("mean") > 1.5)  # a random walk does not return to its mean
    assert any("did not earn its place" in n for n in v.notes)
    short = validate(_record(300, np.random.default_rng(2), predictable=True))
    assert short.refused is not None and "needed to train, validate and test" in short.refused


@shared
def test_the_predictor_on_the_shared_logs_held_out_and_across_logs(eagle):
    recs = {n: rate_record(load_dat(FLIGHTS / f"{n}.dat")) for n in LOGS}
    for name, rec in recs.items():
        v = validate(rec)
        z = v.at(0.25)
        assert z is not None and z.horizon_s == pytest.approx(0.25, abs=0.02)
        r = z.ratio("fitted")
        assert r[0] <= 0.8 and r[1] <= 0.8 and r[2] <= 0.95, (name, r)
        for zz in v.horizons:
            assert np.all(zz.ratio("fitted") <= 1.05), (name, zz.horizon_s, zz.ratio("fitted"))
        x = cross_validate([recs[n] for n in LOGS if n != name], rec)
        for zz in x.horizons:
            rr = zz.ratio("fitted")
            assert rr[0] < 1.0 and rr[1] < 1.0 and rr[2] <= 1.05, (name, zz.horizon_s, rr)


# -- 3. the disturbance belongs to its plant ---------------------------------------------------------


def test_a_constant_torque_is_recovered_from_the_tracking_bias_it_leaves(eagle):
    """A simulated decimated flight with a known constant torque: the bias it leaves, through the
    preset's closed-loop gain, gives the torque back."""
    true = np.array([0.12, -0.09, 0.002])
    design = eagle.design()
    pr = prepare(eagle.params, design, _steps(40.0, every=2.0, seed=3), SimOptions(noise=True, seed=3))
    r = run_prepared(dataclasses.replace(pr, torque=pr.torque + true))
    log = _decimated(r, 7)
    fl = log.flight(0)
    b = bias(fl)
    G = closed_loop_gain(eagle.params, design)
    assert G[0, 0] > 0 and G[2, 2] > 0 and abs(G[0, 1]) < 0.1 * G[0, 0]
    from eagle_tuner.review.report import flight_what_if

    base = flight_what_if(fl, eagle.params, design)
    d = disturbance_torque(b.mean, base.sim_bias.mean, G)
    np.testing.assert_allclose(d[:2], true[:2], rtol=0.1)
    assert abs(d[2] - true[2]) < 0.003


@shared
@pytest.mark.parametrize("name", LOGS)
def test_with_the_disturbance_the_what_if_reproduces_the_recorded_tracking(eagle, name):
    d = review_log(load_dat(FLIGHTS / f"{name}.dat"), eagle, fit=False, disturbance=True)
    assert d["disturbance"] is not None and len(d["disturbance"]["torque_Nm"]) == 3
    for f in d["flights"]:
        for a in ("roll", "pitch", "yaw"):
            rec = f["airborne"]["recorded"][a]["rms_err_deg"]
            without = f["airborne"]["simulated"][a]["rms_err_deg"]
            with_d = f["with_disturbance"]["simulated"][a]["rms_err_deg"]
            assert 0.5 <= rec / with_d <= 2.0, (name, f["flight"]["index"], a, rec, with_d)
            assert abs(math.log(rec / with_d)) <= abs(math.log(rec / without)) + 0.05, (
                a,
                rec,
                without,
                with_d,
            )


# -- 4. trim and bias; the airborne part; frame changes ---------------------------------------------


def test_bias_and_trim_of_a_flight_with_a_known_imbalance(eagle):
    design = eagle.design()
    pr = prepare(eagle.params, design, Scenario(duration=20.0), SimOptions(noise=True, seed=5))
    r = run_prepared(dataclasses.replace(pr, torque=pr.torque + np.array([0.1, 0.0, 0.0])))
    fl = _decimated(r, 7).flight(0)
    b = bias(fl)
    G = closed_loop_gain(eagle.params, design)
    assert b.mean[0] == pytest.approx(G[0, 0] * 0.1, rel=0.1)  # the bias the torque leaves
    assert b.lo[0] <= b.mean[0] <= b.hi[0] and abs(b.mean[1]) < 0.2
    assert b.rms_rest[0] < b.rms[0]  # the RMS without the bias is what noise leaves
    tr = trim(fl, eagle.params)
    assert tr.refused is None and tr.duration_s > 15
    # the observer holds roll against +x torque with n_x < 0: left motors slower (MOTOR_MIX column x)
    assert tr.n_hat[0] < 0 and tr.per_motor_pct[0] < 0 < tr.per_motor_pct[2]
    assert tr.n_hat_pct[0] == pytest.approx(100 * tr.n_hat[0] / eagle.params.derived.n_h)
    assert tr.motors_pct is None  # no motor commands in this log


def test_the_airborne_part_leaves_out_the_throttle_ramp_on_the_ground():
    t = np.arange(1000) * 0.03
    level = np.clip(t / 9.0, 0.0, 1.0) * 0.6  # 9 s ramp to 0.6, then hover
    level[-30:] = np.linspace(0.6, 0.1, 30)  # landing
    motors = np.column_stack([level] * 4)
    (f,) = find_flights(t, np.ones(t.size, bool), motors)
    assert f.start == 0 and f.stop == 1000
    assert t[f.air_start] == pytest.approx(0.9 * 9.0, abs=0.05)
    assert f.air_stop < 1000 - 20
    (g,) = find_flights(t, np.ones(t.size, bool))  # no motor commands: all of it
    assert (g.air_start, g.air_stop) == (0, 1000)


def test_a_yaw_offset_in_the_log_is_found_and_undone(eagle):
    r = simulate(eagle.params, eagle.design(), _steps(12.0, every=1.0), SimOptions(noise=False))
    log = _decimated(r, 7)
    jump = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), math.radians(-17.2))
    k0 = 200
    q, qr = np.array(log.q), np.array(log.q_ref)
    q[k0:] = quat.multiply(jump, q[k0:])
    qr[k0:] = quat.multiply(jump, qr[k0:])
    bad = log_from_arrays(log.t, q, log.w, log.u, log.n_hat, qr, log.armed, seq=log.seq)
    k, D = frame_jumps(bad.t, bad.q, bad.w)
    assert k.tolist() == [k0] and abs(2 * math.degrees(math.acos(min(1.0, abs(D[0, 0]))))) == pytest.approx(
        17.2, abs=0.5
    )
    fixed, n = without_frame_jumps(bad)
    assert n == 1
    np.testing.assert_allclose(np.abs(np.sum(fixed.q * log.q, axis=1)), 1.0, atol=1e-6)
    assert frame_jumps(log.t, log.q, log.w)[0].size == 0  # the flight itself has none


@shared
def test_the_review_page_shows_the_bias_and_trim_and_an_airborne_what_if(eagle, panel_context):
    viser = pytest.importorskip("viser")
    from eagle_tuner.app.panels.review import ReviewPanel
    from eagle_tuner.app.session import TuningSession

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    panel = None
    try:
        panel = ReviewPanel(panel_context(server, TuningSession(eagle)))
        assert panel.open_bytes("eagle3.dat", (FLIGHTS / "eagle3.dat").read_bytes())
        assert panel._job.wait(60.0) and panel.error is None, panel.error
        text = panel.trim.content  # the first flight is selected on opening
        assert "tracking bias, mean error (deg)" in text and "RMS of the rest (deg)" in text
        b = bias(load_dat(FLIGHTS / "eagle3.dat").flight(0))
        assert f"{b.mean[0]:+.2f} [" in text and "% of hover speed" in text and "rear-right" in text
        assert panel.start_whatif() and panel._job.wait(120.0)
        assert "metrics airborne" in panel.whatif_state.content
        assert "12 frame change(s) of the log undone" in panel.whatif_state.content
        # the yaw offsets undone, the what-if's yaw tracks as the recording did (not 3x worse)
        wi = panel.whatif
        assert wi is not None and wi.simulated.rms_err_deg[2] < 2.0 * wi.recorded.rms_err_deg[2]
    finally:
        if panel is not None:
            panel.close()
        server.stop()
