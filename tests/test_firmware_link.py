"""The serial link, end to end on this machine: the C flight controller's host build (its own
process, a real pseudo-terminal), the simulated airframe on its sensor socket, a SerialAirframe on
the companion side, and between them a cable the test can damage (tests/fault_line.py). No Zenoh
here (tests/test_hil.py puts the same on the link).

Checked: INFO and the state stream; an upload applied at a sample boundary with the RESULT carrying
the id the controller computed over the bytes; every forged set refused by the C code with the
protocol's code while the old set keeps flying; a flood of uploads; random bytes and bit flips
both ways; the line cut mid-upload.
"""

from __future__ import annotations

import contextlib
import hashlib
import secrets
import shutil
import threading
import time
from dataclasses import replace

import numpy as np
import pytest
from fault_line import FaultLine

from eagle_tuner.core import gainset, presets
from eagle_tuner.core import quaternion as quat
from eagle_tuner.firmware import wire
from eagle_tuner.link.airframe import FlightControllerUnreachable
from eagle_tuner.link.hil import HilVehicle

pytestmark = [
    pytest.mark.timeout(240),
    pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler (CI installs gcc)"),
]


def wait_for(cond, timeout: float, what: str = "condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(0.01)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("fc-cache")


@contextlib.contextmanager
def bridge(cache, **kw):
    """(HilVehicle prepared: controller, simulator, SerialAirframe; FaultLine between them)."""
    lines: list[FaultLine] = []

    def line(path: str) -> str:
        lines.append(FaultLine(path))
        return lines[-1].path

    hil = HilVehicle("t", line=line, cache=cache, **kw)
    try:
        hil.prepare()
        # prepare() returns once the controller answered; its first state frame may come after
        wait_for(lambda: hil.airframe.state is not None, 10.0, "the first state frame")
        yield hil, lines[0]
    finally:
        hil.close()
        for fl in lines:
            fl.close()


def _own_model():
    p = presets.load("eagle-2018")
    return gainset.VehicleModel.from_params(p.params, 238.0)


def controller(q0: float = 300.0) -> gainset.Controller:
    """A genuine set: eagle-2018 with Q[0] = q0, as the vehicle's own rules accept it."""
    p = presets.load("eagle-2018").with_value("control.Q[0]", q0)
    gs = gainset.build(p.design(), preset="test")
    return gainset.validate(gs, gainset.VehicleRules(model=_own_model()))


def forged(c: gainset.Controller, **changes) -> gainset.Controller:
    return replace(c, id=secrets.token_hex(8), **changes)


def test_info_and_the_state_stream(cache):
    with bridge(cache) as (hil, _):
        a = hil.airframe
        info = a.request_info()
        assert info.fs == 238.0 and info.blob_size == wire.BLOB_SIZE and info.real_bytes == 4
        assert info.model_id == wire.model_id(_own_model())  # the controller's own model, as built
        assert info.gains_id == hil.initial["id"] and info.wire_id == "0" * 16  # the built-in set
        n0 = a.stats["state_frames"]
        wait_for(lambda: a.stats["state_frames"] > n0 + 238, 10.0, "a second of state frames")
        st = a.link_stats()
        assert st["crc_errors"] == 0 and st["lost_frames"] <= 2, st
        s = a.state
        assert s.gains_id == hil.initial["id"] and not s.armed and s.u == (0.0, 0.0, 0.0)
        assert abs(np.linalg.norm(s.q) - 1.0) < 0.05  # the airframe on the ground, measured


def test_an_upload_flies_from_a_sample_boundary_and_the_ack_carries_the_computed_id(cache):
    with bridge(cache) as (hil, _):
        a = hil.airframe
        c = controller(300.0)
        blob = wire.gain_bytes(c)
        seq_before = a.state.seq
        r = a.upload(blob)
        assert r.applied and r.code == "", r
        assert r.wire_id == hashlib.sha256(blob).hexdigest()[:16]  # computed by the C code
        assert r.gains_id == c.id and r.previous_id == hil.initial["id"]
        st = wait_for(lambda: (s := a.state).seq > seq_before and s.gains_id == c.id and s, 5.0, "the new id")
        # Every frame after the swap says the new id: never a mix (the swap is at a sample boundary).
        seen = []
        a.start(lambda s: seen.append(s.gains_id))
        wait_for(lambda: len(seen) > 50, 5.0, "samples")
        assert set(seen) == {c.id}
        assert st.gains_id == c.id
        # The same bytes again: applied, nothing changes (the controller answers "already flying").
        r2 = a.upload(blob)
        assert r2.applied and r2.gains_id == c.id and r2.previous_id == c.id
        assert a.request_info().wire_id == r.wire_id


REFUSALS = {
    # what is forged -> (how, the code the C code must answer)
    "model": (lambda c: forged(c, Ad=c.Ad * 1.01), "model"),
    "forged-model-that-vouches": (
        # Unstable on the controller's model; the forged Ad makes it look stable: refused `model`.
        lambda c: forged(c, K=-c.K, Ad=c.Ad + c.Bd @ (-2 * c.K)),
        "model",
    ),
    "unstable": (lambda c: forged(c, K=-c.K), "unstable"),
    "observer": (lambda c: forged(c, L=-c.L), "observer_unstable"),
    "rate": (lambda c: forged(c, fs=200.0), "rate"),
    "u_max": (lambda c: forged(c, u_max=np.array([1.5, 0.2, 0.1])), "limit"),
    "k_bound": (lambda c: forged(c, K=c.K + np.eye(3, 9) * 5000.0), "limit"),
    "non_finite": (lambda c: forged(c, L=np.where(np.eye(9, 6) > 0, np.nan, c.L)), "non_finite"),
}


def test_every_forged_set_is_refused_by_the_c_code_and_the_old_set_keeps_flying(cache):
    with bridge(cache) as (hil, _):
        a = hil.airframe
        good = controller(300.0)
        base = wire.gain_bytes(good)
        assert a.upload(base).applied
        rejected0 = a.request_info().rejected
        for name, (make, code) in REFUSALS.items():
            c = make(good)
            r = a.upload(wire.gain_bytes(c))
            assert not r.applied and r.code == code, (name, r)
            assert r.gains_id == c.id and r.wire_id == wire.wire_id(wire.gain_bytes(c))
            with pytest.raises(gainset.Rejected) as e:  # the same through the Airframe interface
                a.apply(c)
            assert e.value.code == code and "flight controller" in e.value.reason, (name, e.value)
        # Bytes that are not what was announced, bytes of another version, an unknown observer code.
        r = a.upload(wire.gain_bytes(forged(good, K=good.K * 1.01)), claimed=bytes(8))
        assert r.code == "integrity" and "computed" in wire.reject_reason(r)
        assert a.upload(b"\x02" + base[1:]).code == "schema"
        assert a.upload(base[:4] + b"\x07" + base[5:]).code == "schema"
        # Armed with policy disarmed_only: a genuine set is refused `armed` until disarmed.
        a.arm()
        wait_for(lambda: a.state.armed, 5.0, "armed")
        other = controller(500.0)
        assert a.upload(wire.gain_bytes(other)).code == "armed"
        a.disarm()
        wait_for(lambda: not a.state.armed, 5.0, "disarmed")
        info = a.request_info()
        assert info.rejected >= rejected0 + 2 * len(REFUSALS) + 4
        assert a.state.gains_id == good.id and info.gains_id == good.id  # nothing else ever flew
        assert a.upload(wire.gain_bytes(other)).applied


def test_a_flood_of_uploads_leaves_the_controller_flying_the_last_one_it_applied(cache):
    with bridge(cache) as (hil, _):
        a = hil.airframe
        sets = [controller(200.0 + 10 * i) for i in range(24)]
        results: list[wire.Result] = []
        errors: list[BaseException] = []
        lock = threading.Lock()

        def push(chunk):
            for c in chunk:
                try:
                    r = a.upload(wire.gain_bytes(c), timeout=3.0)
                    with lock:
                        results.append(r)
                except FlightControllerUnreachable as e:
                    errors.append(e)

        threads = [threading.Thread(target=push, args=(sets[i::3],)) for i in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=60)
        assert not errors, errors
        applied = [r for r in results if r.applied]
        assert len(results) == len(sets) and len(applied) >= len(sets) // 2, results
        assert all(r.applied or r.code == "busy" for r in results), results
        last = a.results[-1] if a.results[-1].applied else next(r for r in reversed(a.results) if r.applied)
        seq = a.state.seq
        wait_for(lambda: a.state.seq > seq + 20, 5.0, "the stream after the flood")
        assert a.state.gains_id == last.gains_id
        assert a.link_stats()["crc_errors"] == 0


def test_random_bytes_and_bit_flips_cost_frames_not_sets(cache):
    with bridge(cache) as (hil, line):
        a = hil.airframe
        a.arm()
        a.set_reference(quat.from_rpy(np.radians(5.0), 0.0, 0.0))
        before = a.state.gains_id
        line.flip_p, line.garbage_p = 2e-4, 0.05
        frames0 = a.stats["state_frames"]
        wait_for(lambda: a.stats["state_frames"] > frames0 + 500, 20.0, "frames through the noise")
        st = a.link_stats()
        assert st["crc_errors"] + st["cobs_errors"] > 0, st  # the noise reached the companion
        assert a.state.gains_id == before and a.state.armed
        # An upload through the noise: damaged frames are resent, the set arrives whole or not at all.
        c = controller(350.0)
        a.disarm()
        wait_for(lambda: not a.state.armed, 5.0, "disarmed")
        rng = np.random.default_rng(1)
        line.inject(rng.integers(0, 256, 3000, dtype=np.uint8).tobytes(), towards_fc=True)
        line.inject(bytes(rng.integers(1, 256, 600, dtype=np.uint8)), towards_fc=True)  # no zero: too long
        line.flip_p = 1e-3  # about one chunk in five damaged on its way
        r = a.upload(wire.gain_bytes(c), timeout=10.0)
        assert r.applied and r.wire_id == wire.wire_id(wire.gain_bytes(c)), r
        info = a.request_info(timeout=5.0)
        assert info.frame_errors + info.overflows > 0, info  # ... and the controller's side
        line.heal()
        seq = a.state.seq
        wait_for(lambda: a.state.seq > seq + 100, 5.0, "a clean stream")
        assert a.state.gains_id == c.id


def test_the_line_cut_mid_upload_keeps_the_old_set(cache):
    with bridge(cache) as (hil, line):
        a = hil.airframe
        old = a.state.gains_id
        c = controller(400.0)
        line.cut_after_up = 900  # BEGIN and four chunks, then nothing either way
        t0 = time.monotonic()
        with pytest.raises(FlightControllerUnreachable):
            a.apply(c)
        assert time.monotonic() - t0 < 3.0  # told within the upload's timeout (1.5 s)
        wait_for(lambda: not a.line_up, 5.0, "the line counted as down")
        with pytest.raises(FlightControllerUnreachable, match="silent for"):  # then at once, nothing sent
            a.apply(c)
        line.heal()
        wait_for(lambda: a.line_up, 5.0, "the line back")
        seq = a.state.seq
        wait_for(lambda: a.state.seq > seq + 50, 5.0, "the stream resumed")
        assert a.state.gains_id == old  # the half-received set never flew
        a.apply(c)
        wait_for(lambda: a.state.gains_id == c.id, 5.0, "the set, sent again whole")
