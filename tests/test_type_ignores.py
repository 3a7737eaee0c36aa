"""Every ``# type: ignore[code]`` in the package names its error code and says why (docs/architecture.md).

The reason is a comment after the ignore on the same line (``# type: ignore[misc]  # why``), so a
reader sees at the line what mypy cannot follow and whether the ignore can go.
"""

import re
from pathlib import Path

import eagle_tuner

PACKAGE = Path(eagle_tuner.__file__).parent
_IGNORE = re.compile(r"#\s*type:\s*ignore(?P<code>\[[\w,\s-]+\])?(?P<rest>.*)$")


def _ignores():
    for path in sorted(PACKAGE.rglob("*.py")):
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            m = _IGNORE.search(line)
            if m:
                yield f"{path.relative_to(PACKAGE.parent)}:{n}", m


def test_the_check_sees_the_ignores():
    assert any(where.startswith("eagle_tuner/app/text.py:") for where, _ in _ignores())


def test_every_type_ignore_has_a_code_and_a_reason():
    bad = [
        where for where, m in _ignores() if not m.group("code") or not re.match(r"\s+#\s*\w", m.group("rest"))
    ]
    assert not bad, "type: ignore without [code] and '  # reason' after it: " + ", ".join(bad)
