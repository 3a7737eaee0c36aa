"""Key paths into a preset (core/keypath.py): one owner for ``control.Q[0]``-style keys, used by
the CLI's --set, the page's fields and auto-tune."""

from __future__ import annotations

import numpy as np
import pytest

from eagle_tuner.app.fields import FIELDS
from eagle_tuner.cli._common import apply_overrides
from eagle_tuner.core import presets
from eagle_tuner.core.design import DesignError
from eagle_tuner.core.params import ParameterError


@pytest.fixture(scope="module")
def preset():
    return presets.load("eagle-2018")


def test_every_page_field_reads_and_writes_through_the_preset(preset):
    for f in FIELDS:
        v = preset.get(f.key)
        assert isinstance(v, float)
        changed = preset.with_value(f.key, v * 1.01 if v else 0.5)
        assert changed.get(f.key) == pytest.approx(v * 1.01 if v else 0.5)


def test_vectors_scalars_and_the_observer_form(preset):
    p = preset.with_value("control.Q", 3.0).with_value("control.R", [1.0, 2.0, 3.0])
    assert list(p.get("control.Q")) == [3.0] * 9 and list(p.get("control.R")) == [1.0, 2.0, 3.0]
    assert preset.with_value("observer.form", "current").get("observer.form") == "current"
    assert preset.with_value("control.fs", 200).get("control.fs") == 200.0
    assert preset.get("control.Q[0]") == preset.control.weights.Q[0]


@pytest.mark.parametrize(
    "key,value,field,expected",
    [
        ("control.Q[9]", 1.0, "control.Q[9]", "an index of control.Q in 0..8"),
        ("warp.drive", 1.0, "warp.drive", "a section among"),
        ("motor.tau[0]", 1.0, "motor.tau[0]", "without an index"),
        ("control.Q[0]", "x", "control.Q[0]", "a number"),
        ("control.R", [1.0, 2.0], "control.R", "1 or 3 numbers"),
        ("motor.nope", 1.0, "motor.nope", "one of motor."),
        ("motor.tau", -1.0, "motor.tau", "(0, 10] s"),
    ],
)
def test_a_bad_key_or_value_names_the_key_and_what_was_expected(preset, key, value, field, expected):
    with pytest.raises((ParameterError, DesignError)) as e:
        preset.with_value(key, value)
    assert e.value.field == field and expected in e.value.expected


def test_the_cli_and_the_page_agree_on_every_key(preset):
    for f in FIELDS:
        v = preset.get(f.key) * 1.01 or 1.0
        via_cli = apply_overrides(preset, [f"{f.key}={v!r}"])
        assert via_cli.same_meaning(preset.with_value(f.key, v))
    whole = apply_overrides(preset, ["control.R=4,5,6"])
    np.testing.assert_array_equal(whole.control.weights.R, [4.0, 5.0, 6.0])


def test_a_key_reads_and_writes_with_the_same_stripping(preset):
    """Preset.get(" motor.tau") read 0.035, but with_value(" motor.tau", 0.04) raised: keypath
    stripped the key and Parameters.replace, given it unstripped, parsed it again by hand."""
    from eagle_tuner.core.params import Parameters

    assert preset.get(" motor.tau") == preset.get("motor.tau")
    assert preset.with_value(" motor.tau", 0.04).get("motor.tau") == 0.04
    assert preset.params.replace(" motor.tau ", 0.04) == preset.params.replace("motor.tau", 0.04)
    assert Parameters.section_field(" airframe.Ixx") == ("airframe", "Ixx")
    assert preset.params.get(" motor.tau") == preset.params.motor.tau == preset.get("motor.tau")
    for key, expected in (
        ("motor.tau[0]", "without an index"),
        ("motor", "a key SECTION.NAME"),
        ("control.fs", "section in"),
        ("motor.nope", "one of motor."),
    ):
        with pytest.raises(ParameterError) as e:
            preset.params.replace(key, 0.04)
        assert e.value.field == key and expected in e.value.expected, (key, e.value.expected)


@pytest.mark.parametrize("key", ["motor.tau[0]", "control.fs", "motor.nope", "motor", 7])
def test_autotune_robust_ranges_take_the_keys_parameters_take(key):
    """autotune/spec.py checked range keys by hand (partition + dataclass fields)."""
    from eagle_tuner.autotune.spec import AutotuneError, Robustness

    with pytest.raises(AutotuneError) as e:
        Robustness(samples=4, ranges={key: (0.03, 0.04)})
    assert e.value.field == f"robust.ranges.{key}" and "section.field" in e.value.expected
    assert Robustness(samples=4, ranges={" motor.tau": (0.03, 0.04)}).ranges == {" motor.tau": (0.03, 0.04)}
