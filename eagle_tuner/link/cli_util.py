"""Moved to `eagle_tuner.cli.signals` (issue 13 item 5: CLI helpers live in cli/).

Kept ONLY because cli/router.py (h3-lab's, running on 2026-12-15) imports it from here; the lead
points that import at ``..cli.signals`` after merging and deletes this file (the one upward import
tests/test_architecture.py allows, in SHIMS).
"""

from ..cli.signals import stop_on_signals  # noqa: F401

__all__ = ["stop_on_signals"]
