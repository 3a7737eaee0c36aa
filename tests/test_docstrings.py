"""Every public function and method of core and sim documents its parameters and result (numpydoc).

python-control's convention: a summary line, then ``Parameters`` and ``Returns`` sections (a
function without arguments has ``Returns`` only). Checked for every function named in ``__all__``
of every module of eagle_tuner.core and eagle_tuner.sim (found by walking the packages, so a new
module is checked too), and for every public method of a class named there; a property is
documented like an attribute (a summary line, no sections). So a new public function or method
cannot land without them.
"""

import importlib
import inspect
import pkgutil
import re

import pytest

import eagle_tuner.core
import eagle_tuner.sim

PACKAGES = (eagle_tuner.core, eagle_tuner.sim)
OURS = tuple(f"{p.__name__}." for p in PACKAGES)
MODULES = [p.__name__ for p in PACKAGES] + [
    f"{p.__name__}.{m.name}" for p in PACKAGES for m in pkgutil.iter_modules(p.__path__)
]


def _section(doc: str, name: str) -> bool:
    # A numpydoc heading: the name alone on its line, underlined with dashes.
    return re.search(rf"^\s*{name}\n\s*-{{{len(name)}}}\s*$", doc, re.MULTILINE) is not None


def _methods(cls):
    """(name, function, takes self or cls) of the public methods a class defines itself."""
    for name, attr in vars(cls).items():
        if name.startswith("_"):
            continue
        if isinstance(attr, staticmethod):
            yield name, attr.__func__, False
        elif isinstance(attr, classmethod):
            yield name, attr.__func__, True
        elif isinstance(attr, property):
            continue  # an attribute: checked for its summary line below
        elif inspect.isfunction(attr):
            yield name, attr, True


def _public():
    """(qualified name, function, takes self or cls) once each, under the module that defines it."""
    seen = set()
    for modname in MODULES:
        mod = importlib.import_module(modname)
        for name in getattr(mod, "__all__", ()):
            obj = getattr(mod, name)
            if not getattr(obj, "__module__", "").startswith(OURS):
                continue
            if inspect.isfunction(obj) or hasattr(obj, "py_func"):  # numba's dispatchers too
                fn = getattr(obj, "py_func", obj)
                items = [(f"{fn.__module__}.{fn.__qualname__}", fn, False)]
            elif inspect.isclass(obj):
                items = [(f"{obj.__module__}.{obj.__qualname__}.{n}", f, b) for n, f, b in _methods(obj)]
            else:
                continue
            for item in items:
                if item[0] not in seen:
                    seen.add(item[0])
                    yield item


def _properties():
    seen = set()
    for modname in MODULES:
        mod = importlib.import_module(modname)
        for name in getattr(mod, "__all__", ()):
            obj = getattr(mod, name)
            if not inspect.isclass(obj) or not obj.__module__.startswith(OURS):
                continue
            for attr, value in vars(obj).items():
                qual = f"{obj.__module__}.{obj.__qualname__}.{attr}"
                if isinstance(value, property) and not attr.startswith("_") and qual not in seen:
                    seen.add(qual)
                    yield qual, value


FUNCTIONS = list(_public())
PROPERTIES = list(_properties())


def test_the_check_sees_the_public_functions_and_methods():
    names = {n for n, _, _ in FUNCTIONS}
    expected = {
        "eagle_tuner.core.design.design",
        "eagle_tuner.sim.runner.simulate",
        "eagle_tuner.core.keypath.parse_key",
        "eagle_tuner.core.presets.loads",
        "eagle_tuner.core.presets.Preset.with_value",
        "eagle_tuner.core.presets.PresetStore.save",
        "eagle_tuner.core.params.Parameters.replace",
        "eagle_tuner.sim.stepper.LoopStepper.step",
    }
    assert expected <= names, sorted(expected - names)
    assert {"eagle_tuner.core.keypath", "eagle_tuner.core.presets", "eagle_tuner.sim.kernel"} <= set(MODULES)


@pytest.mark.parametrize("modname", [m for m in MODULES if m.count(".") == 2], ids=lambda m: m)
def test_every_module_names_its_public_api(modname):
    # Without __all__ a module's functions would escape the check below.
    assert hasattr(importlib.import_module(modname), "__all__"), f"{modname}: no __all__"


@pytest.mark.parametrize(("name", "fn", "bound"), FUNCTIONS, ids=[n for n, _, _ in FUNCTIONS])
def test_public_function_has_parameters_and_returns(name, fn, bound):
    doc = inspect.getdoc(fn) or ""
    assert doc.strip(), f"{name}: no docstring"
    params = list(inspect.signature(fn).parameters)[1 if bound else 0 :]
    if params:  # a function without arguments has 'Returns' only
        assert _section(doc, "Parameters"), f"{name}: no 'Parameters' section"
    assert _section(doc, "Returns"), f"{name}: no 'Returns' section"


@pytest.mark.parametrize(("name", "prop"), PROPERTIES, ids=[n for n, _ in PROPERTIES])
def test_public_property_has_a_summary(name, prop):
    assert (inspect.getdoc(prop) or "").strip(), f"{name}: no docstring"
