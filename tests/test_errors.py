"""The one error shape (core/errors.py): field, value, expected, the message written in one place.

Read from the source (ast): no class but `FieldError` stores ``self.expected`` itself, and the
package has one bounded-repr helper (`core.errors.shown`), so a new error class cannot quietly grow
its own message format.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

from eagle_tuner.core.errors import FieldError, ParameterError, cut, shown

PKG = Path(__file__).resolve().parent.parent / "eagle_tuner"
SOURCES = sorted(PKG.rglob("*.py"))


def _stores_expected(cls: ast.ClassDef) -> bool:
    for node in ast.walk(cls):
        targets = node.targets if isinstance(node, ast.Assign) else []
        for t in targets:
            for el in t.elts if isinstance(t, ast.Tuple) else [t]:
                if isinstance(el, ast.Attribute) and el.attr == "expected":
                    if isinstance(el.value, ast.Name) and el.value.id == "self":
                        return True
    return False


def test_only_the_base_writes_the_field_value_expected_shape():
    writers = []
    for path in SOURCES:
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef) and _stores_expected(node):
                writers.append(f"{path.relative_to(PKG)}:{node.name}")
    assert writers == ["core/errors.py:FieldError"]


def test_one_bounded_repr_helper():
    defs = []
    for path in SOURCES:
        tree = ast.parse(path.read_text(), filename=str(path))
        defs += [
            f"{path.relative_to(PKG)}:{n.name}"
            for n in ast.walk(tree)
            if isinstance(n, ast.FunctionDef) and n.name in ("shown", "_shown")
        ]
    assert defs == ["core/errors.py:shown"]


ERRORS = [
    ("eagle_tuner.core.params", "ParameterError"),
    ("eagle_tuner.core.design", "DesignError"),
    ("eagle_tuner.protocol.messages", "MessageError"),
    ("eagle_tuner.protocol.recording", "RecordingError"),
    ("eagle_tuner.fit.data", "FitError"),
    ("eagle_tuner.review.flight", "FlightError"),
    ("eagle_tuner.sim.plant", "SimError"),
    ("eagle_tuner.autotune.spec", "AutotuneError"),
    ("eagle_tuner.link.config", "LinkConfigError"),
    ("eagle_tuner.link.recorder", "RecordError"),
    ("eagle_tuner.link.foxglove_live", "FoxgloveError"),
    ("eagle_tuner.firmware.config", "FirmwareError"),
    ("eagle_tuner.firmware.wire", "WireError"),
    ("eagle_tuner.app.panels.kick", "KickError"),
    ("eagle_tuner.app.panels.step", "StepError"),
]


@pytest.mark.parametrize(("module", "name"), ERRORS, ids=[n for _, n in ERRORS])
def test_each_error_is_a_field_error_and_still_a_value_error(module, name):
    cls = getattr(importlib.import_module(module), name)
    e = cls("motor.tau", 0.5, "a number in (0, 0.2] s")
    assert isinstance(e, FieldError) and isinstance(e, ValueError)
    assert (e.field, e.value, e.expected) == ("motor.tau", 0.5, "a number in (0, 0.2] s")
    refused = " refused" if name in ("KickError", "StepError") else ""
    assert str(e) == f"motor.tau = 0.5{refused}: expected a number in (0, 0.2] s"


def test_the_params_error_is_the_errors_module_s():
    from eagle_tuner.core import params

    assert params.ParameterError is ParameterError


def test_a_preset_error_names_its_file_and_bounds_what_it_quotes():
    from eagle_tuner.core.presets import PresetError

    e = PresetError("/p/x.toml", "motor.tau", list(range(12)), "y" * 400)
    assert str(e) == f"/p/x.toml: motor.tau = <list of 12 entries>: expected {'y' * 297}..."
    assert e.path == "/p/x.toml" and e.expected == "y" * 400


def test_shown_bounds_what_cannot_or_should_not_be_printed():
    import numpy as np

    assert shown("x" * 200) == ascii("x" * 200)[:77] + "..."
    assert shown(list(range(9))) == "<list of 9>"
    assert shown(list(range(9)), most=9) == ascii(list(range(9)))
    assert shown(10**5000) == "<int>"
    assert shown(np.arange(12.0).reshape(3, 4), arrays=True) == "<array of shape [3, 4]>"
    assert shown(np.arange(2.0), arrays=True) == "[0.0, 1.0]"
    assert cut("abcdef", 5) == "ab..." and cut("abc", 5) == "abc"
