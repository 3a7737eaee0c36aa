"""The push history's bookkeeping (app/push_history.py): order, attribution, re-push, first seen."""

from eagle_tuner.app.push_history import ELSEWHERE, FIRST_SEEN, PushHistory


def _gs(i: str, preset: str = "p", author: str = "a") -> dict:
    return {"id": i, "preset": preset, "author": author}


def test_attribution_order_and_repeats():
    clock = iter(range(100))
    h = PushHistory(clock=lambda: float(next(clock)))
    assert h.seed("v", _gs("A")) and not h.seed("v", _gs("B"))  # a seed only starts a history
    h.expect("v", _gs("B"), "tab 1")
    assert h.observe("v", _gs("B", author="me"))
    assert not h.observe("v", _gs("B"))  # the same set announced again: no new entry
    h.done("v", _gs("B"))
    assert h.observe("v", _gs("C"))  # nobody here pushed C
    h.expect("v", _gs("B"), "tab 2 (re-push)")
    assert h.observe("v", _gs("B"))
    got = [(e.id, e.by, e.since) for e in h.entries("v")]
    assert got == [
        ("A", FIRST_SEEN, 0.0),
        ("B", "tab 1", 1.0),
        ("C", ELSEWHERE, 2.0),
        ("B", "tab 2 (re-push)", 3.0),
    ]
    assert h.entries("v")[1].author == "me" and h.entries("other") == []


def test_a_failed_push_leaves_no_attribution_and_bad_input_changes_nothing():
    h = PushHistory(limit=3)
    h.observe("v", _gs("A"))
    h.expect("v", _gs("B"), "tab 1")
    h.done("v", _gs("B"))  # rejected: B was never active
    assert not h.observe("v", None) and not h.observe("v", {"id": 5})
    h.observe("v", _gs("B"))  # later made active by someone else
    assert h.entries("v")[-1].by == ELSEWHERE
    for i in "CDE":
        h.observe("v", _gs(i))
    assert [e.id for e in h.entries("v")] == ["C", "D", "E"]  # bounded, newest kept


def test_model_updates_attribution_baseline_and_restart():
    from eagle_tuner.app.panels.vehicle_history import history_markdown
    from eagle_tuner.app.push_history import RESTARTED

    clock = iter(range(100))
    h = PushHistory(clock=lambda: float(next(clock)))
    assert not h.observe_model("v", "m0", "airframe", updates=0)  # the first model seen: a baseline
    assert not h.observe_model("v", "m0", "airframe", updates=0) and h.models("v") == []
    h.expect_model("v", "m1", "tab 1", {"airframe": {"Ixx": 0.035}})
    assert h.observe_model("v", "m1", "set_model: tab 1", updates=1)
    h.model_done("v", "m1")
    assert not h.observe_model("v", "m1", "set_model: tab 1")  # the ack after the poll saw it
    assert h.observe_model("v", "m2", "set_model: preset lab/x", updates=2)  # the CLI
    h.expect_model("v", "m3", "tab 1", None)
    h.model_done("v", "m3")  # refused (armed): no attribution left behind
    assert h.observe_model("v", "m0", "airframe", updates=0)  # the vehicle restarted
    got = [(m.previous_id, m.model_id, m.by) for m in h.models("v")]
    assert got == [("m0", "m1", "tab 1"), ("m1", "m2", ELSEWHERE), ("m2", "m0", RESTARTED)]
    assert h.sent_params() == [("m1", {"airframe": {"Ixx": 0.035}})]
    assert not h.observe_model("v", "") and not h.observe_model("v", None)  # type: ignore[arg-type]
    # The page's table: the sets and the model updates in time order.
    h.observe("v", _gs("A"))
    table = history_markdown(h.entries("v"), "A", "tab 1", h.models("v"))
    rows = [r for r in table.splitlines() if r.startswith("| ") and "`" in r]
    assert ["m1" in rows[0] and "tab 1 (this tab)" in rows[0], "lab/x" in rows[1], "`A`" in rows[3]] == [
        True,
        True,
        True,
    ], rows
