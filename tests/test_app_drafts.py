"""Real headless Chromium, as a student uses the page: a reload keeps the
tab's unsaved tuning and says so; Compare and Reset refer to the loaded file after auto-tune's
"Apply best weights"; a modified design is the user's, Save as is not prefilled with the shipped
preset's author and asks before overwriting; the browser remembers its author; a tab left open while
the app restarts gets its unsaved tuning back from the drafts file."""

from __future__ import annotations

import socket

import pytest
from browser_helpers import chromium_context, dismiss_notices, have_chromium, open_app, wait_for

from eagle_tuner.app._viser_private import element_id
from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.core import presets

pytestmark = [
    pytest.mark.browser,
    pytest.mark.timeout(240),
    pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)"),
]

ROLL = "control.Q[0]"


def free_tcp_port() -> int:
    """A loopback TCP port nobody listens on now (the restart test needs the same port twice)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def app(running_app):
    """The module's app (tests/conftest.py `running_app`)."""
    return running_app


@pytest.fixture(scope="module")
def browser():
    with chromium_context() as ctx:
        yield ctx


def _new_tab(app, known):
    return wait_for(lambda: next((t for t in app.shared.each_tab() if id(t) not in known), None), 20.0)


def _open(app, browser, page=None):
    """A page on the app (or `page` reloaded) and its Tab, once the page has sent its tab id."""
    known = {id(t) for t in app.shared.each_tab()}
    if page is None:
        page = open_app(browser, app.url)
    else:
        page.reload()
        page.get_by_text("spectral radius").filter(visible=True).first.wait_for(timeout=30_000)
        dismiss_notices(page)
    tab = _new_tab(app, known)
    wait_for(lambda: tab.browser_id is not None, 15.0)
    return page, tab


def _box(page, handle):
    uuid = element_id(handle)
    return (
        page.locator(f"label[for='{uuid}']")
        .locator("xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]")
        .locator("input, textarea")
        .first
    )


def _type(page, handle, text: str, commit: str = "Enter") -> None:
    box = _box(page, handle)
    box.click()
    box.press("Control+a")
    box.press_sequentially(text, delay=20)
    box.press(commit)


def test_a_reload_keeps_the_unsaved_tuning_and_says_so(app, browser):
    page, tab = _open(app, browser)
    _type(page, tab.tuning.typed[ROLL], "500")
    wait_for(lambda: tab.session.values()[ROLL] == 500.0, 10.0)
    page.get_by_text("modified from eagle/eagle-2018", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    first_id = tab.browser_id

    page, tab2 = _open(app, browser, page)
    assert tab2 is not tab and tab2.browser_id == first_id
    wait_for(lambda: tab2.session.values()[ROLL] == 500.0, 10.0)
    assert tab2.session.values()["control.Q[1]"] == 500.0
    assert tab2.session.loaded.meta.name == "eagle-2018"  # still "modified from" the file
    page.get_by_text("restored after the reload", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    wait_for(lambda: _box(page, tab2.tuning.typed[ROLL]).input_value() == "500", 10.0)
    # The next edit makes it this session's own: "restored" goes (as found, it stayed for good).
    _type(page, tab2.tuning.typed["control.R[0]"], "3")
    wait_for(lambda: tab2.session.values()["control.R[0]"] == 3.0, 10.0)
    wait_for(lambda: "restored after" not in tab2.tuning.draft.content, 10.0)
    page.get_by_text("modified from eagle/eagle-2018", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    assert page.get_by_text("restored after the reload", exact=False).filter(visible=True).count() == 0
    # A second browser tab is a tab of its own: it starts from the preset.
    other, tab3 = _open(app, browser)
    assert tab3.browser_id != first_id
    assert tab3.session.values()[ROLL] == presets.load("eagle-2018").control.weights.Q[0]
    other.close()
    page.close()


def test_compare_and_reset_refer_to_the_file_after_auto_tune_applies(app, browser):
    page, tab = _open(app, browser)
    file_q = presets.load("eagle-2018").control.weights.Q[0]
    page.get_by_role("tab", name="Auto-tune", exact=True).click()
    panel = tab.panels["Auto-tune"]
    box = page.locator(f"[id='{element_id(panel.max_time)}']")
    box.fill("1")  # a short search
    box.press("Enter")
    wait_for(lambda: panel.max_time.value == 1.0, 10.0)
    page.get_by_role("button", name="Start auto-tune").click()
    wait_for(lambda: panel.result is not None, 60.0)
    page.get_by_role("button", name="Apply best weights").click()
    tuned = float(panel.result.weights.Q[0])
    wait_for(lambda: tab.session.values()[ROLL] == tuned, 10.0)
    assert tuned != file_q

    page.get_by_role("tab", name="Presets", exact=True).click()
    page.get_by_role("button", name="Compare with loaded preset").click()
    # The row names the weight (not "log10") and lists the file's value and the applied one.
    row = page.locator("tr").filter(has_text="control.Q[0]").first
    row.wait_for(timeout=10_000)
    cells = [c.strip() for c in row.locator("td").all_inner_texts()]
    assert cells[0] == "Q q1 roll (control.Q[0])"
    assert float(cells[1]) == pytest.approx(file_q, rel=1e-5)
    assert float(cells[2]) == pytest.approx(tuned, rel=1e-5)
    assert "equals the loaded preset" not in page.locator("body").inner_text()

    page.get_by_role("tab", name="Tune", exact=True).click()
    page.get_by_role("button", name="Reset to loaded preset").click()
    page.get_by_role("dialog").last.get_by_role("button", name="Reset to eagle/eagle-2018").click()
    wait_for(lambda: tab.session.values()[ROLL] == file_q, 10.0)
    assert tab.session.values() == {k: presets.load("eagle-2018").get(k) for k in tab.session.values()}
    page.close()


def test_a_modified_design_is_the_users_and_save_as_asks_before_overwriting(app, browser):
    page, tab = _open(app, browser)
    _type(page, tab.tuning.typed["control.R[0]"], "4")
    wait_for(lambda: tab.session.values()["control.R[0]"] == 4.0, 10.0)
    preset, author = tab.provenance()
    assert preset == "eagle-2018 (modified)" and author == f"tab-{tab.client.client_id}"
    assert tab.panels["Vehicle"].gainset()["author"] != "EAGLE team 2018"

    page.get_by_role("tab", name="Presets", exact=True).click()
    panel = tab.panels["Presets"]
    # Not prefilled with the shipped preset's author and group.
    assert _box(page, panel.author).input_value() == ""
    assert _box(page, panel.group).input_value() == ""
    _type(page, panel.name, "mine", "Tab")
    _type(page, panel.group, "group-3", "Tab")
    _type(page, panel.author, "Ada Lovelace", "Tab")
    wait_for(lambda: panel.author.value == "Ada Lovelace" and panel.group.value == "group-3", 10.0)
    page.get_by_role("button", name="Save preset").click()
    page.get_by_text("Preset saved").filter(visible=True).first.wait_for(timeout=10_000)
    saved = presets.PresetStore(app.shared.options.presets_root, readonly=()).load("group-3/mine")
    assert saved.meta.author == "Ada Lovelace" and saved.control.weights.R[0] == 4.0
    assert tab.provenance() == ("mine", "Ada Lovelace")

    # Saving again under the same name asks first; Cancel keeps the file, Overwrite replaces it.
    page.get_by_role("tab", name="Tune", exact=True).click()
    _type(page, tab.tuning.typed["control.R[0]"], "5")
    wait_for(lambda: tab.session.values()["control.R[0]"] == 5.0, 10.0)
    assert tab.provenance() == ("mine (modified)", "Ada Lovelace")
    page.get_by_role("tab", name="Presets", exact=True).click()
    page.get_by_role("button", name="Save preset").click()
    page.get_by_text("Overwrite group-3/mine?").filter(visible=True).first.wait_for(timeout=10_000)
    page.get_by_role("button", name="Cancel").click()
    store = presets.PresetStore(app.shared.options.presets_root, readonly=())
    assert store.load("group-3/mine").control.weights.R[0] == 4.0
    page.get_by_role("button", name="Save preset").click()
    page.get_by_role("button", name="Overwrite group-3/mine").click()
    page.get_by_text("Preset overwritten").filter(visible=True).first.wait_for(timeout=10_000)
    assert store.load("group-3/mine").control.weights.R[0] == 5.0

    # The browser remembers who it saved as: a new page prefills the author and group.
    page2, tab2 = _open(app, browser)
    panel2 = tab2.panels["Presets"]
    wait_for(lambda: panel2.author.value == "Ada Lovelace" and panel2.group.value == "group-3", 10.0)
    page2.close()
    page.close()


def test_a_tab_left_open_while_the_app_restarts_gets_its_unsaved_tuning_back(browser, tmp_path):
    # As found using it: the page reconnects on its own after a restart of the app, and then showed
    # the preset's values again, silently. With a drafts file the tab's own tuning comes back.
    file = tmp_path / "drafts.json"
    port = free_tcp_port()
    opts = AppOptions(
        port=port,
        connect=(),
        sim_vehicle=False,
        scene_fps=10.0,
        presets_root=str(tmp_path),
        drafts_file=str(file),
    )
    first = start_app(presets.load("eagle-2018"), options=opts)
    try:
        assert first.wait_ready(60.0)
        page, tab = _open(first, browser)
        _type(page, tab.tuning.typed[ROLL], "750")
        wait_for(lambda: tab.session.values()[ROLL] == 750.0, 10.0)
        page.get_by_text("kept if you reload this tab or restart the app", exact=False).filter(
            visible=True
        ).first.wait_for(timeout=10_000)
        tab_id = tab.browser_id
    finally:
        first.stop()
    assert tab_id in file.read_text(encoding="utf-8")  # stop() wrote what was pending
    second = start_app(presets.load("eagle-2018"), options=opts)
    try:
        assert second.wait_ready(60.0)
        # The same page, never reloaded by the test: viser reconnects it to the new app.
        tab2 = wait_for(lambda: next(iter(second.shared.each_tab()), None), 30.0)
        wait_for(lambda: tab2.browser_id == tab_id, 15.0)
        wait_for(lambda: tab2.session.values()[ROLL] == 750.0, 10.0)
        page.get_by_text("restored after the app restarted", exact=False).filter(visible=True).first.wait_for(
            timeout=10_000
        )
        wait_for(lambda: _box(page, tab2.tuning.typed[ROLL]).input_value() == "750", 10.0)
        page.close()
    finally:
        second.stop()
