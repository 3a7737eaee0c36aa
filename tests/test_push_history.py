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
