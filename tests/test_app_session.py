"""The tab's tuning session without a browser: edits, refusals, linking, reset, concurrency, preview."""

from __future__ import annotations

import math
import threading
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from eagle_tuner.app import render
from eagle_tuner.app.fields import BY_KEY, FIELDS
from eagle_tuner.app.panels.tuning import from_widget, to_widget
from eagle_tuner.app.preview import linear_step
from eagle_tuner.app.session import TuningSession
from eagle_tuner.core import presets
from eagle_tuner.core.model import STATE_NAMES


@pytest.fixture(scope="module")
def preset():
    return presets.load("eagle-2018")


def test_every_field_reads_the_preset(preset):
    s = TuningSession(preset)
    values = s.values()
    assert set(values) == set(BY_KEY)
    assert values["control.Q[0]"] == pytest.approx(139.6245112700232)
    assert values["airframe.Izz"] == pytest.approx(0.0575)
    assert values["control.fs"] == 238.0


def test_a_weight_change_redesigns_and_moves_its_linked_twin(preset):
    s = TuningSession(preset)
    K0 = s.design.K.copy()
    up = s.set("control.Q[0]", 600.0)
    assert up.ok and set(up.changed) == {"control.Q[0]", "control.Q[1]"}
    assert up.values["control.Q[1]"] == 600.0
    assert up.design.K[0, 0] > K0[0, 0] and up.design.K[1, 1] > K0[1, 1]
    s.link_roll_pitch = False
    up = s.set("control.Q[0]", 50.0)
    assert up.changed == ("control.Q[0]",) and up.values["control.Q[1]"] == 600.0


@pytest.mark.parametrize(
    "key,value,field",
    [
        ("motor.tau", -0.01, "motor.tau"),
        ("motor.V_min", 20.0, "motor.V_min"),
        ("control.R[2]", 0.0, "control.R[2]"),
        ("airframe.mass", float("nan"), "airframe.mass"),
        ("airframe.mass", "heavy", "airframe.mass"),
        ("control.fs", 0.5, "control.fs"),
    ],
)
def test_a_refused_value_changes_nothing_and_says_why(preset, key, value, field):
    s = TuningSession(preset)
    before, design = s.values(), s.design
    up = s.set(key, value)
    assert not up.ok
    assert up.error.field == key and up.error.core_field == field
    assert up.error.expected and key in up.error.message
    assert s.values() == before and s.design is design and up.design is design


def test_reset_returns_to_the_loaded_preset(preset):
    s = TuningSession(preset)
    s.set("motor.tau", 0.05)
    s.set("control.R[2]", 2.0)
    assert {k for k, _, _ in s.diff_from_loaded()} == {"motor.tau", "control.R[2]"}
    up = s.reset()
    assert up.ok and s.values() == TuningSession(preset).values() and s.diff_from_loaded() == []


def test_concurrent_edits_never_mix_two_designs(preset):
    """Eight threads editing at once: the final design is exactly the design of the final values."""
    s = TuningSession(preset)
    errors = []

    def worker(i):
        try:
            for j in range(15):
                s.set("control.Q[2]" if i % 2 else "motor.tau", (1.0 + j + i) if i % 2 else 0.02 + 0.001 * j)
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    current, d, _ = s.snapshot()
    again = current.design()
    np.testing.assert_array_equal(d.K, again.K)
    assert current.get("motor.tau") == s.values()["motor.tau"]


def test_with_value_round_trips_every_field(preset):
    for f in FIELDS:
        v = preset.get(f.key)
        assert preset.with_value(f.key, v).get(f.key) == v


def test_log_widgets_round_trip():
    f = BY_KEY["control.Q[0]"]
    assert from_widget(f, to_widget(f, 139.6)) == pytest.approx(139.6, rel=1e-3)
    assert to_widget(f, 1e30) == f.hi  # clamped to the slider, never outside it
    lin = BY_KEY["motor.tau"]
    assert to_widget(lin, 0.035) == 0.035 == from_widget(lin, 0.035)
    assert to_widget(lin, 3.0) == lin.hi  # the linear slider too; the typed field shows 3.0


def test_linear_preview_reaches_the_step_and_leaves_metrics_to_the_simulator(preset):
    d = preset.design()
    p = linear_step(d, step_deg=(10.0, 10.0, 10.0), duration=2.0)
    assert p.angles_deg.shape == (len(p.t), 3)
    np.testing.assert_allclose(p.angles_deg[-1], 10.0, atol=0.2)
    assert np.all(np.abs(p.u) <= d.u_max + 1e-12) and np.any(np.abs(p.u) >= d.u_max * (1 - 1e-9))
    # One owner of metrics (sim.metrics): the linear stand-in has none of its own, and says so.
    assert p.metrics is None and p.verdict is None and "simulator is warm" in p.scenario
    assert "simulator is warm" in render.metrics_html(p)


def test_renderings_show_gains_poles_and_warnings(preset):
    d = preset.design()
    p = linear_step(d)
    html = ET.fromstring("<root>" + render.gains_html(d) + "</root>")
    k_table, l_table = html.findall("div/table")
    cells = [[c.text for c in tr] for tr in k_table.findall("tr")]
    assert cells[0][1:] == list(STATE_NAMES) and [r[0] for r in cells[1:]] == ["ux", "uy", "uz"]
    # Each cell shows its gain to 4 significant digits (the page's number format).
    assert float(cells[1][1]) == pytest.approx(d.K[0, 0], rel=5e-4) and len(cells[1][1].lstrip("-")) <= 10
    assert float(cells[3][9]) == pytest.approx(d.K[2, 8], rel=5e-4)
    assert len(l_table.findall("tr")) == 1 + 6 and "L'" in "".join(html.itertext())
    summary = render.summary_markdown(d, p)
    assert f"{d.spectral_radius:.5f}" in summary and "verdict: pending" in summary
    svg = ET.fromstring(render.poles_svg(d.poles, d.observer_poles))
    circles = svg.findall("{http://www.w3.org/2000/svg}circle")
    poles = [c for c in circles if c.get("class") == "pole"]
    observer = [c for c in circles if c.get("class") == "observer"]
    assert len(poles) == len(d.poles) and len(observer) == len(d.observer_poles)
    # The unit circle is the one without a class; every stable pole is drawn inside it.
    (unit,) = [c for c in circles if c.get("class") is None]
    cx, cy, r = (float(unit.get(k)) for k in ("cx", "cy", "r"))
    for c in poles + observer:
        assert math.hypot(float(c.get("cx")) - cx, float(c.get("cy")) - cy) < r
    # Zoomed near z = 1: z = 1 (the circle's rightmost point) lies inside the 220 px view.
    assert 0 < cx + r < 220
    assert "|z| = " in poles[0].find("{http://www.w3.org/2000/svg}title").text


def test_the_observer_form_switches_and_bad_forms_are_refused(preset):
    s = TuningSession(preset)
    L_pred = s.design.L.copy()
    up = s.set_observer_form("current")
    assert up.ok and s.design.observer == "current"
    np.testing.assert_allclose(L_pred, s.design.Ad @ s.design.L, atol=1e-12)  # predictor = Ad x current
    bad = s.set_observer_form("kalman-ish")
    assert not bad.ok and bad.error.field == "observer.form" and s.design.observer == "current"


def test_apply_keeps_the_loaded_file_for_compare_and_reset(preset):
    """The fit's "Apply proposed update" and auto-tune's Apply change the design, not the loaded
    preset: Compare lists what changed against the file, Reset returns to the file."""
    from eagle_tuner.app.panels.presets import compare_parts

    s = TuningSession(preset)
    proposed = preset.with_value("airframe.Ixx", 0.0344).with_value("motor.tau", 0.04)
    up = s.apply(proposed.with_meta(name="fitted"))
    assert up.ok and set(up.changed) == {"airframe.Ixx", "motor.tau"}
    assert s.loaded is preset and s.current.meta == preset.meta and s.modified()
    text, k_html = compare_parts(s)
    assert "|Ixx (kg m^2) (`airframe.Ixx`)|0.0321|0.0344|" in text and "K current - K loaded" in k_html
    s.set("control.Q[0]", 1000.0)
    assert "|Q q1 roll (`control.Q[0]`)|139.625|1000|" in compare_parts(s)[0]  # values, not log10
    s.reset()
    assert s.values() == {k: preset.get(k) for k in BY_KEY} and not s.modified()


@pytest.mark.parametrize("text,want", [("12", 12.0), ("1e2", 100.0), (" 1000 ", 1000.0), ("0.5", 0.5)])
def test_typed_text_is_applied_exactly(preset, text, want):
    s = TuningSession(preset)
    up = s.set("control.Q[0]", text)
    assert up.ok and up.values["control.Q[0]"] == want == up.values["control.Q[1]"]


@pytest.mark.parametrize("text", ["abc", "-7", "", "1e7", "nan"])
def test_typed_text_outside_the_range_is_refused_not_clamped(preset, text):
    s = TuningSession(preset)
    before = s.values()
    up = s.set("control.Q[0]", text)
    assert not up.ok and s.values() == before
    assert up.error.message == f"control.Q[0] = {text!r} refused: expected a number in [1e-06, 1e+06] or 0"


@pytest.mark.parametrize(
    "key,text,want",
    [
        ("airframe.Ixx", "3.4e-2", 0.034),
        ("motor.tau", "35e-3", 0.035),
        ("motor.tau", " 1e-3 ", 0.001),
        ("control.fs", "500", 500.0),
        ("motor.V_min", "0", 0.0),
    ],
)
def test_a_typed_parameter_is_applied_exactly(preset, key, text, want):
    s = TuningSession(preset.with_value("motor.tau", 0.05))
    up = s.set(key, text)
    assert up.ok and up.values[key] == want


@pytest.mark.parametrize(
    "key,text,message",
    [
        ("airframe.Ixx", "abc", "airframe.Ixx = 'abc' refused: expected a number in [0.001, 0.5] kg m^2"),
        ("motor.tau", "-1", "motor.tau = '-1' refused: expected a number in [0.001, 0.5] s"),
        ("motor.tau", "1000", "motor.tau = '1000' refused: expected a number in [0.001, 0.5] s"),
        ("motor.tau", "inf", "motor.tau = 'inf' refused: expected a number in [0.001, 0.5] s"),
        ("propeller.CT", "", "propeller.CT = '' refused: expected a number in [0.001, 1]"),
        ("control.u_max[0]", "0", "control.u_max[0] = '0' refused: expected a number in [0.01, 1]"),
        # In range, refused by the core: its reason, naming the other field when it is another.
        (
            "airframe.Ixx",
            "0.1",
            "airframe.Ixx = '0.1' refused: expected at most the sum of the other two principal "
            "inertias (0.0915 kg m^2; triangle inequality)",
        ),
        (
            "motor.V_max",
            "1",
            "motor.V_max = '1' refused: motor.V_min = 1.11 would fail, expected less than motor.V_max = 1 V",
        ),
    ],
)
def test_a_typed_parameter_outside_its_range_is_refused_not_clamped(preset, key, text, message):
    s = TuningSession(preset)
    before, design = s.values(), s.design
    up = s.set(key, text)
    assert not up.ok and s.values() == before and s.design is design
    assert up.error.message == message


def test_responsiveness_scales_q_against_r_and_refuses_nonsense(preset):
    s = TuningSession(preset)
    Q0, R0 = s.current.control.weights.Q.copy(), s.current.control.weights.R.copy()
    assert s.set_responsiveness(4.0).ok
    np.testing.assert_allclose(s.current.control.weights.Q, 4.0 * Q0, rtol=1e-12)
    np.testing.assert_array_equal(s.current.control.weights.R, R0)
    assert s.set_responsiveness(2.0).ok  # relative to the entries, not compounding
    np.testing.assert_allclose(s.current.control.weights.Q, 2.0 * Q0, rtol=1e-12)
    up = s.set_responsiveness(1e6)
    assert not up.ok and "responsiveness" in up.error.message and s.responsiveness == 2.0


def test_bryson_entries_invert_their_weights(preset):
    from eagle_tuner.app.bryson import BRYSON

    u_max = preset.control.u_max
    for b in BRYSON:
        w = preset.get(b.key)
        assert b.weight(b.x_max(w, u_max), u_max) == pytest.approx(w, rel=1e-12)
    roll = BRYSON[0]
    assert roll.weight(10.0, u_max) == pytest.approx(1.0 / math.radians(5.0) ** 2)
