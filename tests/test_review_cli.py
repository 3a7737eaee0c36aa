"""`eagle-tuner review`: a firmware log written here, its MCAP import, and the shared real logs."""

from __future__ import annotations

import json
import math

import pytest
from review_records import FLIGHTS, flight_records

from eagle_tuner.cli import main


def _finite_only(obj) -> None:
    if isinstance(obj, dict):
        for v in obj.values():
            _finite_only(v)
    elif isinstance(obj, list):
        for v in obj:
            _finite_only(v)
    elif isinstance(obj, float):
        assert math.isfinite(obj)


@pytest.fixture()
def hop(tmp_path):
    """A 12 s log: 2 s on the ground (IMU not ready for the first records), then 10 s armed."""
    n = int(12 / (7 / 238))
    data = flight_records(n, armed_from=int(2 / (7 / 238)))
    raw = bytearray(data)
    zero = b"\0" * 16  # q of the first 5 records all zero (words 8-11)
    for k in range(5):
        raw[k * 208 + 32 : k * 208 + 48] = zero
    path = tmp_path / "hop.dat"
    path.write_bytes(bytes(raw))
    return path


def test_review_prints_flights_tracking_what_if_and_prediction(hop, capsys):
    assert main(["review", str(hop), "--no-fit"]) == 0
    out = capsys.readouterr().out
    assert "skipped 5: q = (0, 0, 0, 0): IMU not ready" in out
    assert "1 flight(s) found:" in out and "#0:" in out
    assert "what-if with eagle/eagle-2018: stable" in out
    for axis in ("roll", "pitch", "yaw"):
        assert out.count(f"  {axis} ") == 1  # the metrics row (airborne)
    assert "rate prediction: cannot, because not run (--no-fit)" in out
    assert "tracking bias (mean error, airborne): roll" in out and "RMS of the rest" in out
    # 10 s of flight is too little to train, validate and test a predictor: said, not printed as figures
    assert main(["review", str(hop)]) == 0
    out = capsys.readouterr().out
    assert (
        "rate prediction: cannot, because" in out
        and "s of airborne records" in out
        and "at least 25 s" in out
    )


def test_review_json_is_one_object_of_finite_numbers_and_the_mcap_import_gives_the_same(
    hop, tmp_path, capsys
):
    assert main(["review", str(hop), "--json", "--no-fit"]) == 0
    a = json.loads(capsys.readouterr().out)
    _finite_only(a)
    assert a["decimated"] is True and len(a["flights"]) == 1
    f = a["flights"][0]
    assert set(f["what_if"]["recorded"]["roll"]) == {
        "rms_err_deg",
        "peak_err_deg",
        "rms_u",
        "saturated_share",
    }
    assert a["prediction"] is None and a["prediction_error"] == "not run (--no-fit)"
    assert f["bias"]["roll"]["mean_deg"] is not None and f["airborne"]["recorded"]["roll"]["rms_err_deg"] > 0
    mcap = tmp_path / "hop.mcap"
    assert main(["import", str(hop), "-o", str(mcap)]) == 0
    capsys.readouterr()
    assert main(["review", str(mcap), "--json", "--no-fit"]) == 0
    b = json.loads(capsys.readouterr().out)
    assert b["flights"] == a["flights"] and b["log"]["flights"] == a["log"]["flights"]


def test_review_arguments_and_bad_files(hop, tmp_path, capsys):
    assert main(["review", str(hop), "--flight", "3"]) == 2
    assert "--flight 3: expected one of 0..0" in capsys.readouterr().err
    assert main(["review", str(tmp_path / "none.dat")]) == 2
    cut = tmp_path / "cut.dat"
    cut.write_bytes(hop.read_bytes()[:-7])
    assert main(["review", str(cut)]) == 1
    assert "multiple of 208" in capsys.readouterr().err
    assert main(["review", str(hop), "--horizon", "0"]) == 2


@pytest.mark.skipif(not FLIGHTS.is_dir(), reason="../shared/flights not present")
def test_review_of_the_shared_eagle1_log(capsys):
    assert main(["review", str(FLIGHTS / "eagle1.dat"), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    _finite_only(d)
    assert len(d["flights"]) == 3 and d["fit"] is not None
    assert any("tau not identifiable" in n for n in d["fit"]["notes"])
    for f in d["flights"]:
        wi = f["what_if"]
        assert wi["verdict"] == "stable"
        for a in ("roll", "pitch", "yaw"):
            assert 0.5 < wi["recorded"][a]["rms_err_deg"] < 10
    z = d["prediction"]["horizons"][-1]  # 0.25 s, held out
    assert z["horizon_s"] == pytest.approx(0.25, abs=0.02)
    for j in range(3):
        # the preset's model without the airframe's disturbance predicts worse than "rates stay"
        assert z["ratio_to_persistence"]["preset's model"][j] > 1.0
        assert z["ratio_to_persistence"]["fitted"][j] < 0.95
    assert main(["review", str(FLIGHTS / "eagle1.dat"), "--flight", "2"]) == 0
    out = capsys.readouterr().out
    assert "flight #2: 273.27 .. 300.50 s" in out and "flight #0:" not in out


def test_review_of_a_full_rate_recording_of_the_simulated_vehicle(tmp_path, capsys):
    """The project's own telemetry (238 Hz, the link's recorder): full-rate fit, the what-if of the
    vehicle's own design tracks as the recording did."""
    import numpy as np

    from eagle_tuner.core import presets
    from eagle_tuner.core.quaternion import from_rpy
    from eagle_tuner.link.recorder import Recorder
    from eagle_tuner.protocol.messages import Telemetry
    from eagle_tuner.sim import Scenario, SimOptions, simulate

    eagle = presets.load("eagle-2018")
    rng = np.random.default_rng(3)
    sps, ang = [], np.zeros(3)
    for k in range(40):
        ang = np.where(rng.random(3) < 0.5, rng.uniform(-1, 1, 3) * [10.0, 10.0, 15.0], ang)
        sps.append((k * 0.25, from_rpy(*np.radians(ang))))
    r = simulate(eagle.params, eagle.design(), Scenario.sequence(sps, duration=10.0), SimOptions(seed=4))
    path = tmp_path / "sim.mcap"
    with Recorder(path) as rec:
        for k in range(r.t.size):
            rec.write_telemetry(
                Telemetry(
                    vehicle="sim-1",
                    seq=k,
                    t=float(r.t[k]),
                    q=tuple(r.q[k]),
                    w=tuple(r.omega[k]),
                    n_hat=tuple(r.xhat[k, 6:9]),
                    u=tuple(r.u[k]),
                    q_ref=tuple(r.q_ref[k]),
                    gains_id="g",
                    armed=True,
                    thrust=0.56,
                )
            )
    assert main(["review", str(path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    _finite_only(d)
    assert d["decimated"] is False and len(d["flights"]) == 1 and d["fit"] is not None
    wi = d["flights"][0]["what_if"]
    for a in ("roll", "pitch", "yaw"):
        rec_e, sim_e = wi["recorded"][a]["rms_err_deg"], wi["simulated"][a]["rms_err_deg"]
        assert sim_e == pytest.approx(rec_e, rel=0.1)  # same design, plant and references
    # at the full rate the preset's model (the plant's own) predicts far better than "rates stay"
    for z in d["prediction"]["horizons"]:
        for j in range(3):
            assert z["ratio_to_persistence"]["preset's model"][j] < 0.5
    assert all(e["identified"] for e in d["fit"]["inertia"].values())
