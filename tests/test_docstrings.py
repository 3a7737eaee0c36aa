"""Every public function of core and sim documents its parameters and result (numpydoc, with units).

python-control's convention: a summary line, then ``Parameters`` and ``Returns`` sections (a
function without arguments has ``Returns`` only). Checked for every function named in ``__all__``
of the modules below, so a new public function cannot land without them.
"""

import importlib
import inspect
import re

import pytest

CORE = ("design", "export", "gainset", "margins", "model", "params", "quaternion")
SIM = (
    "batch",
    "clock",
    "kernel",
    "metrics",
    "named",
    "options",
    "plant",
    "reference",
    "result",
    "runner",
    "scenario",
    "stepper",
    "verdict",
    "warm",
)
MODULES = [f"eagle_tuner.core.{m}" for m in CORE] + [f"eagle_tuner.sim.{m}" for m in SIM]


def _section(doc: str, name: str) -> bool:
    # A numpydoc heading: the name alone on its line, underlined with dashes.
    return re.search(rf"^\s*{name}\n\s*-{{{len(name)}}}\s*$", doc, re.MULTILINE) is not None


def _public_functions():
    for modname in MODULES:
        mod = importlib.import_module(modname)
        for name in getattr(mod, "__all__", ()):
            obj = getattr(mod, name)
            if inspect.isfunction(obj) or hasattr(obj, "py_func"):  # numba's dispatchers too
                yield f"{modname}.{name}", getattr(obj, "py_func", obj)


FUNCTIONS = list(_public_functions())


def test_the_check_sees_the_public_functions():
    names = {n for n, _ in FUNCTIONS}
    assert "eagle_tuner.core.design.design" in names and "eagle_tuner.sim.runner.simulate" in names


@pytest.mark.parametrize(("name", "fn"), FUNCTIONS, ids=[n for n, _ in FUNCTIONS])
def test_public_function_has_parameters_and_returns(name, fn):
    doc = inspect.getdoc(fn) or ""
    assert doc.strip(), f"{name}: no docstring"
    if inspect.signature(fn).parameters:  # a function without arguments has 'Returns' only
        assert _section(doc, "Parameters"), f"{name}: no 'Parameters' section"
    assert _section(doc, "Returns"), f"{name}: no 'Returns' section"
