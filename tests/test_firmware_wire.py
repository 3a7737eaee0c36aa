"""The serial protocol's bytes in Python (firmware/wire.py), against published test vectors and
against the C sources' own statement of the layouts; and the receiver's promises: bounded, and
resynchronising after garbage. (The C receiver is held to the same by tests/c/fc_fuzz.c; the two
talking to each other by tests/test_firmware_link.py.)"""

from __future__ import annotations

import hashlib
import os
import re
import struct
from dataclasses import replace

import numpy as np
import pytest

from eagle_tuner.core import gainset, presets
from eagle_tuner.firmware import FirmwareConfig, FirmwareError, config_header, wire
from eagle_tuner.firmware.build import SOURCE_DIR


def _controller():
    p = presets.load("eagle-2018")
    gs = gainset.build(p.design(), preset=p.meta.name)
    return gainset.validate(gs, gainset.VehicleRules(model=gainset.VehicleModel.from_params(p.params, 238.0)))


def test_crc16_is_ccitt_false_and_cobs_matches_the_published_examples():
    assert wire.crc16(b"123456789") == 0x29B1  # the CRC-16/CCITT-FALSE check value
    examples = {  # Cheshire & Baker, and the usual table of COBS examples
        b"\x00": b"\x01\x01",
        b"\x00\x00": b"\x01\x01\x01",
        b"\x11\x22\x00\x33": b"\x03\x11\x22\x02\x33",
        b"\x11\x22\x33\x44": b"\x05\x11\x22\x33\x44",
        b"\x11\x00\x00\x00": b"\x02\x11\x01\x01\x01",
        bytes(range(1, 255)): b"\xff" + bytes(range(1, 255)) + b"\x01",
    }
    for raw, enc in examples.items():
        assert wire.cobs_encode(raw) == enc, raw
        assert wire.cobs_decode(enc) == raw
    for n in range(0, 700, 13):
        data = os.urandom(n)
        enc = wire.cobs_encode(data)
        assert b"\0" not in enc and len(enc) <= n + n // 254 + 1 and wire.cobs_decode(enc) == data
    with pytest.raises(wire.WireError):
        wire.cobs_decode(b"\x05\x11")  # a code byte pointing beyond the frame


def test_the_layouts_are_the_c_sources():
    h = (SOURCE_DIR / "eagle_fc.h").read_text() + (SOURCE_DIR / "eagle_link.h").read_text()
    defs = dict(re.findall(r"#define (EAGLE_\w+) (\d+)\b", h))
    assert int(defs["EAGLE_BLOB_SIZE"]) == wire.BLOB_SIZE
    assert int(defs["EAGLE_FRAME_MAX"]) == wire.FRAME_MAX and int(defs["EAGLE_CHUNK_MAX"]) == wire.CHUNK_MAX
    blob = wire.gain_bytes(_controller())
    c = _controller()
    offsets = {"EAGLE_BLOB_FS": 8, "EAGLE_BLOB_ZID": 16, "EAGLE_BLOB_AD": 24}
    for name, off in offsets.items():
        assert int(defs[name]) == off
    # every matrix where eagle_fc.h says it is (Ad + 8 * 81, ...), in the order it says
    at = 24
    for key, n in (("Ad", 81), ("Bd", 27), ("Cd", 54), ("K", 27), ("L", 54), ("u_max", 3)):
        got = np.frombuffer(blob[at : at + 8 * n], dtype="<f8")
        assert np.array_equal(got, np.asarray(getattr(c, key)).reshape(-1)), key
        at += 8 * n
    assert at == len(blob) == wire.BLOB_SIZE
    assert blob[:8] == bytes([1, 9, 3, 6, 1, 0, 0, 0]) and blob[16:24] == bytes.fromhex(c.id)
    assert struct.unpack_from("<d", blob, 8)[0] == 238.0
    enums = dict(re.findall(r"EAGLE_MSG_(\w+) = (0x[0-9a-f]+)", h))
    for name, value in enums.items():
        assert getattr(wire.Msg, name) == int(value, 16), name
    codes = dict(re.findall(r"EAGLE_REJ_(\w+) = (\d+)", h))
    assert {int(v): k.lower() for k, v in codes.items()} == {k: v for k, v in wire.CODES.items() if k <= 11}
    assert wire.STATE_FRAME_BYTES == 101
    assert wire.wire_id(blob) == hashlib.sha256(blob).hexdigest()[:16]


def test_the_deframer_resynchronises_and_is_bounded():
    d = wire.Deframer()
    good = [wire.frame(wire.Msg.STATE, bytes(95)), wire.frame(wire.Msg.CHUNK_ACK, b"\x01\x00\x00\x00")]
    rng = np.random.default_rng(3)
    stream = b""
    for i in range(200):
        stream += rng.integers(0, 256, int(rng.integers(0, 40)), dtype=np.uint8).tobytes()  # garbage
        f = bytearray(good[i % 2])
        if i % 7 == 3:
            f[int(rng.integers(0, len(f) - 1))] ^= 0x10  # a bit flipped: only this frame lost
        stream += b"\0" + bytes(f)
    stream += bytes(rng.integers(1, 256, 5000, dtype=np.uint8))  # a long run without a delimiter
    stream += b"\0" + good[0]
    got = []
    for i in range(0, len(stream), 37):  # arbitrary splits of the input
        got += list(d.feed(stream[i : i + 37]))
        assert len(d._buf) <= wire.ENCODED_MAX  # never more than one frame's worth held
    intact = [m for m in got if m[0] in (wire.Msg.STATE, wire.Msg.CHUNK_ACK)]
    assert len(intact) >= 200 - 200 // 7 - 3 and d.overflows >= 1 and d.crc_errors + d.cobs_errors > 0
    assert got[-1] == (wire.Msg.STATE, 1, bytes(95))  # the stream after the long run is read again


def test_parse_refuses_what_is_not_a_message_of_the_controller():
    state = bytearray(95)
    struct.pack_into("<Id4f", state, 0, 7, 7 / 238.0, 1.0, 0.0, 0.0, 0.0)
    state[88] = 1 | 2
    st = wire.parse(wire.Msg.STATE, 1, bytes(state))
    assert st.seq == 7 and st.armed and st.saturated and not st.sensor_fault and st.q == (1.0, 0.0, 0.0, 0.0)
    for t, v, p in ((wire.Msg.STATE, 2, bytes(95)), (wire.Msg.STATE, 1, bytes(94)), (0x99, 1, b""),
                    (wire.Msg.HELLO, 1, b"")):  # fmt: skip
        with pytest.raises(wire.WireError):
            wire.parse(t, v, p)


@pytest.mark.parametrize("code", range(1, 12))
def test_every_reject_reason_names_the_flight_controller_and_its_figure(code):
    r = wire.Result(
        token=1, applied=False, code=wire.CODES[code], detail=0, value=1.0234, wire_id="00" * 8,
        gains_id="11" * 8, previous_id="22" * 8, retry_after_s=0.005,
    )  # fmt: skip
    text = wire.reject_reason(r)
    assert "flight controller" in text or "fs =" in text, text
    if wire.CODES[code] in ("unstable", "observer_unstable"):
        assert "1.023400" in text


def test_a_configuration_the_vehicle_would_refuse_is_not_built():
    p = presets.load("eagle-2018")
    gs = gainset.build(p.design(), preset=p.meta.name)
    cfg = FirmwareConfig.from_params(p.params, gs)
    text = config_header(cfg)
    assert text.count(repr(float(cfg.model.Ad[0, 3]))) >= 1 and '"' + gs["id"] + '"' in text
    with pytest.raises(FirmwareError, match="initial"):
        FirmwareConfig.from_params(p.params, gs, k_limit=1.0)  # |K| reaches 3.6
    other = presets.load("eagle-2018").with_value("airframe.Ixx", 0.04)
    with pytest.raises(FirmwareError, match="model"):  # a set designed for another airframe
        FirmwareConfig.from_params(other.params, gs)
    with pytest.raises(FirmwareError, match="policy"):
        replace(cfg, policy="sometimes")
