"""review.flight: the firmware's 208-byte records and the project's MCAP as one FlightLog."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from review_records import FLIGHTS, LAYOUT, flight_records, record

from eagle_tuner.review import (
    RECORD_DTYPE,
    FlightError,
    from_arrays,
    load,
    load_dat,
    read_records,
)


def test_every_field_of_a_record_lands_under_its_table_name():
    raw = record()
    rec = read_records(raw)
    assert rec.size == 1 and RECORD_DTYPE.itemsize == 208
    w = 0
    for name, code, n in LAYOUT:
        got = np.atleast_1d(rec[name][0]).tolist()
        want = [w + i + (0 if code == "I" else 0.5) for i in range(n)]
        assert got == want, name
        w += n
    assert w == 52


def test_a_flight_is_read_with_seq_at_238_hz_and_armed_from_u(tmp_path):
    data = flight_records(200, armed_from=20)
    path = tmp_path / "hop.dat"
    path.write_bytes(data)
    fl = load_dat(path)
    assert fl.vehicle == "hop" and fl.records == 200 and len(fl) == 200 and fl.skipped == {}
    assert fl.seq[0] == 0 and fl.seq[1] == 7 and np.all(np.diff(fl.seq) == 7)
    assert not fl.armed[:20].any() and fl.armed[20:].all()
    assert len(fl.flights) == 1
    f = fl.flights[0]
    assert (f.start, f.stop) == (20, 200)
    assert f.start_s == pytest.approx(10.0 + 20 * 7 / 238, abs=1e-5)
    np.testing.assert_allclose(fl.motors[50], [0.5, 0.52, 0.48, 0.5], atol=1e-7)
    assert load(data).t.tolist() == fl.t.tolist()  # bytes work the same; load sniffs the format
    one = fl.flight(0)
    assert len(one) == 180 and one.flights[0].start == 0
    with pytest.raises(FlightError, match="flight = 1"):
        fl.flight(1)


def test_zero_quaternions_are_skipped_and_counted():
    data = flight_records(50)
    recs = [data[i * 208 : (i + 1) * 208] for i in range(50)]
    for k in range(5):
        recs[k] = record(**{**_fields(recs[k]), "q": (0, 0, 0, 0)})
    recs[9] = record(**{**_fields(recs[9]), "q": (0.9, 0.0, 0.0, 0.0)})
    fl = load_dat(b"".join(recs))
    assert len(fl) == 44 and fl.records == 50
    assert fl.skipped == {
        "q = (0, 0, 0, 0): IMU not ready": 5,
        "q not a unit quaternion (| |q| - 1 | >= 0.001)": 1,
    }
    assert fl.record[0] == 5 and 9 not in fl.record.tolist()
    assert fl.seq[0] == 0  # counted from the first sample kept


def _fields(raw: bytes) -> dict:
    words = struct.unpack("<" + "".join(c * n for _, c, n in LAYOUT), raw)
    out, w = {}, 0
    for name, _c, n in LAYOUT:
        out[name] = words[w] if n == 1 else words[w : w + n]
        w += n
    return out


def test_a_file_of_the_wrong_size_is_refused_with_the_count():
    with pytest.raises(FlightError, match=r"log size = '416\+5|a multiple of 208") as e:
        load_dat(flight_records(2) + b"\0" * 5)
    assert "2 records and 5 bytes left over" in str(e.value)


def test_time_running_backwards_names_the_record():
    data = flight_records(30, frametime=lambda k: 10.0 + k * 0.03 - (0.5 if k >= 17 else 0.0))
    with pytest.raises(FlightError) as e:
        load_dat(data)
    assert e.value.field == "record 17 frametime" and "record 16" in str(e.value)


def test_from_arrays_checks_shapes_and_unit_quaternions():
    n = 10
    q = np.tile([1.0, 0, 0, 0], (n, 1))
    z3 = np.zeros((n, 3))
    fl = from_arrays(np.arange(n) / 238, q, z3, z3, z3, q, np.ones(n, bool))
    assert fl.seq.tolist() == list(range(n)) and fl.motors is None
    with pytest.raises(FlightError, match=r"q\[3\]"):
        q2 = q.copy()
        q2[3] = 0
        from_arrays(np.arange(n) / 238, q2, z3, z3, z3, q, np.ones(n, bool))
    with pytest.raises(FlightError, match=r"w.shape"):
        from_arrays(np.arange(n) / 238, q, z3[:, :2], z3, z3, q, np.ones(n, bool))


@pytest.mark.skipif(not FLIGHTS.is_dir(), reason="../shared/flights not present")
@pytest.mark.parametrize(
    "name,records,flights", [("eagle1", 12738, 3), ("eagle3", 5465, 1), ("eagle-altitude", 7062, 1)]
)
def test_the_shared_logs_load_with_their_flights(name, records, flights):
    fl = load_dat(FLIGHTS / f"{name}.dat")
    assert fl.records == records and len(fl.flights) == flights
    assert set(fl.skipped) == {"q = (0, 0, 0, 0): IMU not ready"}
    assert np.all(np.diff(fl.t) > 0)
    assert 0.025 < fl.median_step_s < 0.035
    for f in fl.flights:
        assert f.duration_s > 20 and fl.armed[f.start : f.stop].all()


def test_a_recording_of_the_link_recorder_loads_with_its_flights(tmp_path):
    """What the page's Vehicle tab and `eagle-tuner telemetry --record` write (full rate, no motors)."""
    from eagle_tuner.link.recorder import Recorder
    from eagle_tuner.protocol.messages import Telemetry
    from eagle_tuner.review import load_mcap

    path = tmp_path / "rec.mcap"
    n = 238 * 4
    with Recorder(path) as rec:
        for k in range(n):
            a = 0.02 * np.sin(k / 50)
            rec.write_telemetry(
                Telemetry(
                    vehicle="sim-1",
                    seq=1000 + k,
                    t=12.0 + k / 238,
                    q=(float(np.cos(a)), float(np.sin(a)), 0.0, 0.0),
                    w=(0.1, 0.0, 0.0),
                    n_hat=(0.0, 0.0, 0.0),
                    u=(0.01, 0.0, 0.0),
                    q_ref=(1.0, 0.0, 0.0, 0.0),
                    gains_id="g",
                    armed=238 <= k < 238 * 3,
                    thrust=0.56,
                )
            )
    fl = load(path)
    assert fl.vehicle == "sim-1" and len(fl) == n and fl.motors is None
    assert fl.fs == pytest.approx(238.0) and fl.seq[0] == 1000
    assert len(fl.flights) == 1 and (fl.flights[0].start, fl.flights[0].stop) == (238, 714)
    assert load_mcap(path.read_bytes()).t.tolist() == fl.t.tolist()
    with pytest.raises(FlightError, match="telemetry messages on eagle/other/telemetry"):
        load_mcap(path, vehicle="other")


def test_a_recording_still_being_written_reads_up_to_its_last_finished_chunk(tmp_path):
    from eagle_tuner.link.recorder import Recorder
    from eagle_tuner.protocol.messages import Telemetry
    from eagle_tuner.review import load_mcap

    def tm(k):
        return Telemetry(
            vehicle="sim-1",
            seq=k,
            t=k / 238,
            q=(1.0, 0.0, 0.0, 0.0),
            w=(0.0, 0.0, 0.0),
            n_hat=(0.0, 0.0, 0.0),
            u=(0.0, 0.0, 0.0),
            q_ref=(1.0, 0.0, 0.0, 0.0),
            gains_id="g",
            armed=True,
            thrust=0.5,
        )

    path = tmp_path / "live.mcap"
    rec = Recorder(path)
    try:
        for k in range(700):
            rec.write_telemetry(tm(k))
        rec.flush()  # what the recorder does every 0.5 s
        for k in range(700, 800):
            rec.write_telemetry(tm(k))
        assert len(load_mcap(path)) == 700  # no summary yet: read as a stream
    finally:
        rec.close()
    assert len(load_mcap(path)) == 800
    with pytest.raises(FlightError, match="an MCAP file"):
        load_mcap(b"not an mcap file at all")
