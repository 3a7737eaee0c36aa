"""The step response from a flight (review.step): a known response recovered from simulated flights
decimated like the firmware's log, within the stated band; "cannot, because" where the reference
does not move; the shared logs (skipped without them); `eagle-tuner review --step`."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from review_records import FLIGHTS
from step_flights import decimated_flight, write_mcap

from eagle_tuner.review.flight import load_dat
from eagle_tuner.review.step import (
    MAX_HALF_WIDTH,
    estimate_step,
    flight_step,
    from_dict,
    predicted_step,
    step_metrics,
    with_prediction,
)

shared = pytest.mark.skipif(not FLIGHTS.is_dir(), reason="../shared/flights not present")
LOGS = {"eagle1": 3, "eagle3": 1, "eagle-altitude": 1}


def _truth(fs, axis):
    s = fs.axes[axis]
    return np.interp(s.t, *fs.predicted[axis])


def test_a_known_response_is_recovered_within_its_band_from_decimated_flights():
    """30 s airborne, 2 deg RMS of stick on roll and pitch, ~34 Hz records, six flights not used to
    set review.step.BAND_SCALE: the design's own step (the truth: the simulator flew this design)
    lies inside the stated band at every lag on at least 10 of the 12 curves (a 95 % band) and at
    95 % of the lags on each; the estimate within 0.08 of the step (the tail, where the band is widest), its rise time within two lags;
    yaw, never moved, is refused."""
    whole = 0
    for seed in range(20, 26):
        p, d, log = decimated_flight(30.0, (2.0, 2.0, 0.0), seed=seed)
        fs = with_prediction(flight_step(log), p.params, d)
        for axis in ("roll", "pitch"):
            s = fs.axes[axis]
            truth = _truth(fs, axis)
            assert s.refused is None, s.refused
            assert 0.028 < s.dt < 0.031  # the records' spacing, not the loop's
            inside = (truth >= s.lo) & (truth <= s.hi)
            whole += bool(inside.all())
            assert inside.mean() >= 0.95, (seed, axis, inside.mean())
            assert np.max(np.abs(s.step - truth)) < 0.08
            true_rise = step_metrics(s.t, truth)["rise_s"]
            assert abs(s.metrics["rise_s"] - true_rise) < 2 * s.dt
            assert s.halves is not None and s.halves.shape == (2, s.t.size)
        yaw = fs.axes["yaw"]
        assert yaw.refused is not None and "moved 0.000 deg RMS" in yaw.refused and yaw.t.size == 0
    assert whole >= 10


def test_the_band_narrows_with_more_flight_and_more_stick():
    """What it needs: the band's half-width shrinks with the airborne time and the stick's motion."""
    widths = {}
    for dur, rms in ((25.0, 2.0), (60.0, 2.0), (60.0, 3.0)):
        _p, _d, log = decimated_flight(dur, (rms, rms, 0.0), seed=3)
        widths[dur, rms] = flight_step(log).axes["roll"].half_width
    assert widths[60.0, 2.0] < widths[25.0, 2.0]
    assert widths[60.0, 3.0] < widths[60.0, 2.0]


def test_cannot_because_too_short_too_still_or_too_uncertain():
    t = np.arange(0, 8.0, 0.03)
    r = np.sin(t)
    short = estimate_step(t, r, r, axis="roll")
    assert short.refused and "8.0 s airborne: expected at least 20 s" in short.refused
    t = np.arange(0, 60.0, 0.03)
    still = estimate_step(t, 0.01 * np.sin(t), np.zeros_like(t), axis="pitch")
    assert still.refused and "moved" in still.refused and "expected at least 0.15 deg" in still.refused
    rng = np.random.default_rng(0)
    t40 = np.arange(0, 40.0, 0.03)
    r = np.cumsum(rng.standard_normal(t40.size)) * 0.18  # moves 0.18 deg between records for 40 s
    little = estimate_step(t40, r, r, axis="roll")  # a perfect response, but too little of it
    assert little.refused and "(1.3 deg^2 s): expected at least 2 deg^2 s" in little.refused
    assert estimate_step(t40, 2 * r, 2 * r, axis="roll").refused is None  # 0.36 deg: 5.2 deg^2 s
    with pytest.raises(ValueError, match="boot = 0: expected at least 20"):
        estimate_step(t40, r, r, boot=0)
    r = np.cumsum(rng.standard_normal(t.size)) * 0.3  # the reference moves...
    noisy = estimate_step(t, r, 50.0 * rng.standard_normal(t.size), axis="roll")  # ...the attitude ignores it
    assert noisy.refused and "95 % band" in noisy.refused and noisy.half_width > MAX_HALF_WIDTH


def test_the_predicted_step_is_the_design_in_the_vehicles_loop():
    from eagle_tuner.core import presets

    p = presets.load("eagle-2018")
    t, s = predicted_step(p.params, p.design(), "roll", length_s=1.5)
    m = step_metrics(t, s)
    assert abs(m["final"] - 1.0) < 0.01 and 0.3 < m["rise_s"] < 0.5  # 0.40 s (docs/review.md)


def test_a_step_survives_its_json():
    p, d, log = decimated_flight(25.0, (2.0, 2.0, 0.0), seed=4)
    fs = with_prediction(flight_step(log, boot=50), p.params, d)
    assert fs.axes["roll"].refused is None and fs.axes["roll"].step.size > 40
    from eagle_tuner.review.report import finite

    back = from_dict(json.loads(json.dumps(finite(fs.as_dict()))))
    assert np.allclose(back.axes["roll"].step, fs.axes["roll"].step)
    assert back.axes["yaw"].refused == fs.axes["yaw"].refused
    assert np.allclose(back.predicted["pitch"][1], fs.predicted["pitch"][1])


@shared
@pytest.mark.parametrize("name", sorted(LOGS))
def test_the_shared_logs_support_roll_and_pitch_and_not_yaw(name):
    """Every flight of 40 s or more airborne (the 20 s one may be refused, for its band alone): roll
    and pitch estimated with a band within +-0.25 (MAX_HALF_WIDTH) whose halves agree with it
    (each half's curve inside the whole flight's band widened by its own spread), a steady gain of
    0.8-1.05 and a rise time of 0.15-0.45 s; yaw refused: the pilot did not move the yaw stick."""
    log = load_dat(FLIGHTS / f"{name}.dat")
    assert len(log.flights) == LOGS[name]
    for i in range(len(log.flights)):
        fs = flight_step(log.flight(i), boot=100)
        for axis in ("roll", "pitch"):
            s = fs.axes[axis]
            if s.span_s < 30.0 and s.refused:  # eagle1 #2, 20 s airborne: its band may be too wide
                assert "95 % band is +-0." in s.refused and "at most +-0.25" in s.refused, s.refused
                continue
            assert s.refused is None, s.refused
            assert s.half_width <= MAX_HALF_WIDTH
            assert 0.8 <= s.metrics["final"] <= 1.05 and 0.15 <= s.metrics["rise_s"] <= 0.45
            assert s.halves is not None and np.max(np.abs(s.halves - s.step)) < 0.25
        assert fs.axes["yaw"].refused is not None and "moved" in fs.axes["yaw"].refused


def test_review_step_on_the_command_line(tmp_path):
    _p, _d, log = decimated_flight(25.0, (2.0, 2.0, 0.0), seed=6)
    path = tmp_path / "sim.mcap"
    write_mcap(log, path)
    png = tmp_path / "step.png"
    run = lambda *a: subprocess.run(  # noqa: E731
        [sys.executable, "-m", "eagle_tuner", "review", str(path), "--no-fit", *a],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    out = run("--step", "--plot", str(png))
    assert out.returncode == 0, out.stderr
    assert "step response from the flight" in out.stdout and "design predicts rise" in out.stdout
    assert "yaw    cannot, because the reference moved" in out.stdout
    assert png.stat().st_size > 10_000 and f"wrote {png}" in out.stdout
    js = run("--step", "--json")
    d = json.loads(js.stdout)
    st = d["flights"][0]["step"]
    assert st["axes"]["roll"]["refused"] is None and st["axes"]["yaw"]["refused"]
    assert len(st["axes"]["roll"]["t_s"]) == len(st["axes"]["roll"]["lo"]) > 40
    bad = run("--plot", str(tmp_path / "x.png"))
    assert bad.returncode == 2 and "--plot: expected --overlay or --step" in bad.stderr
