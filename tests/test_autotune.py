"""Auto-tune (eagle_tuner/autotune): batched gains, spec parsing, the search, its result and CLI."""

import json
import subprocess
import sys
import threading

import numpy as np
import pytest

from eagle_tuner.autotune import (
    AutotuneError,
    AxisSpec,
    Evaluator,
    Robustness,
    Spec,
    WeightSpace,
    autotune,
    diagnose,
    load_spec,
    spec_from_dict,
)
from eagle_tuner.autotune import cost as cost_mod
from eagle_tuner.autotune.optimisers import minimise
from eagle_tuner.autotune.spec import AXES
from eagle_tuner.core import presets
from eagle_tuner.core.design import ControlSpec, design
from eagle_tuner.sim import axis_step, tune_step

RP = dict(rise=0.2, overshoot=5.0, settling=0.4, peak_u=1.0)
YAW = dict(rise=0.5, overshoot=5.0, settling=1.0, peak_u=1.0)
SPEC = Spec(AxisSpec(axis="roll", **RP), AxisSpec(axis="pitch", **RP), AxisSpec(axis="yaw", **YAW))


@pytest.fixture(scope="module")
def eagle():
    return presets.load("eagle-2018")


@pytest.fixture(scope="module")
def tuned(eagle):
    return autotune(eagle, SPEC, seed=0, max_time=60.0)  # a budget, not a speed goal (benchmarks/ has those)


def test_batched_gains_equal_core_design(eagle):
    ev = Evaluator(eagle, SPEC)
    space = WeightSpace(eagle.control.weights, tie_roll_pitch=False)
    X = np.random.default_rng(1).uniform(*space.bounds, size=(5, space.dim))
    K, ok = ev.gains(space.axis_weights(X))
    assert ok.all()
    for x, k in zip(X, K):
        w = space.weights(x)
        ref = design(
            eagle.params,
            ControlSpec(fs=eagle.control.fs, weights=w, u_max=eagle.control.u_max),
            eagle.observer,
        ).K
        assert np.max(np.abs(k - ref)) <= 1e-9 * max(1.0, np.max(np.abs(ref)))


def test_weight_space_roundtrip_and_tie(eagle):
    tied = WeightSpace(eagle.control.weights)
    assert tied.dim == 4 and tied.names[0] == "log10_q_roll_pitch"
    w = tied.weights(tied.x0())
    assert np.allclose(w.Q, eagle.control.weights.Q, rtol=1e-12)  # eagle-2018 has equal roll/pitch weights
    assert np.array_equal(w.R, eagle.control.weights.R)
    Q = tied.weights(np.array([1.0, -1.0, 2.0, 0.5])).Q
    assert Q[0] == Q[1] == 10.0 and Q[3] == Q[4] == 0.1 and Q[2] == 100.0


def test_metrics_with_two_and_four_substeps_agree(eagle):
    K = eagle.design().K[None]
    a = Evaluator(eagle, SPEC, substeps=2).evaluate(K).metrics
    b = Evaluator(eagle, SPEC, substeps=4).evaluate(K).metrics
    assert np.allclose(
        a[..., [0, 2]], b[..., [0, 2]], atol=1.5 / 238, equal_nan=True
    )  # within a sample or so
    assert np.allclose(a[..., 5], b[..., 5], rtol=1e-3, equal_nan=True)


def test_each_case_measures_the_axes_it_steps_in_the_vehicles_loop(eagle):
    ev = Evaluator(eagle, SPEC)
    assert ev.case_names == ("roll", "pitch", "yaw", "together")
    assert [c.name for c in ev.cases] == ["roll-step", "pitch-step", "yaw-step", "tune-step"]
    assert all(c.options.saturation == "both" and c.options.observer for c in ev.cases)
    d = eagle.design()
    e = ev.evaluate(d.K[None])
    assert e.metrics.shape == (1, 1, 4, 3, 7)
    for c, name in enumerate(("roll", "pitch", "yaw")):
        # the axis alone: its own metrics are the simulator's for sim.axis_step, the others not measured
        m = axis_step(name).run(eagle.params, d).metrics.axes[c]
        assert e.metrics[0, 0, c, c, 0] == pytest.approx(m.rise_s, abs=1e-12)
        assert np.isnan(np.delete(e.metrics[0, 0, c], c, axis=0)).all()
    tune = tune_step(duration=SPEC.sim_duration()).run(eagle.params, d).metrics
    assert np.allclose(e.metrics[0, 0, 3, :, 5], [a.peak_u for a in tune.axes], atol=1e-12)
    # the demand at the step: -K e(0), above the clamped input on eagle-2018 (roll asks 1.56 u_max)
    assert e.demand.shape == (1, 4, 3) and e.demand[0, 0, 0] == pytest.approx(
        d.K[0, 0] * np.sin(np.radians(5.0)), rel=1e-12
    )
    assert e.demand[0, 0, 0] / d.u_max[0] > 1.5 and e.metrics[0, 0, 0, 0, 5] == pytest.approx(d.u_max[0])


def test_spec_cases_parse_and_refuse_what_steps_no_constrained_axis(tmp_path):
    f = tmp_path / "spec.toml"
    f.write_text('cases = ["together", "yaw"]\n[all]\nrise = 0.3\n')
    spec, _ = load_spec(f)
    assert spec.cases == ("yaw", "together") and spec.as_dict()["cases"] == ["yaw", "together"]
    assert Spec.uniform(rise=0.2).cases == ("roll", "pitch", "yaw", "together")
    for bad in ([], ["sideways"], ["roll", "roll"], "roll"):
        with pytest.raises(AutotuneError) as e:
            spec_from_dict({"cases": bad, "all": {"rise": 0.2}})
        assert e.value.field == "spec.cases"
    with pytest.raises(AutotuneError, match="a case that steps pitch"):
        spec_from_dict({"cases": ["roll", "yaw"], "all": {"rise": 0.2}})
    only_roll = spec_from_dict({"cases": ["roll"], "roll": {"rise": 0.2}})[0]
    assert only_roll.cases == ("roll",) and only_roll.steps("roll") == ("roll",)


def test_cost_zero_only_inside_the_margin():
    r = np.full((1, 3, 4), np.nan)
    r[0, 0, 0] = 0.94
    assert cost_mod.cost(r, 0.05)[0] == 0.0
    r[0, 0, 0] = 0.97  # met, but inside the margin band: a small cost and it binds
    assert 0.0 < cost_mod.cost(r, 0.05)[0] < 1e-3
    assert cost_mod.binding(r[0], 0.05) == ["roll.rise"]


def test_spec_errors_carry_field_value_expected(tmp_path):
    with pytest.raises(AutotuneError) as e:
        AxisSpec(axis="yaw", rise=-0.1)
    assert (e.value.field, e.value.value) == ("yaw.rise", -0.1) and "(0, 10] s" in e.value.expected
    with pytest.raises(AutotuneError, match="at least one limit"):
        Spec()
    with pytest.raises(AutotuneError) as e:
        spec_from_dict({"all": {"rise": 0.2, "risetime": 1}})
    assert e.value.field == "all.risetime"
    with pytest.raises(AutotuneError) as e:
        Robustness(samples=4, ranges={"airframe.Jxx": (0.03, 0.04)})
    assert e.value.field == "robust.ranges.airframe.Jxx"
    f = tmp_path / "spec.toml"
    f.write_text(
        "margin = 0.1\n[all]\nrise = 0.2\nsettling = 0.4\n[yaw]\nrise = 0.5\n[robust]\nsamples = 4\n"
        'ranges = { "motor.tau" = [0.03, 0.04] }\n'
    )
    spec, robust = load_spec(f)
    assert spec.roll.rise == 0.2 and spec.yaw.rise == 0.5 and spec.yaw.settling == 0.4 and spec.margin == 0.1
    assert robust.samples == 4 and robust.ranges == {"motor.tau": (0.03, 0.04)}
    f.write_text("[all]\nrise = 'fast'\n")
    with pytest.raises(AutotuneError) as e:
        load_spec(f)
    assert e.value.field.endswith("roll.rise") and str(f) in e.value.field


def test_autotune_meets_the_spec_and_the_simulator_agrees(eagle, tuned):
    assert tuned.met and tuned.cost == 0.0 and tuned.reason == "target"
    searched = np.where(cost_mod.clamped(SPEC), np.nan, tuned.ratios)  # peak_u <= 1: the clamp holds it
    assert np.all(np.nan_to_num(searched, nan=0) <= 0.95 + 1e-9) and np.all(tuned.ratios <= 1.0)
    assert set(tuned.binding) <= {
        f"{a}.{m}" for a in ("roll", "pitch", "yaw") for m in ("rise", "overshoot", "settling", "peak_u")
    }
    # The eagle-2018 weights themselves do not meet it (rise 0.4 s, peak input 1.56 u_max on roll)
    ev = Evaluator(eagle, SPEC)
    r0, _ = cost_mod.ratios(ev.evaluate(eagle.design().K[None]), SPEC, ev.u_max)
    assert cost_mod.cost(r0, SPEC.margin)[0] > 0.1
    # Independent check through the public simulator, from the saved weights' own design
    d = design(
        eagle.params, ControlSpec(fs=238.0, weights=tuned.weights, u_max=eagle.control.u_max), eagle.observer
    )
    assert np.allclose(d.K, tuned.K, atol=1e-9)
    # ... in the Tune page's scenario with the vehicle's limits (sim.tune_step), as the Tune table shows it
    tune = tune_step().run(eagle.params, d)
    for j, a in enumerate(SPEC.axes):
        m = tune.metrics.axes[j]
        assert m.rise_s <= a.rise and m.settling_s <= a.settling and m.overshoot_pct <= a.overshoot
        assert m.peak_u <= a.peak_u * eagle.control.u_max[j]
        # ... and each axis stepped alone, as the Vehicle tab's "Step on the vehicle" does it
        alone = axis_step(AXES[j]).run(eagle.params, d)
        m = alone.metrics.axes[j]
        assert m.rise_s <= a.rise and m.settling_s <= a.settling and m.overshoot_pct <= a.overshoot
        assert alone.verdict.kind == "fine"
    assert tune.verdict.kind == "fine"
    assert [v[:2] for v in tuned.verdicts] == [(c, "fine") for c in ("roll", "pitch", "yaw", "together")]
    assert tuned.scenario.startswith("cases: roll, pitch, yaw each stepped alone")
    assert "step to roll 10, pitch 10, yaw 10 deg at 0 s; 1.6 s" in tuned.scenario
    text = tuned.table()
    assert "MET" in text and "x u_max" in text and "roll   rise" in text and "together" in text
    assert "(the u_max clamp)" in text and not tuned.diagnosis


def test_result_saves_as_a_preset(tuned, tmp_path):
    store = presets.PresetStore(tmp_path, readonly=())
    path = store.save(tuned.to_preset("tuned-1", group="g3"))
    back = store.load("g3/tuned-1")
    assert path.name == "tuned-1.toml"
    assert np.array_equal(back.control.weights.Q, tuned.weights.Q)
    assert back.params == tuned.preset.params and "auto-tuned from eagle/eagle-2018" in back.meta.description
    assert json.loads(json.dumps(tuned.as_dict()))["met"] is True


def test_progress_and_stop_flag(eagle):
    stop = threading.Event()
    seen = []

    def progress(p):
        seen.append(p)
        if p.sims > 300:
            stop.set()

    hard = Spec.uniform(rise=0.05, settling=0.1)  # not reachable: only the stop flag ends it
    r = autotune(eagle, hard, max_time=30.0, progress=progress, stop=stop)
    assert r.reason == "stopped" and not r.met
    assert len(seen) >= 2 and all(b.sims >= a.sims for a, b in zip(seen, seen[1:]))
    assert seen[-1].best_K.shape == (3, 9) and seen[-1].best_cost == pytest.approx(
        min(s.best_cost for s in seen)
    )
    assert "roll.rise" in r.binding and "VIOLATED" in r.table()


def test_robust_worst_case_is_no_better_than_nominal(eagle):
    K = eagle.design().K[None]
    nominal = Evaluator(eagle, SPEC)
    robust = Evaluator(eagle, SPEC, robust=Robustness(samples=6))
    assert len(robust.plants) == 6 and robust.plants[0] == eagle.params
    ixx = [p.airframe.Ixx for p in robust.plants[1:]]
    assert min(ixx) >= 0.032 and max(ixx) <= 0.034 and len(set(ixx)) == 5
    rn, _ = cost_mod.ratios(nominal.evaluate(K), SPEC, nominal.u_max)
    rr, _ = cost_mod.ratios(robust.evaluate(K), SPEC, robust.u_max)
    assert np.all(np.nan_to_num(rr) >= np.nan_to_num(rn) - 1e-12)


@pytest.mark.parametrize("method", ["nelder-mead", "ga", "pycma"])
def test_other_optimisers_improve_on_a_quadratic(method):
    f = lambda X: np.sum((X - 1.5) ** 2, axis=1)  # noqa: E731
    r = minimise(
        f,
        np.zeros(4),
        (np.full(4, -3.0), np.full(4, 3.0)),
        method=method,
        target=1e-4,
        max_time=5.0,
        popsize=64 if method == "ga" else None,
    )
    assert r.f < 0.05 and np.allclose(r.x, 1.5, atol=0.2)
    r = minimise(
        f, np.zeros(4), (np.full(4, -3.0), np.full(4, 3.0)), method="cmaes", target=1e-8, max_time=5.0
    )
    assert r.reason == "target" and r.f <= 1e-8


def _cli(*args, env_root):
    import os

    env = dict(os.environ, EAGLE_TUNER_PRESETS=str(env_root))
    return subprocess.run(
        [sys.executable, "-m", "eagle_tuner", "autotune", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )


def test_cli_bad_arguments_exit_2_with_one_line(tmp_path):
    for args in (
        ["--rise", "0.2,0.3"],
        [],
        ["--rise", "-1"],
        ["--rise", "0.2", "--group", "g"],
        ["--rise", "0.2", "--save", "../x"],
        ["--rise", "0.2", "--cases", "roll,sideways"],
        ["--rise", "0.2", "--cases", "roll"],  # pitch and yaw have limits but no case steps them
    ):
        p = _cli(*args, env_root=tmp_path)
        assert p.returncode == 2, (args, p.stderr)
        assert p.stderr.startswith("eagle-tuner: error:") and p.stderr.count("\n") == 1


def test_cli_json_and_save(tmp_path):
    p = _cli(
        "--rise",
        "0.2,0.2,0.5",
        "--overshoot",
        "5",
        "--settling",
        "0.4,0.4,1.0",
        "--peak-u",
        "1",
        "--max-time",
        "60",
        "--save",
        "cli-tuned",
        "--group",
        "t",
        "--json",
        env_root=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["met"] and (tmp_path / "t" / "cli-tuned.toml").is_file()
    assert {r["unit"] for r in out["rows"]} == {"s", "%", "x u_max"}


def test_importing_autotune_and_fit_loads_no_ui_network_or_plotting():
    code = (
        "import sys, eagle_tuner.autotune, eagle_tuner.fit, eagle_tuner.cli.autotune, eagle_tuner.cli.fit; "
        "print(sorted(m for m in ('viser', 'zenoh', 'matplotlib', 'control') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip() == "[]"


def test_delay_option_simulates_the_computation_delay(eagle):
    K = eagle.design().K[None]
    a = Evaluator(eagle, SPEC).evaluate(K).metrics[0, 0, -1]  # the three together
    b = Evaluator(eagle, SPEC, delay=True).evaluate(K).metrics[0, 0, -1]
    assert all(c.options.delay for c in Evaluator(eagle, SPEC, delay=True).cases)
    assert not np.allclose(a, b) and np.all(b[:, 1] >= a[:, 1] - 1e-9)  # no less overshoot one sample late


def test_stop_set_before_the_search_reports_the_start_point(eagle):
    # A stop flag already set when the search starts (the page's Stop pressed as Run is): the
    # optimiser evaluates nothing, and the result is the starting weights' report, not a ValueError from reshaping None.
    stop = threading.Event()
    stop.set()
    r = autotune(eagle, Spec.uniform(rise=0.05, settling=0.1), max_time=30.0, stop=stop)
    assert r.reason == "stopped" and r.iterations == 0
    assert r.K.shape == (3, 9) and np.all(np.isfinite(r.K))


#: The spec of the issue the cases came from: "met" by the search when it stepped the three axes
#: together only; yaw stepped alone then rose in 0.143 s.
ISSUE = spec_from_dict({"all": {"rise": 0.12, "overshoot": 2.0, "settling": 0.3}, "yaw": {"rise": 0.14}})[0]


def test_a_spec_the_axes_alone_cannot_meet_stops_early_and_says_why(eagle):
    r = autotune(eagle, ISSUE, seed=0, max_time=120.0)
    assert not r.met and r.reason == "stagnated" and r.elapsed_s < 120.0
    assert r.per_case(2, 0)["yaw"] > 0.14  # yaw alone, the case that binds
    (why,) = r.diagnosis
    assert why.startswith(
        "yaw rise 0.143 s > 0.14 s (in yaw): best reachable with every other limit met 0.143 s;"
    )
    assert (
        "yaw rise needs more u_max: at u_max = 0.1 the fastest 10-90 % rise of a 10 deg yaw step is 0.143 s"
        in why
    )
    assert "why: yaw rise" in r.table() and r.as_dict()["diagnosis"] == [why]
    # the bound is the linear model's full-u_max response; no candidate of the search beat it
    d = eagle.design()
    bound = diagnose.fastest_rise_s(d.Ad, d.Bd, d.u_max, 2, 10.0, d.fs)
    assert bound == pytest.approx(34 / 238) and r.values[2, 0] >= bound - 1e-12


def test_explain_names_the_shared_motors_when_the_axis_alone_meets_it():
    spec = spec_from_dict({"cases": ["yaw", "together"], "yaw": {"rise": 0.2}})[0]
    reach = diagnose.Reach(2)
    rc = np.full((2, 3, 4), np.nan)
    rc[0, 2, 0], rc[1, 2, 0] = 0.9, 1.1  # yaw rise: 0.18 s alone, 0.22 s together
    reach.update(rc[None], np.array([True]))
    from eagle_tuner.core import presets as _p

    d = _p.load("eagle-2018").design()
    (why,) = diagnose.explain(
        spec, reach, spec.cases, rc, Ad=d.Ad, Bd=d.Bd, u_max=d.u_max, fs=d.fs, u_hover=0.562, sims=8
    )
    assert why.startswith("yaw rise 0.22 s > 0.2 s (in together): best reachable with every other limit met")
    assert "needs more u_max than the three axes share: at these weights yaw alone gives 0.18 s" in why
    assert "stepped with the others 0.22 s" in why and "ask 1.06 of one motor's full throttle" in why


def test_limits_met_but_a_verdict_not_fine_is_not_met(eagle):
    # Q roll = Q pitch = 1e4 brakes at u_max and loses tracking (docs/simulator.md); a peak_u <= 1
    # limit holds by the clamp, so the cost is 0 at once: the verdict is what says no.
    hard = eagle.with_value("control.Q[0]", 1e4).with_value("control.Q[1]", 1e4)
    r = autotune(hard, Spec.uniform(peak_u=1.0), max_time=30.0)
    assert r.reason == "target" and r.cost == 0.0 and not r.met
    assert dict((c, k) for c, k, _ in r.verdicts)["roll"] == "saturation-limited"
    assert any(
        d.startswith("every limit holds, but the nonlinear verdict of roll is saturation-limited")
        for d in r.diagnosis
    )


def test_minimise_stops_a_plateau_as_stagnated():
    floor = lambda X: 1.0 + np.sum((X - 0.5) ** 2, axis=1)  # noqa: E731  # cost 0 is never reached
    r = minimise(floor, np.zeros(3), (np.full(3, -2.0), np.full(3, 2.0)), max_time=30.0, stall_evals=400)
    assert r.reason == "stagnated" and r.f < 1.0 + 1e-3 and r.evals >= 400
    none = minimise(floor, np.zeros(3), (np.full(3, -2.0), np.full(3, 2.0)), max_evals=3000, stall_evals=None)
    assert none.reason == "evals"


def test_pycma_replays_its_seed_and_leaves_numpys_global_generator_alone():
    f = lambda X: np.sum((X - 1.5) ** 2, axis=1)  # noqa: E731
    box = (np.full(4, -3.0), np.full(4, 3.0))
    before = np.random.get_state()[1].copy()
    a = minimise(f, np.zeros(4), box, method="pycma", seed=3, target=1e-6, max_time=5.0)
    b = minimise(f, np.zeros(4), box, method="pycma", seed=3, target=1e-6, max_time=5.0)
    assert np.array_equal(np.random.get_state()[1], before)
    assert a.reason == "target" and a.evals == b.evals and np.array_equal(a.x, b.x)
