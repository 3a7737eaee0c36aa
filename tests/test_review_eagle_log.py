"""review/eagle_log.py: the firmware record's JSON form, written by the import and read by the review."""

from __future__ import annotations

import json
import math

import numpy as np

from eagle_tuner.review import eagle_log


def _records(n: int = 5) -> np.ndarray:
    rng = np.random.default_rng(3)
    rec = np.zeros(n, dtype=eagle_log.RECORD_DTYPE)
    rec["frametime"] = np.arange(n) * 0.029
    rec["motors"] = rng.uniform(0, 1, (n, 4))
    rec["counters"][:, 1] = 2**32 - 1
    rec["tuning"][1] = np.nan
    rec["rc"][2, 3] = -np.inf
    return rec


def test_decode_gives_back_every_word_encode_wrote():
    rec = _records()
    msgs = eagle_log.encode(rec)
    assert len(msgs) == rec.size
    for k, raw in enumerate(msgs):
        obj = eagle_log.decode(raw)
        assert obj["schema"] == eagle_log.SCHEMA and obj["record"] == k
        for name, kind, _ in eagle_log.RECORD_FIELDS:
            want = rec[name][k].tolist()
            got = obj[name]
            if kind == "u":
                assert got == want, name
            else:
                np.testing.assert_array_equal(np.float32(got), np.float32(want), err_msg=name)


def test_non_finite_words_are_strings_on_the_wire_and_floats_when_read():
    rec = _records()
    raw = eagle_log.encode(rec)
    assert json.loads(raw[1])["tuning"] == "NaN" and json.loads(raw[2])["rc"][3] == "-Infinity"
    assert math.isnan(eagle_log.decode(raw[1])["tuning"]) and eagle_log.decode(raw[2])["rc"][3] == -math.inf


def test_a_message_that_is_not_an_object_is_refused():
    for bad in (b"[1, 2]", b"not json"):
        try:
            eagle_log.decode(bad)
        except ValueError:
            continue
        raise AssertionError(f"{bad!r} was accepted")
