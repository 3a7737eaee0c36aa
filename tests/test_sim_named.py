"""Named scenarios (sim/named.py): one definition, one default, and every tool that flies a step
giving the same metrics for the same design (to 1e-9): the Tune preview (and so the push dialog's
verdict), auto-tune's cases, `eagle-tuner simulate`, the Vehicle tab's step prediction and the
review's what-if."""

from __future__ import annotations

import json
import math
from dataclasses import astuple

import numpy as np
import pytest

from eagle_tuner import sim
from eagle_tuner.app.panels import push, step
from eagle_tuner.app.preview import DURATION, STEP_DEG, NonlinearPreview, linear_step
from eagle_tuner.app.session import TuningSession
from eagle_tuner.autotune import AxisSpec, Evaluator, Spec, autotune, spec_from_dict
from eagle_tuner.cli import main
from eagle_tuner.core import gainset as gs_mod
from eagle_tuner.core import presets, vehicle_loop
from eagle_tuner.core.quaternion import to_rpy
from eagle_tuner.protocol.messages import Telemetry
from eagle_tuner.review import from_arrays
from eagle_tuner.review.whatif import what_if

TOL = 1e-9
FIELDS = sim.METRIC_FIELDS


@pytest.fixture(scope="module")
def eagle():
    # eagle-2018's roll and pitch ask 1.56 u_max at a 10 deg step: the limits decide the numbers
    return presets.load("eagle-2018")


def _row(m) -> np.ndarray:
    return np.array([np.nan if v is None else float(v) for v in astuple(m)])


def _same(a, b) -> None:
    """Two AxisMetrics (or (7,) rows) equal to TOL, undefined in the same places."""
    a, b = (x if isinstance(x, np.ndarray) else _row(x) for x in (a, b))
    assert np.array_equal(np.isnan(a), np.isnan(b)), (a, b)
    assert np.nanmax(np.abs(a - b)) <= TOL, (a, b)


def test_the_default_everywhere_is_the_vehicles_loop(eagle):
    o = sim.SimOptions()
    assert (o.saturation, o.observer) == (vehicle_loop.VEHICLE_SATURATION, True) == ("both", True)
    st = sim.LoopStepper(eagle.params, eagle.design().controller())
    assert st.saturation == "both"
    for named in (sim.tune_step(), sim.axis_step("yaw"), sim.replay(2.0), sim.replay(2.0, noise=True)):
        assert named.options.saturation == "both" and named.options.observer
        assert "limits u_max then motors (the vehicle's)" in named.describe()
    assert sim.replay(1.0, noise=True).options.noise and not sim.replay(1.0).options.noise
    # the page's linear preview reads the Tune step from core (no copy of it to drift)
    assert STEP_DEG is vehicle_loop.TUNE_STEP_DEG == sim.TUNE_STEP_DEG and DURATION == sim.TUNE_DURATION_S
    assert linear_step(eagle.design()).t[-1] == pytest.approx(vehicle_loop.TUNE_DURATION_S)
    with pytest.raises(sim.SimError, match="axis"):
        sim.axis_step("sideways")


def test_a_named_scenarios_stepper_flies_what_its_run_flies(eagle):
    d = eagle.design()
    named = sim.axis_step("pitch", 8.0)
    ref = named.run(eagle.params, d).result
    st = named.stepper(eagle.params, d)
    q = np.array([st.step(np.asarray(r)).q for r in ref.q_ref])
    assert np.max(np.abs(q - ref.q)) <= TOL


def test_every_entry_point_gives_the_same_metrics_for_one_design(eagle, capsys):
    d = eagle.design()
    tune = sim.tune_step().run(eagle.params, d)
    # the vehicle's limits are in force: the clamp at u_max shapes the response
    assert tune.metrics.roll.saturated and tune.metrics.roll.peak_u == pytest.approx(d.u_max[0])

    # 1. the Tune preview, whose verdict is the push dialog's (Vehicle panel: snapshot()[2].verdict)
    session = TuningSession(eagle, previewer=NonlinearPreview(sim, band_sets=0))
    preview = session.snapshot()[2]
    for a, b in zip(preview.metrics.axes, tune.metrics.axes):
        _same(a, b)
    assert preview.verdict.as_dict() == tune.verdict.as_dict()
    assert push.verdict_markdown(preview.verdict) is None  # fine: the push dialog asks nothing

    # 2. auto-tune's cases, the three together and each axis alone
    spec = Spec(*(AxisSpec(axis=a, rise=0.5) for a in sim.AXES), duration=1.5)
    ev = Evaluator(eagle, spec)
    e = ev.evaluate(d.K[None]).metrics[0, 0]  # (cases, axes, fields)
    alone = {a: sim.axis_step(a).run(eagle.params, d) for a in sim.AXES}
    for j, a in enumerate(sim.AXES):
        _same(e[3, j], tune.metrics.axes[j])
        _same(e[j, j], alone[a].metrics.axes[j])
    outcomes = ev.run_cases(d.K)
    assert {k: o.verdict.kind for k, o in outcomes.items()} == {
        "roll": alone["roll"].verdict.kind,
        "pitch": alone["pitch"].verdict.kind,
        "yaw": alone["yaw"].verdict.kind,
        "together": tune.verdict.kind,
    }

    # 3. eagle-tuner simulate with the same three steps and its default (the vehicle's) limits
    argv = ["simulate", "--no-noise", "--duration", "1.5", "--json"]
    argv += ["--step", "roll:10@0", "--step", "pitch:10@0", "--step", "yaw:10@0"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scenario"].endswith("limits u_max then motors (the vehicle's)")
    for j, a in enumerate(sim.AXES):
        got = out["metrics"][a]
        _same(np.array([np.nan if got[f] is None else float(got[f]) for f in FIELDS]), tune.metrics.axes[j])
    for a in sim.AXES:  # and one axis alone
        assert main(["simulate", "--no-noise", "--duration", "1.5", "--json", "--step", f"{a}:10@0"]) == 0
        got = json.loads(capsys.readouterr().out)["metrics"][a]
        row = np.array([np.nan if got[f] is None else float(got[f]) for f in FIELDS])
        _same(row, alone[a].metrics.axes[sim.AXES.index(a)])

    # 4. the Vehicle tab's step prediction: the model flying the active set through the recorded
    #    reference (here the step itself, from hover at the first sample)
    gs = gs_mod.build(d, preset="eagle-2018")
    for j, a in enumerate(sim.AXES):
        req = step.StepRequest(a, 10.0, 1.5)
        q_step = step.stepped_reference((1.0, 0.0, 0.0, 0.0), a, 10.0)
        ref = alone[a].result
        samples = [
            Telemetry("v", k, k / d.fs, tuple(ref.q[k]), tuple(ref.omega[k]), (0.0,) * 3, tuple(ref.u[k]),
                      tuple(q_step), gs["id"], True, 0.5)
            for k in range(ref.t.size)
        ]  # fmt: skip
        r = step.analyse(req, "v", samples, q_step, params=eagle.params, active=gs, fs=d.fs)
        _same(r.predicted, alone[a].metrics.axes[j])
        _same(r.measured, alone[a].metrics.axes[j])  # the "vehicle" here is the model itself

    # ... and the Vehicle tab's telemetry overlay (push.predict) flies the same loop
    _, att = push.predict(eagle.params, gs, samples)
    assert np.max(np.abs(att - np.degrees(to_rpy(alone["yaw"].result.q)))) <= 1e-6

    # 5. the review's what-if on a "recording" of the Tune step: its simulation's metrics
    rec = tune.result
    log = from_arrays(
        rec.t, rec.q, rec.omega, rec.u, rec.xhat[:, 6:9], rec.q_ref, np.ones(rec.t.size, bool), vehicle="v"
    )
    wi = what_if(log, eagle.params, d)  # its own default: the vehicle's loop, noise on, metrics on the twin
    assert wi.sim.twin is not None
    for a, b in zip(wi.sim.metrics.axes, tune.metrics.axes):
        _same(a, b)


def test_the_issues_autotune_and_simulate_agree_on_the_three_steps(eagle, capsys):
    # eagle-tuner autotune --rise 0.12,0.12,0.14 --overshoot 2 --settling 0.3, then simulate with
    # the same Q, R and the three steps: the together column of the result is what simulate prints.
    spec = spec_from_dict({"all": {"rise": 0.12, "overshoot": 2.0, "settling": 0.3}, "yaw": {"rise": 0.14}})[
        0
    ]
    r = autotune(eagle, spec, seed=0, max_time=60.0)
    q = ",".join(repr(float(v)) for v in r.weights.Q)
    dur = spec.sim_duration()
    argv = ["simulate", "--set", f"control.Q={q}", "--no-noise", "--duration", f"{dur!r}", "--json"]
    assert main(argv + ["--step", "roll:10@0", "--step", "pitch:10@0", "--step", "yaw:10@0"]) == 0
    out = json.loads(capsys.readouterr().out)["metrics"]
    names = {"rise": "rise_s", "overshoot": "overshoot_pct", "settling": "settling_s"}
    for j, a in enumerate(sim.AXES):
        for i, m in enumerate(("rise", "overshoot", "settling")):
            v = out[a][names[m]]
            assert r.per_case(j, i)["together"] == pytest.approx(0.0 if v is None else v, abs=TOL)
        assert main(argv + ["--step", f"{a}:10@0"]) == 0  # ... and each axis alone
        one = json.loads(capsys.readouterr().out)["metrics"][a]
        assert r.per_case(j, 0)[a] == pytest.approx(one["rise_s"], abs=TOL)
    # and the verdict is the one both would print: not met, because of yaw stepped alone
    assert not r.met and r.per_case(2, 0)["yaw"] > 0.14 and math.isfinite(r.cost)
