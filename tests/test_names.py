"""Distinct names for distinct things: a public class name, and each name below, is defined once.

Read from the source (ast). Found: two `Airframe`s (the parameters' dataclass and the link's
interface), two `Verdict`s, two `WhatIf`s, two `warm_up`s, two `default_path`s, two `COMMANDS` and
two `FieldError`s (the core's error base and the page's record of a refused edit), each pair with
different meanings, so a reader (and go-to-definition) could not tell which one was meant.
"""

import ast
from collections import defaultdict
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "eagle_tuner"

#: Names that once meant two things; each must be defined by one module only.
ONCE = ("Airframe", "Verdict", "WhatIf", "warm_up", "default_path", "COMMANDS", "FieldError")
#: Public class names still defined twice, with why that is tolerated.
TOLERATED = {
    # review.compare's flight of a comparison and link.registry's live session: never imported
    # together, each spelled with its module (compare.Entry, registry.Entry) where used.
    "Entry",
}


def _top_level_names() -> dict[str, list[tuple[str, str]]]:
    """name -> [(module, kind)] of every top-level class, function and assignment."""
    out: dict[str, list[tuple[str, str]]] = defaultdict(list)
    for path in sorted(PKG.rglob("*.py")):
        module = ".".join(path.relative_to(PKG.parent).with_suffix("").parts)
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.ClassDef):
                out[node.name].append((module, "class"))
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                out[node.name].append((module, "def"))
            elif isinstance(node, (ast.Assign, ast.AnnAssign)):
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                for t in targets:
                    if isinstance(t, ast.Name):
                        out[t.id].append((module, "assign"))
    return out


def test_each_of_the_once_ambiguous_names_is_defined_by_one_module():
    names = _top_level_names()
    for name in ONCE:
        modules = {m for m, _ in names.get(name, [])}
        assert len(modules) <= 1, f"{name} is defined in {sorted(modules)}: one name, one meaning"
    assert {m for m, _ in names["Airframe"]} == {"eagle_tuner.link.airframe"}
    assert {m for m, _ in names["AirframeParams"]} == {"eagle_tuner.core.params"}


def test_public_class_names_are_unique_across_the_package():
    names = _top_level_names()
    twice = {
        n: sorted(m for m, k in defs if k == "class")
        for n, defs in names.items()
        if not n.startswith("_") and len({m for m, k in defs if k == "class"}) > 1
    }
    assert set(twice) <= TOLERATED, twice
