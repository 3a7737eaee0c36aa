"""The layering of docs/architecture.md, checked on every import of every module.

Every ``import`` and ``from ... import`` is read from the source (module level and inside functions,
relative ones resolved against the module's package) and checked against LAYERS: a package imports
only itself and the packages listed for it. The layers point down:

    core (+ the top-level resources, __version__)  <  protocol, sim, firmware  <  link, fit,
    autotune, review  <  app  <  cli

and core, protocol, sim, firmware, fit, review import neither viser nor zenoh (statically, and loaded).

Imports go at module level: one inside a function carries a ``# lazy:`` comment with the measured
cost it avoids or the cycle it breaks (docs/architecture.md, Conventions), and the two start-up
paths those comments protect are checked by loading them (``--help``, the app's server module).
Library packages (all but cli) never call print().
"""

import ast
import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "eagle_tuner"

_BASE = {"core", "resources", "eagle_tuner"}  # eagle_tuner: the package's own __init__ (__version__)
#: package -> the packages of eagle_tuner it may import (besides itself).
LAYERS = {
    "core": {"resources", "eagle_tuner"},
    "resources": set(),
    "protocol": _BASE,
    "sim": _BASE,
    "firmware": _BASE,  # the C flight controller's sources, their generated config, its wire codec
    "link": _BASE | {"protocol", "sim", "firmware"},
    "fit": _BASE | {"protocol", "sim"},
    "autotune": _BASE | {"sim"},
    "review": _BASE | {"protocol", "sim", "fit"},  # the review fits models to real flights
    "app": _BASE | {"protocol", "sim", "link", "fit", "autotune", "review"},
    "cli": _BASE | {"protocol", "sim", "firmware", "link", "fit", "autotune", "review", "app"},
    "__main__": {"cli"},
}
#: Upward imports kept for a stated reason, each to be removed (module -> the package it reaches).
SHIMS: dict[str, str] = {}  # a module allowed one upward import while code moves (none now)
NO_UI_OR_NETWORK = ("core", "protocol", "sim", "firmware", "fit", "review")


def _imports(path: Path):
    """(line, absolute module name) of every import in the file, relative ones resolved."""
    rel = path.relative_to(PKG.parent).with_suffix("")
    package = list(rel.parts[:-1])  # a/b/c.py and a/b/__init__.py both resolve `.` to a.b
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                assert base, f"{rel}: relative import beyond the top-level package"
                head = ".".join(base)
                if node.module:
                    yield node.lineno, f"{head}.{node.module}"
                else:  # from .. import sim: each name may be a module
                    for a in node.names:
                        yield node.lineno, f"{head}.{a.name}"
            else:
                yield node.lineno, node.module


def _layer(path: Path) -> str:
    rel = path.relative_to(PKG)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem if rel.stem != "__init__" else "eagle_tuner"


def _target(name: str) -> str | None:
    parts = name.split(".")
    if parts[0] != "eagle_tuner":
        return None
    if len(parts) == 1 or parts[1].startswith("__"):  # eagle_tuner, eagle_tuner.__version__
        return "eagle_tuner"
    return parts[1]


SOURCES = sorted(PKG.rglob("*.py"))


def test_the_import_reader_sees_relative_and_function_level_imports():
    found = dict((n, line) for line, n in _imports(PKG / "app" / "warmup.py"))
    assert (
        "eagle_tuner.sim" in found or "eagle_tuner.sim.warm" in found
    )  # `from .. import sim`, in a function
    found = {n for _, n in _imports(PKG / "review" / "flight.py")}
    assert "eagle_tuner.protocol.messages" in found and "numpy" in found


def test_every_package_is_in_the_layer_table():
    layers = {_layer(p) for p in SOURCES} - {"eagle_tuner"}
    assert layers <= set(LAYERS), f"not in LAYERS: {sorted(layers - set(LAYERS))}"


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(PKG)))
def test_imports_point_down_the_layers(path):
    layer = _layer(path)
    if layer == "eagle_tuner":
        return
    allowed = LAYERS[layer] | {layer}
    shim = SHIMS.get(str(path.relative_to(PKG)))
    bad = []
    for line, name in _imports(path):
        target = _target(name)
        if target is None:
            if layer in NO_UI_OR_NETWORK and name.split(".")[0] in ("viser", "zenoh"):
                bad.append(f"line {line}: {name} (no viser or zenoh in {layer})")
            continue
        if target not in allowed and target != shim:
            bad.append(f"line {line}: {name} ({layer} may import {sorted(allowed)})")
    assert not bad, f"{path.relative_to(PKG)}: " + "; ".join(bad)


def test_importing_the_lower_layers_loads_neither_viser_nor_zenoh():
    mods = [
        f"eagle_tuner.{p.relative_to(PKG).with_suffix('').as_posix().replace('/', '.')}".removesuffix(
            ".__init__"
        )
        for p in SOURCES
        if _layer(p) in NO_UI_OR_NETWORK
    ]
    code = (
        "import importlib, sys\n"
        f"for m in {mods!r}: importlib.import_module(m)\n"
        "print(sorted(m for m in ('viser', 'zenoh') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300
    )
    assert out.stdout.strip() == "[]"


#: The marker a function-level import carries (docs/architecture.md, "Imports and start-up").
LAZY = "# lazy:"


def _function_imports(path: Path):
    """(line, import statement node) of every import inside a function of the file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    seen = set()
    for fn in ast.walk(tree):
        if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
            for node in ast.walk(fn):
                if isinstance(node, ast.Import | ast.ImportFrom) and node.lineno not in seen:
                    seen.add(node.lineno)
                    yield node.lineno, node


def _says_why(lines: list[str], import_lines: set[int], line: int) -> bool:
    """A `# lazy:` comment on the import's line, or above it over a run of imports and comments.

    One comment may so cover a block of imports that share its reason, and may go on over
    several comment lines.
    """
    if LAZY in lines[line - 1]:
        return True
    i = line - 1  # 1-based: the line above
    while i >= 1:
        text = lines[i - 1].strip()
        if text.startswith("#"):
            if text.startswith(LAZY):
                return True
        elif i not in import_lines:
            return False
        i -= 1
    return False


def _lazy_offences(path: Path) -> list[str]:
    lines = path.read_text().splitlines()
    found = list(_function_imports(path))
    import_lines = {n for _, node in found for n in range(node.lineno, (node.end_lineno or node.lineno) + 1)}
    return [
        f"line {line}: {lines[line - 1].strip()}"
        for line, _ in found
        if not _says_why(lines, import_lines, line)
    ]


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(PKG)))
def test_a_function_level_import_says_why_it_is_not_at_module_level(path):
    """Imports go at module level; one inside a function carries ``# lazy: <measured reason>``."""
    bad = _lazy_offences(path)
    assert not bad, f"{path.relative_to(PKG)}: function-level import without a `{LAZY}` reason: " + "; ".join(
        bad
    )


def test_the_lazy_rule_sees_a_bare_import_and_accepts_a_commented_block(tmp_path):
    src = tmp_path / "m.py"
    src.write_text(
        "def f():\n"
        "    # lazy: numpy costs 0.1 s (measured)\n"
        "    #   and so on\n"
        "    import numpy\n"
        "    from os import (\n"
        "        path,\n"
        "    )\n"
        "    import json  # lazy: a reason\n"
        "\n"
        "def g():\n"
        "    x = 1\n"
        "    import sys\n"
    )
    assert _lazy_offences(src) == ["line 12: import sys"]


#: Packages that are library code: they log (logging.getLogger(__name__)) or return, never print.
LIBRARY = sorted(set(LAYERS) - {"cli", "__main__"})


def _prints(path: Path) -> list[int]:
    tree = ast.parse(path.read_text(), filename=str(path))
    return [
        node.lineno
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "print"
    ]


@pytest.mark.parametrize(
    "path", [p for p in SOURCES if _layer(p) in LIBRARY], ids=lambda p: str(p.relative_to(PKG))
)
def test_library_code_does_not_print(path):
    lines = _prints(path)
    assert not lines, f"{path.relative_to(PKG)}: print() at lines {lines} (library code logs or returns)"


def _loaded_after(code: str, watch: tuple[str, ...]) -> list[str]:
    """Which of `watch` a fresh interpreter has loaded after running `code`."""
    probe = f"import sys\n{code}\nprint(sorted(m for m in {watch!r} if m in sys.modules))"
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=300
    )
    return ast.literal_eval(out.stdout.strip())  # a printed list of module names


def test_the_help_loads_none_of_what_the_cli_defers():
    """`eagle-tuner --help` builds every subcommand's parser: the cli's `# lazy:` imports keep it
    from loading scipy, numba, viser, matplotlib and the layers built on them."""
    watch = ("scipy", "numba", "viser", "matplotlib", "eagle_tuner.sim", "eagle_tuner.core.design")
    assert _loaded_after("from eagle_tuner.cli import build_parser; build_parser()", watch) == []


def test_the_app_server_module_loads_no_simulator():
    """The page is served before the simulator loads (app/warmup.py): importing app.server, as
    `eagle-tuner app` does before it binds, loads neither eagle_tuner.sim nor numba."""
    assert _loaded_after("import eagle_tuner.app.server", ("numba", "eagle_tuner.sim")) == []


#: A pointer into a tracker the reader does not have ("issue N item M"): a comment says why instead.
TRACKER = re.compile(r"\b(issue|item)s? \d", re.IGNORECASE)


@pytest.mark.parametrize("root", ["eagle_tuner", "tests", "benchmarks"])
def test_no_comment_points_at_a_tracker(root):
    base = PKG.parent / root
    found = [
        f"{p.relative_to(PKG.parent)}:{i}: {line.strip()}"
        for p in sorted(base.rglob("*.py"))
        for i, line in enumerate(p.read_text().splitlines(), 1)
        if TRACKER.search(line)
    ]
    assert not found, "say why, not which ticket: " + "; ".join(found)


def test_the_links_lazy_exports_are_the_names_mypy_sees():
    """link/__init__ exports lazily (start-up) and imports the same names under TYPE_CHECKING (so
    mypy types them); the two lists are one: each name from the module that serves it, and __all__."""
    import eagle_tuner.link as link

    tree = ast.parse((PKG / "link" / "__init__.py").read_text())
    typed: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ast.unparse(node.test) == "TYPE_CHECKING":
            for imp in node.body:
                assert isinstance(imp, ast.ImportFrom) and imp.level == 1 and imp.module
                typed.update({a.name: imp.module for a in imp.names})
    assert typed == link._EXPORTS
    assert sorted(link.__all__) == sorted(link._EXPORTS)
    for name, module in link._EXPORTS.items():
        assert getattr(link, name) is getattr(importlib.import_module(f"eagle_tuner.link.{module}"), name)
