"""core/tunables.py: one table of tunable fields, from core/params.py's metadata and core/model.py's names.

The page's fields (app/fields.py) were hand-typed labels with units and ranges beside the core's
own metadata (field_info, which nothing called) and a second list of state names.
"""

import pytest

from eagle_tuner.app.fields import BY_KEY, FIELDS, GROUPS
from eagle_tuner.core import keypath
from eagle_tuner.core.model import INPUT_NAMES, OUTPUT_NAMES, STATE_LABELS, STATE_NAMES
from eagle_tuner.core.params import ParameterError, Parameters, field_info
from eagle_tuner.core.presets import Preset
from eagle_tuner.core.tunables import GROUPS as CORE_GROUPS
from eagle_tuner.core.tunables import PHYSICAL_KEYS, TUNABLES


def test_the_physical_fields_units_labels_and_ranges_are_the_parameters_metadata():
    rows = {t.key: t for t in TUNABLES}
    for key in PHYSICAL_KEYS:
        section, name = key.split(".")
        meta, t = field_info(section, name), rows[key]
        assert t.unit == ("" if meta["unit"] == "-" else meta["unit"]) and t.label == meta["label"]
        assert (t.lo, t.hi, t.step) == meta["tune"]
        lo, hi = meta["range"]
        assert lo <= t.lo < t.hi <= hi, key  # the range offered lies inside the valid one
        field = BY_KEY[key]
        assert field.unit == t.unit and field.bounds() == (t.lo, t.hi)
        assert field.label == f"{t.label} ({t.unit or '-'})"


def test_the_offered_ranges_ends_pass_the_fields_own_range_check():
    """Each end of an offered range is a value the parameter's own range takes; what may still
    refuse it is a rule across parameters (V_min < V_max, the inertias' triangle, hover)."""
    for key in PHYSICAL_KEYS:
        t = next(t for t in TUNABLES if t.key == key)
        for v in (t.lo, t.hi):
            try:
                Parameters().replace(key, v)
            except ParameterError as e:
                assert "a finite number in" not in e.expected, (key, v, e)


def test_the_state_input_and_output_names_come_from_the_model():
    assert STATE_LABELS[:3] == ("q1 roll", "q2 pitch", "q3 yaw") and STATE_LABELS[3:] == STATE_NAMES[3:]
    labels = {f.key: f.label for f in FIELDS}
    assert [labels[f"control.Q[{i}]"] for i in range(len(STATE_NAMES))] == [
        f"Q {s} (log10)" for s in STATE_LABELS
    ]
    assert [labels[f"control.R[{i}]"] for i in range(3)] == [f"R {u} (log10)" for u in INPUT_NAMES]
    assert labels["observer.sensor[3]"] == "sensor var wx rad^2/s^2 (log10)"
    assert len([k for k in labels if k.startswith("observer.sensor")]) == len(OUTPUT_NAMES)
    assert labels["control.u_max[0]"] == "u_max ux (-)" and labels["propeller.CT"] == "C_T (-)"


def test_every_tunable_is_a_key_path_a_preset_reads():
    preset = Preset()
    assert GROUPS == CORE_GROUPS and {t.group for t in TUNABLES} == set(GROUPS)
    assert [f.key for f in FIELDS] == [t.key for t in TUNABLES]
    for t in TUNABLES:
        keypath.parse_key(t.key)
        v = float(preset.get(t.key))
        assert v == pytest.approx(v)
