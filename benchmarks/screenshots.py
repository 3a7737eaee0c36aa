"""Refresh the tracked screenshots docs/screenshots/{app,vehicle}.png on purpose.

    python benchmarks/screenshots.py

The test suite (and .ci/run) writes its screenshots to a temporary folder and never rewrites the
tracked ones. This runs the browser journey that takes them
(tests/test_app_browser.py::test_tune_push_and_watch_telemetry, real headless Chromium) with
EAGLE_TUNER_SCREENSHOTS pointing at docs/screenshots, so the pictures show what the test checked.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SHOTS = ROOT / "docs" / "screenshots"


def main() -> int:
    SHOTS.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, EAGLE_TUNER_SCREENSHOTS=str(SHOTS))
    test = "tests/test_app_browser.py::test_tune_push_and_watch_telemetry"
    rc = subprocess.call(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", test], cwd=ROOT, env=env
    )
    if rc == 0:
        for name in ("app.png", "vehicle.png"):
            print(f"wrote {SHOTS / name}")
    return rc


if __name__ == "__main__":
    sys.exit(main())
