"""Several flights side by side (review.compare, `eagle-tuner review A B ... --overlay`): one time
base by arming, takeoff or a reference event; one table with each flight's gains and metrics."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from review_records import FLIGHTS

from eagle_tuner.core import presets
from eagle_tuner.core import quaternion as quat
from eagle_tuner.review import FlightError, from_arrays
from eagle_tuner.review.compare import (
    Entry,
    align_time,
    gains_of,
    overlay,
    parse_align,
    parse_spec,
    table,
)
from eagle_tuner.review.flight import load_dat

shared = pytest.mark.skipif(not FLIGHTS.is_dir(), reason="../shared/flights not present")


def _flight(t0: float, *, step_at: float, roll_deg: float, gains: str, n: int = 1500, dt: float = 0.03):
    """A synthetic flight: armed from t0, the attitude tracking a roll step of roll_deg at step_at
    (s after arming) one sample late; flown with `gains`."""
    t = t0 + dt * np.arange(n)
    roll = np.where(t - t0 >= step_at, roll_deg, 0.0)
    q_ref = np.array([quat.from_rpy(np.radians(r), 0.0, 0.0) for r in roll])
    q = np.vstack([q_ref[:1], q_ref[:-1]])
    z = np.zeros((n, 3))
    return from_arrays(t, q, z, z + 0.01, z, q_ref, np.ones(n, bool), gains_id=[gains] * n).flight(0)


def test_flights_align_at_arming_or_at_a_reference_event():
    a = _flight(100.0, step_at=5.0, roll_deg=8.0, gains="set-a")
    b = _flight(7.0, step_at=12.0, roll_deg=-6.0, gains="set-b")
    entries = [Entry("a", a), Entry("b", b)]
    assert align_time(a, "arm") == 100.0 and align_time(b, "arm") == 7.0
    assert abs(align_time(a, "roll>5") - 105.0) < 0.031
    assert abs(align_time(b, "roll<-5") - 19.0) < 0.031
    ov = overlay(entries, "arm", dt=0.01)
    assert ov.labels == ("a", "b") and ov.angle.shape == (2, ov.t.size, 3)
    k = np.searchsorted(ov.t, [4.9, 5.1, 11.9, 12.1])
    assert ov.ref[0, k[0], 0] == 0.0 and abs(ov.ref[0, k[1], 0] - 8.0) < 1e-9
    assert abs(ov.ref[1, k[3], 0] + 6.0) < 1e-9 and ov.ref[1, k[2], 0] == 0.0
    with pytest.raises(FlightError) as e:  # b's roll never goes above +5: said, not shifted
        overlay(entries, "roll>5")
    assert e.value.field == "align (b)" and "went only to +0.0 deg" in str(e.value)
    c = _flight(50.0, step_at=20.0, roll_deg=7.0, gains="set-a")
    ev = overlay([Entry("a", a), Entry("c", c)], "roll>5", dt=0.01)
    k0 = np.searchsorted(ev.t, 0.0)  # both steps at t = 0 on the common base
    assert np.all(np.abs(ev.ref[:, k0 + 2, 0] - [8.0, 7.0]) < 1e-9) and np.all(ev.ref[:, k0 - 5, 0] == 0.0)
    assert np.isnan(ev.angle[0, -1, 0]) or np.isnan(ev.angle[1, -1, 0])  # the shorter one ends early


def test_the_table_has_each_flights_gains_and_metrics():
    p = presets.load("eagle-2018")
    a = _flight(100.0, step_at=5.0, roll_deg=8.0, gains="set-a")
    b = _flight(7.0, step_at=12.0, roll_deg=-6.0, gains="set-b")
    rows = table([Entry("a", a), Entry("b", b)], p.params)
    assert [r["gains"] for r in rows] == ["set-a", "set-b"]
    assert rows[0]["aligned_at_s"] == 100.0 and abs(rows[0]["duration_s"] - 44.97) < 1e-6
    # the attitude one sample late: an error only at the step, a bias near 0
    assert abs(rows[0]["bias_deg"]["roll"]) < 0.1 and rows[0]["rms_deg"]["roll"] > 0.1
    assert rows[0]["trim_pct_of_hover"] is not None or rows[0]["trim_refused"]


def test_gains_changes_within_a_flight_and_the_firmwares_float_word():
    n = 100
    t = np.arange(n) * 0.03
    q = np.tile(quat.IDENTITY, (n, 1))
    z = np.zeros((n, 3))
    ids = ["g1"] * 40 + ["g2"] * 30 + ["g1"] * 30
    fl = from_arrays(t, q, z, z, z, q, np.ones(n, bool), gains_id=ids)
    assert gains_of(fl) == "g1 -> g2 -> g1"
    fw = from_arrays(t, q, z, z, z, q, np.ones(n, bool), gains_id=["firmware-1065353216"] * n)
    assert gains_of(fw) == "firmware-1065353216 (the word is float 1: configuration 1)"
    assert gains_of(from_arrays(t, q, z, z, z, q, np.ones(n, bool))) == "-"


def test_specs_and_alignments_are_checked():
    assert parse_spec("a.dat") == ("a.dat", None)
    assert parse_spec("dir/a#b.dat#0,2") == ("dir/a#b.dat", [0, 2])
    for bad in ("a.dat#x", "a.dat#", "a.dat#-1"):
        with pytest.raises(FlightError):
            parse_spec(bad)
    assert parse_align("takeoff") == "takeoff" and parse_align("pitch < -3.5") == ("pitch", -1, -3.5)
    with pytest.raises(FlightError) as e:
        parse_align("landing")
    assert "arm, takeoff, or an event" in str(e.value)


@shared
def test_the_shared_logs_side_by_side_on_the_command_line(tmp_path):
    png = tmp_path / "ov.png"
    f = str(FLIGHTS)
    cmd = [
        sys.executable,
        "-m",
        "eagle_tuner",
        "review",
        f"{f}/eagle1.dat#0,2",
        f"{f}/eagle3.dat",
        "--overlay",
    ]
    out = subprocess.run(
        [*cmd, "--align", "takeoff", "--plot", str(png)], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert "3 flights side by side, aligned at takeoff (t = 0):" in text
    assert "eagle1.dat#0: eagle1, gains firmware-1065353216 (the word is float 1: configuration 1)" in text
    assert "eagle1.dat#2" in text and "eagle3.dat#0" in text and png.stat().st_size > 20_000
    js = subprocess.run([*cmd, "--json"], capture_output=True, text=True, timeout=300)
    d = json.loads(js.stdout)
    rows = {r["label"]: r for r in d["flights"]}
    e1 = load_dat(FLIGHTS / "eagle1.dat")
    assert rows["eagle1.dat#0"]["aligned_at_s"] == pytest.approx(float(e1.t[e1.flights[0].start]))
    assert rows["eagle3.dat#0"]["bias_deg"]["roll"] == pytest.approx(2.02, abs=0.01)  # docs/review.md
    bad = subprocess.run([*cmd, "--align", "roll>30"], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 1 and "align (eagle1.dat#0)" in bad.stderr and "went only to" in bad.stderr
    one = subprocess.run(cmd[:-2] + ["--overlay"], capture_output=True, text=True, timeout=300)
    assert one.returncode == 0  # two flights of one log
    lone = subprocess.run(
        [*cmd[:4], f"{f}/eagle3.dat", "--overlay"], capture_output=True, text=True, timeout=300
    )
    assert lone.returncode == 2 and "expected 2 to 8 to compare" in lone.stderr
    two = subprocess.run(
        [*cmd[:4], f"{f}/eagle3.dat", f"{f}/eagle1.dat"], capture_output=True, text=True, timeout=300
    )
    assert two.returncode == 2 and "or --overlay" in two.stderr
