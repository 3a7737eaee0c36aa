"""The step on a vehicle's analysis (app/panels/step.py) and the kick's limits (app/panels/kick.py),
on telemetry made by the real simulator."""

import math

import numpy as np
import pytest

from eagle_tuner.app.panels import kick, step
from eagle_tuner.core import gainset as gs_mod
from eagle_tuner.core import presets
from eagle_tuner.core import quaternion as quat
from eagle_tuner.protocol.messages import MAX_KICK_TORQUE, Telemetry, VehicleInfo


@pytest.mark.parametrize(
    "axis, size, duration, field",
    [
        ("x", 10, 1, "step axis"),
        ("roll", 0, 1, "step size"),
        ("roll", 45, 1, "step size"),
        ("roll", float("nan"), 1, "step size"),
        ("pitch", 10, 0.05, "step duration"),
        ("yaw", 10, "abc", "step duration"),
    ],
)
def test_a_bad_step_is_refused_naming_the_field(axis, size, duration, field):
    with pytest.raises(step.StepError) as e:
        step.StepRequest(axis, size, duration)
    assert e.value.field == field and "expected" in str(e.value)


def _flight(preset, gs, req, *, fs=238.0, pre=0.3, tail=0.5):
    """Telemetry of the model itself flying the step (what a perfect vehicle would send)."""
    from eagle_tuner import sim

    c = gs_mod.validate(gs, gs_mod.VehicleRules(fs=fs, k_limit=math.inf))
    st = sim.LoopStepper(preset.params, c, noise=False)
    st.reset()
    base = quat.IDENTITY
    q_step = step.stepped_reference(base, req.axis, req.size_deg)
    n0, n1, n2 = int(pre * fs), int((pre + req.duration_s) * fs), int((pre + req.duration_s + tail) * fs)
    out = []
    for k in range(n2):
        r = q_step if n0 <= k < n1 else base
        s = st.step(np.asarray(r, dtype=float))
        out.append(
            Telemetry(
                "v",
                k,
                k / fs,
                tuple(s.q),
                tuple(s.omega),
                tuple(s.n_hat),
                tuple(s.u),
                tuple(r),
                gs["id"],
                True,
                0.5,
            )
        )
    return out, q_step


def test_the_model_flying_its_own_prediction_matches_it():
    p = presets.load("eagle-2018")
    d = p.design()
    gs = gs_mod.build(d, preset="eagle-2018")
    req = step.StepRequest("pitch", 8.0, 1.0)
    samples, q_step = _flight(p, gs, req)
    r = step.analyse(req, "v", samples, q_step, params=p.params, active=gs, fs=d.fs)
    assert r.notes == () and r.predicted is not None
    np.testing.assert_allclose(r.predicted_deg, r.measured_deg, atol=1e-6)
    assert r.measured.rise_s == pytest.approx(r.predicted.rise_s) and 0.1 < r.measured.rise_s < 1.0
    assert r.t[0] == pytest.approx(-0.3, abs=0.01)  # the pre-roll, then the step at t = 0
    md = step.metrics_markdown(r)
    assert "measured on v" in md and "predicted" in md and f"{r.measured.rise_s:.3g}" in md
    # A model with another inertia predicts another response: the table is not a copy.
    slow = p.params.replace("airframe.Ixx", 0.06).replace("airframe.Iyy", 0.06)
    r2 = step.analyse(req, "v", samples, q_step, params=slow, active=gs, fs=d.fs)
    assert abs(r2.predicted.rise_s - r.measured.rise_s) > 0.02
    assert np.max(np.abs(r2.predicted_deg - r.measured_deg)) > 0.5
    j = step.as_json(r)
    assert j["axis"] == "pitch" and len(j["measured_deg"]) == len(samples)


def test_a_record_without_the_step_or_with_other_gains_says_so():
    p = presets.load("eagle-2018")
    d = p.design()
    gs = gs_mod.build(d, preset="eagle-2018")
    req = step.StepRequest("roll", 5.0, 0.5)
    samples, q_step = _flight(p, gs, req)
    with pytest.raises(step.StepError):
        step.analyse(req, "v", samples[:50], q_step, params=p.params, active=gs, fs=d.fs)  # before the step
    other = dict(gs, id="0123456789abcdef")
    r = step.analyse(req, "v", samples, q_step, params=p.params, active=other, fs=d.fs)
    assert r.predicted is None and any("no prediction" in n for n in r.notes)


def test_kick_default_is_within_the_vehicle_limit_and_beyond_is_refused():
    assert max(map(abs, kick.KICK_TORQUE)) <= MAX_KICK_TORQUE
    assert kick.check_kick(kick.KICK_TORQUE, kick.KICK_SECONDS) == (kick.KICK_TORQUE, kick.KICK_SECONDS)
    with pytest.raises(kick.KickError, match=r"\|entries\| <= 2 N m"):
        kick.check_kick((2.4, 1.5, 0.3), 0.08)  # the kick the page used to send
    small = VehicleInfo("v", 238.0, "disarmed_only", 1000.0, "simulated", "x", {"max_kick_torque": 0.5})
    with pytest.raises(kick.KickError, match=r"<= 0.5 N m"):
        kick.check_kick((1.0, 0.0, 0.0), 0.1, small)
    with pytest.raises(kick.KickError, match="kick duration"):
        kick.check_kick((0.1, 0.0, 0.0), 0.0)
    with pytest.raises(kick.KickError, match="kick torque"):
        kick.check_kick(("a", 0, 0), 0.1)
