"""The drafts file (app/drafts.py): a tab's unsaved tuning kept on disk across a restart of the app.

Real files in a temporary folder; what a restart does is a second DraftStore on the same file."""

from __future__ import annotations

import json
import logging
import time

import pytest

from eagle_tuner.app import drafts
from eagle_tuner.app.drafts import Draft, DraftStore
from eagle_tuner.core import presets

S = drafts.session_key("a-browser-session-cookie")  # what the store binds a tab's draft to


def _draft(q_roll: float = 500.0, responsiveness: float = 2.0) -> Draft:
    loaded = presets.load("eagle-2018")
    current = loaded.with_value("control.Q[0]", q_roll).with_value("motor.tau", 0.041)
    return Draft(loaded, current, responsiveness)


def test_a_draft_comes_back_from_the_file_exactly(tmp_path):
    path = tmp_path / "drafts.json"
    store = DraftStore(path=path)
    a = store.issue(S, _draft())
    store.close()
    again = DraftStore(path=path)
    try:
        got = again.get(a, S)
        assert got is not None and got.from_file
        assert presets.dumps(got.current) == presets.dumps(_draft().current)  # every value, exactly
        assert presets.dumps(got.loaded) == presets.dumps(_draft().loaded)
        assert got.current.get("control.Q[0]") == 500.0 and got.current.get("motor.tau") == 0.041
        assert got.responsiveness == 2.0 and again.get("0" * 32, S) is None
        assert again.get(a, drafts.session_key("another browser")) is None  # bound to its session
    finally:
        again.close()


def test_a_change_reaches_the_file_without_a_stop(tmp_path):
    # A crash of the app (no close()) loses at most the last WRITE_DELAY_S of changes.
    path = tmp_path / "drafts.json"
    store = DraftStore(path=path)
    try:
        a = store.issue(S, _draft(q_roll=321.0))
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and not (path.exists() and a in path.read_text()):
            time.sleep(0.05)
        data = json.loads(path.read_text(encoding="utf-8"))
        assert data["format"] == drafts.FORMAT and [d["id"] for d in data["drafts"]] == [a]
        assert data["drafts"][0]["session"] == S and "a-browser-session-cookie" not in path.read_text()
        assert presets.loads(data["drafts"][0]["current"]).get("control.Q[0]") == 321.0
    finally:
        store.close()


def test_an_unreadable_file_is_kept_aside_and_the_app_starts_without_drafts(tmp_path, caplog):
    path = tmp_path / "drafts.json"
    path.write_text("{ not json", encoding="utf-8")
    with caplog.at_level(logging.WARNING, logger="eagle_tuner.app.drafts"):
        store = DraftStore(path=path)
    try:
        assert len(store) == 0
        aside = list(tmp_path.glob("drafts.json.unreadable-*"))
        assert len(aside) == 1 and aside[0].read_text(encoding="utf-8") == "{ not json"  # nothing lost
        assert "cannot read it" in caplog.text and str(aside[0].name) in caplog.text
        a = store.issue(S, _draft())
    finally:
        store.close()
    assert json.loads(path.read_text(encoding="utf-8"))["drafts"][0]["id"] == a


@pytest.mark.parametrize(
    "entry, field",
    [
        ({"id": "", "saved": 0.0}, "drafts[1].id"),
        ({"id": "tab-chosen-by-a-page"}, "drafts[1].id"),
        ({"id": "1" * 32, "session": None}, "drafts[1].session"),  # written before sessions
        ({"id": "1" * 32, "saved": "yesterday"}, "drafts[1].saved"),
        ({"id": "1" * 32, "responsiveness": -1.0}, "drafts[1].responsiveness"),
        ({"id": "1" * 32, "current": 7}, "drafts[1].current"),
        ({"id": "1" * 32, "current": "[motor]\ntau = -1.0\n"}, "motor.tau"),
    ],
)
def test_an_entry_that_no_longer_loads_is_skipped_naming_its_field(tmp_path, caplog, entry, field):
    path = tmp_path / "drafts.json"
    store = DraftStore(path=path)
    good = store.issue(S, _draft())
    store.close()
    data = json.loads(path.read_text(encoding="utf-8"))
    bad = {**data["drafts"][0], **entry}
    data["drafts"].append(bad)
    path.write_text(json.dumps(data), encoding="utf-8")
    with caplog.at_level(logging.WARNING, logger="eagle_tuner.app.drafts"):
        again = DraftStore(path=path)
    again.close()  # writes the file again without the bad entry
    assert again.get(good, S) is not None
    assert "drafts[1] skipped" in caplog.text and field in caplog.text
    assert [d["id"] for d in json.loads(path.read_text(encoding="utf-8"))["drafts"]] == [good]


def test_drafts_older_than_the_limit_are_not_loaded(tmp_path):
    path = tmp_path / "drafts.json"
    store = DraftStore(path=path)
    old, new = store.issue(S, _draft()), store.issue(S, _draft())
    store.close()
    data = json.loads(path.read_text(encoding="utf-8"))
    data["drafts"][0]["saved"] = time.time() - drafts.MAX_AGE_S - 60.0
    path.write_text(json.dumps(data), encoding="utf-8")
    again = DraftStore(path=path)
    again.close()
    assert again.get(old, S) is None and again.get(new, S) is not None


def test_a_file_that_cannot_be_written_keeps_the_drafts_in_memory(tmp_path, caplog):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("", encoding="utf-8")
    store = DraftStore(path=blocker / "drafts.json")  # its folder is a file: every write fails
    with caplog.at_level(logging.ERROR, logger="eagle_tuner.app.drafts"):
        a = store.issue(S, _draft())
        store.close()
    assert store.get(a, S) is not None and "write failed" in caplog.text


def test_the_default_file_is_one_per_port_under_the_drafts_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("EAGLE_TUNER_DRAFTS", str(tmp_path))
    assert drafts.default_drafts_path(8080) == tmp_path / "app-8080.json"
    assert drafts.default_drafts_path(8081) != drafts.default_drafts_path(8080)
