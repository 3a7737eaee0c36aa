"""The layering of docs/architecture.md: the core imports neither viser nor zenoh."""

import ast
import subprocess
import sys
from pathlib import Path

CORE = Path(__file__).resolve().parent.parent / "eagle_tuner" / "core"


def test_core_sources_do_not_import_ui_or_network():
    for path in CORE.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for n in names:
                assert n.split(".")[0] not in ("viser", "zenoh", "eagle_tuner"), f"{path.name} imports {n}"


def test_importing_the_core_loads_neither():
    code = (
        "import sys, eagle_tuner.core.presets, eagle_tuner.core.design, eagle_tuner.core.gainset, "
        "eagle_tuner.core.margins, eagle_tuner.core.export; "
        "print(sorted(m for m in ('viser', 'zenoh') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip() == "[]"
