"""Session-wide test settings: audit logs (link/audit.py) go to a temporary folder, never to the
user's ~/.local/share, also for the processes the tests start (they inherit the environment)."""

import os

import pytest


@pytest.fixture(autouse=True, scope="session")
def _audit_in_a_temporary_folder(tmp_path_factory):
    old = os.environ.get("EAGLE_TUNER_AUDIT")
    os.environ["EAGLE_TUNER_AUDIT"] = str(tmp_path_factory.mktemp("audit"))
    yield
    if old is None:
        os.environ.pop("EAGLE_TUNER_AUDIT", None)
    else:
        os.environ["EAGLE_TUNER_AUDIT"] = old
