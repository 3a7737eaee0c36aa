"""GainSet schema, canonical id and every validation rule of docs/protocol.md."""

import copy
import hashlib
import json

import numpy as np
import pytest

from eagle_tuner.core import gainset
from eagle_tuner.core.gainset import Rejected, VehicleRules, validate
from eagle_tuner.core.presets import load


@pytest.fixture(scope="module")
def gs():
    return gainset.build(load("eagle-2018").design(), preset="eagle-2018", author="group-3")


def _reid(g):
    g["id"] = gainset.gainset_id(g)
    return g


def test_schema_shapes_and_id(gs):
    assert gs["schema"] == "eagle.gains/1"
    assert gs["state"] == ["q1", "q2", "q3", "wx", "wy", "wz", "nx", "ny", "nz"]
    shapes = {k: np.array(gs[k]).shape for k in ("Ad", "Bd", "Cd", "K", "L")}
    assert shapes == {"Ad": (9, 9), "Bd": (9, 3), "Cd": (6, 9), "K": (3, 9), "L": (9, 6)}
    body = {k: v for k, v in gs.items() if k not in ("id", "created", "author")}
    canon = json.dumps(body, sort_keys=True, separators=(",", ":"))
    assert gs["id"] == hashlib.sha256(canon.encode()).hexdigest()[:16]
    # JSON round trip keeps the id valid; created/author do not enter it; a changed number does
    again = json.loads(json.dumps(gs))
    again["author"], again["created"] = "someone-else", "2030-01-01T00:00:00Z"
    assert gainset.gainset_id(again) == gs["id"]
    again["K"][0][0] += 1e-12
    assert gainset.gainset_id(again) != gs["id"]


def test_same_design_same_id():
    a = gainset.build(load("eagle-2018").design(), preset="eagle-2018", created="2026-01-01T00:00:00Z")
    b = gainset.build(load("eagle-2018").design(), preset="eagle-2018", created="2027-01-01T00:00:00Z")
    assert a["id"] == b["id"]


def test_valid_set_gives_a_controller(gs):
    c = validate(json.loads(json.dumps(gs)), VehicleRules())
    assert c.id == gs["id"] and c.observer == "predictor"
    np.testing.assert_array_equal(c.K, np.array(gs["K"]))


def _expect(g, code, rules=None):
    rules = rules if rules is not None else VehicleRules()
    with pytest.raises(Rejected) as e:
        validate(g, rules)
    assert e.value.code == code, e.value
    assert e.value.reason
    return e.value


def test_schema_errors(gs):
    _expect("not an object", "schema")
    _expect([1, 2], "schema")
    g = copy.deepcopy(gs)
    g["schema"] = "eagle.gains/2"
    _expect(g, "schema")
    g = copy.deepcopy(gs)
    del g["K"]
    _expect(g, "schema")
    g = copy.deepcopy(gs)
    g["observer"] = "luenberger"
    _expect(_reid(g), "schema")
    g = copy.deepcopy(gs)
    g["id"] = "XYZ"
    _expect(g, "schema")
    g = copy.deepcopy(gs)
    g["fs"] = "238"
    _expect(_reid(g), "schema")
    g = copy.deepcopy(gs)
    g["state"] = ["a"]
    _expect(_reid(g), "schema")


def test_shape_errors(gs):
    g = copy.deepcopy(gs)
    g["K"] = g["K"][:2]
    _expect(_reid(g), "shape")
    g = copy.deepcopy(gs)
    g["L"][0] = g["L"][0][:5]
    _expect(_reid(g), "shape")
    g = copy.deepcopy(gs)
    g["Ad"] = "matrix"
    _expect(_reid(g), "shape")
    g = copy.deepcopy(gs)
    g["K"][0][0] = "1"
    _expect(_reid(g), "shape")
    g = copy.deepcopy(gs)
    g["u_max"] = [0.1, 0.1]
    _expect(_reid(g), "shape")


def test_non_finite(gs):
    # NaN cannot be in canonical JSON; a vehicle parses it from Python's json (which accepts NaN)
    g = json.loads(json.dumps(gs).replace(str(gs["K"][0][0]), "NaN", 1))
    _expect(g, "non_finite")
    g = copy.deepcopy(gs)
    g["L"][3][1] = float("inf")
    _expect(g, "non_finite")


def test_integrity(gs):
    g = copy.deepcopy(gs)
    g["K"][0][0] *= 1.01
    _expect(g, "integrity")
    g = copy.deepcopy(gs)
    g["id"] = "0" * 16
    _expect(g, "integrity")


def test_rate(gs):
    _expect(copy.deepcopy(gs), "rate", VehicleRules(fs=500.0))


def test_limit(gs):
    _expect(copy.deepcopy(gs), "limit", VehicleRules(k_limit=1.0))


def test_unstable(gs):
    g = copy.deepcopy(gs)
    g["K"] = (-np.array(g["K"])).tolist()  # positive feedback
    _expect(_reid(g), "unstable")


def test_observer_unstable(gs):
    g = copy.deepcopy(gs)
    g["L"] = (np.array(g["L"]) * 200).tolist()
    _expect(_reid(g), "observer_unstable")


def test_armed_policy(gs):
    _expect(copy.deepcopy(gs), "armed", VehicleRules(armed=True, policy="disarmed_only"))
    _expect(copy.deepcopy(gs), "armed", VehicleRules(armed=True, policy="in_flight"))  # set does not allow
    g = _reid(dict(copy.deepcopy(gs), allow_in_flight=True))
    _expect(g, "armed", VehicleRules(armed=True, policy="disarmed_only"))
    assert validate(g, VehicleRules(armed=True, policy="in_flight")).allow_in_flight
    assert validate(copy.deepcopy(gs), VehicleRules(armed=False)).id == gs["id"]


# -- the vehicle judges a set on its own model, u_max within its physical limit, sane text


@pytest.fixture(scope="module")
def own_model():
    p = load("eagle-2018")
    return gainset.VehicleModel.from_params(p.params, p.control.fs)


def test_forged_model_is_refused_on_the_vehicles_own_model(gs, own_model):
    """The attack: Ad = 0.99 Ad, Bd = 0, K = -K_good passes on its own matrices."""
    g = copy.deepcopy(gs)
    g["Ad"] = (0.99 * np.array(g["Ad"])).tolist()
    g["Bd"] = np.zeros((9, 3)).tolist()
    g["K"] = (-np.array(g["K"])).tolist()
    g = _reid(g)
    validate(copy.deepcopy(g))  # judged on the set's own model (a tuner's preview) it looks fine
    r = _expect(g, "model", VehicleRules(model=own_model))
    assert "Ad" in r.reason or "Bd" in r.reason


def test_big_gains_are_judged_on_the_vehicles_model(gs, own_model):
    g = copy.deepcopy(gs)
    rng = np.random.default_rng(1)
    g["K"] = (999.0 * rng.choice([-1.0, 1.0], size=(3, 9))).tolist()  # under k_limit 1000
    _expect(_reid(g), "unstable", VehicleRules(model=own_model))


def test_model_tolerance_and_the_controller_carries_the_vehicles_matrices(gs, own_model):
    g = copy.deepcopy(gs)
    Ad = np.array(g["Ad"])
    g["Ad"] = (Ad * (1 + 1e-9)).tolist()  # another implementation's rounding: accepted
    c = validate(_reid(g), VehicleRules(model=own_model))
    assert np.array_equal(c.Ad, own_model.Ad)  # what flies is what was checked
    g["Ad"] = (Ad * (1 + 1e-5)).tolist()  # beyond MODEL_TOL = 1e-6
    _expect(_reid(g), "model", VehicleRules(model=own_model))


def test_u_max_beyond_the_physical_limit(gs):
    for bad in ([1e300, 0.2, 0.1], [0.2, 1.5, 0.1]):
        r = _expect(_reid(dict(copy.deepcopy(gs), u_max=bad)), "limit")
        assert "physical limit" in r.reason
    assert validate(_reid(dict(copy.deepcopy(gs), u_max=[1.0, 0.01, 0.5]))).u_max[1] == 0.01


@pytest.mark.parametrize(
    "key, value",
    [
        ("author", "\ud800"),
        ("preset", "\ud800"),
        ("created", "\udfff"),
        ("author", "x" * 201),
        ("preset", "a\nb"),
        ("author", "bell\x07"),
        ("author", 42),
        ("provenance", {"note": "\ud800"}),
        ("provenance", {"\ud800": 1}),
        ("provenance", {"note": "y" * 5000}),
    ],
)
def test_strings_that_are_not_sane_text_are_schema_errors(gs, key, value):
    g = copy.deepcopy(gs)
    g[key] = value
    raw = json.dumps(_reid(g))  # ensure_ascii: a lone surrogate travels as the JSON escape "\ud800"
    r = _expect(json.loads(raw), "schema")
    assert r.reason.isascii() and len(r.reason) < 200  # a short line, safe for any encoder


def test_deep_provenance_is_a_schema_error(gs):
    g = copy.deepcopy(gs)
    deep: list = []
    for _ in range(50):
        deep = [deep]
    g["provenance"] = {"x": deep}
    _expect(_reid(g), "schema")


def test_good_text_passes(gs):
    g = _reid(dict(copy.deepcopy(gs), author="Gruppe 3 (Zürich) ✓", preset="eagle-2018"))
    assert validate(g).id == g["id"]


def test_string_entries_and_huge_integers_get_messages_that_say_so(gs):
    g = copy.deepcopy(gs)
    K = [list(r) for r in g["K"]]
    K[1][4] = "1.5"  # numpy would read it as 1.5, so the shape looked right
    r = _expect(_reid(dict(g, K=K)), "shape")
    assert "string" in r.reason and "[3, 9], expected [3, 9]" not in r.reason
    K[1][4] = 10**400  # OverflowError before ("internal error" on the vehicle)
    r = _expect(_reid(dict(g, K=K)), "non_finite")
    assert "K" in r.reason
    _expect(_reid(dict(copy.deepcopy(gs), fs=10**400)), "non_finite")


@pytest.mark.parametrize("name", ["eagle-2018", "aggressive", "first-flight"])
def test_the_vehicle_model_of_parameters_is_the_designs_own_to_the_bit(name):
    # A model id hashes the exact numbers: the tab's model check, the vehicle's own model and a
    # pushed set's Ad, Bd must come from one discretisation, not from two that agree to 1e-15
    p = load(name).with_value("airframe.Ixx", 0.0321)
    d = p.design()
    model = gainset.VehicleModel.from_params(p.params, d.fs)
    assert np.array_equal(model.Ad, d.Ad) and np.array_equal(model.Bd, d.Bd)
    assert gainset.VehicleModel.from_gainset(gainset.build(d, preset=name)).id == model.id


def _bad_text_by_loop(value: str, limit: int, *, multiline: bool):
    """The text rule as one loop over the characters (what `_bad_text` did before its regex pass)."""
    if len(value) > limit:
        return f"{len(value)} characters (at most {limit})"
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        return "not valid UTF-8 text (a lone surrogate)"
    allowed = "\t\n" if multiline else ""
    for c in value:
        if (c < " " and c not in allowed) or "\x7f" <= c <= "\x9f":
            return f"a control character U+{ord(c):04X}"
    return None


def test_the_text_rule_refuses_exactly_what_the_character_loop_refuses():
    """`_bad_text` answers most strings with one compiled search; its verdicts and reasons are the
    loop's, for every character below U+3000, the surrogates, the astral planes and the length bound."""
    from eagle_tuner.core.gainset import _bad_text

    chars = [chr(c) for c in (*range(0x3000), *range(0xD800, 0xE000), 0xFFFD, 0x10000, 0x1F600, 0x10FFFF)]
    strings = [f"ab{c}cd" for c in chars] + [c for c in chars]
    strings += ["", "x" * 200, "x" * 201, "\ud800" * 201, "ok\t\n", "\x7f" + "\ud800", "\ud800\x01", "é\x85"]
    for s in strings:
        for multiline, limit in ((False, 200), (True, 2000)):
            assert _bad_text(s, limit, multiline=multiline) == _bad_text_by_loop(
                s, limit, multiline=multiline
            ), ascii(s)


def test_text_anywhere_in_a_set_is_still_refused(gs):
    """The walk over the set after its exact-type shortcuts: keys, nested values, list items."""
    for where in ("key", "value", "item", "deep"):
        g = copy.deepcopy(gs)
        if where == "key":
            g["provenance"]["bad\x01key"] = 1
        elif where == "value":
            g["provenance"]["note"] = "a\x02b"
        elif where == "item":
            g["provenance"]["notes"] = [1.0, True, None, "x\x7f"]
        else:
            g["provenance"]["a"] = {"b": [{"c": ["\ud800"]}]}
        with pytest.raises(Rejected) as e:
            validate(_reid(g))
        assert e.value.code == "schema", where
    ok = copy.deepcopy(gs)
    ok["provenance"]["note"] = "line one\n\tline two"
    ok["provenance"]["flags"] = [True, None, 1, 2.5, {"k": None}]
    validate(_reid(ok))


def _text_verdict(check, g):
    try:
        check(g, "")
    except Rejected as e:
        return (e.code, e.reason)
    return None


def test_the_quick_text_pass_judges_every_set_as_the_full_walk(gs):
    """`_check_text` first gathers the strings and searches them at once; whatever it passes, the
    walk string by string passes too, and whatever it doubts the walk judges (the same reasons)."""
    import random

    from eagle_tuner.core.gainset import _check_text, _check_text_walk, _texts_sane

    r = random.Random(24)
    pieces = ["ok", "a\tb", "a\nb", "\x01", "\x7f", "\x9f", "\ud800", "é", "x" * 201, "y" * 2001, ""]

    def value(depth):
        k = r.random()
        if depth < 20 and k < 0.3:
            return {r.choice(pieces[:8]): value(depth + 1) for _ in range(r.randint(0, 3))}
        if depth < 20 and k < 0.5:
            return [value(depth + 1) for _ in range(r.randint(0, 3))]
        if k < 0.7:
            return r.choice([1.5, 2, True, None, -0.0])
        return r.choice(pieces)

    sets = [copy.deepcopy(gs)]
    for _ in range(600):
        g = copy.deepcopy(gs)
        g["provenance"] = value(0)
        if r.random() < 0.2:
            g[r.choice(["author", "preset", "created"])] = r.choice([*pieces, 5, None, ["x"]])
        sets.append(g)
    deep = copy.deepcopy(gs)
    node = deep["provenance"] = {}
    for _ in range(15):
        node["n"] = {}
        node = node["n"]
    node["s"] = "at depth 17"
    sets.append(deep)
    passed = 0
    for g in sets:
        quick = _text_verdict(_check_text, g)
        assert quick == _text_verdict(_check_text_walk, g)
        if _texts_sane(g):
            assert quick is None
            passed += 1
    assert passed > 50 and _texts_sane(gs)
    assert _text_verdict(_check_text, deep)[0] == "schema"
