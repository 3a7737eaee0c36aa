"""A fit after a model change names what changed (the vehicle's model, read from the recording's
active set) and proposes no change the flight does not show.

As found: Ixx set to 0.034 on the Tune tab, the vehicle's model updated and the tab's design
pushed, a hover recorded and fitted: the notes blamed "the preset's k1 ... check Kv (700 rpm/V)
and V_max" (neither ever changed), held the inertias back for it, and proposed the no-op
"motor.tau 0.035 -> 0.035". The plant here is eagle-2018 (Ixx 0.0321); the vehicle's model and
its gains are the tab's (Ixx 0.034), as after "Update the vehicle's model".
"""

from __future__ import annotations

import dataclasses

import pytest

from eagle_tuner.core import gainset as gs_mod
from eagle_tuner.core import presets
from eagle_tuner.fit import fit, from_arrays, load_mcap, proposal
from eagle_tuner.fit.data import model_params_of
from eagle_tuner.review.fitting import fit_file
from eagle_tuner.sim import Scenario, SimOptions, simulate

pytest.importorskip("eagle_tuner.link.recorder")


@pytest.fixture(scope="module")
def eagle():
    return presets.load("eagle-2018")


@pytest.fixture(scope="module")
def tab(eagle):
    """The tab's preset after the inertia edit (and the vehicle's model after its update)."""
    return dataclasses.replace(eagle, params=eagle.params.replace("airframe.Ixx", 0.034))


@pytest.fixture(scope="module")
def hover(eagle, tab):
    """10 s of hover with sensor noise in the loop: the plant eagle-2018, the gains the tab's."""
    d = tab.design()
    r = simulate(eagle.params, d, Scenario(duration=10.0), SimOptions(noise=True, seed=0))
    assert r.verdict == "stable"
    return r, gs_mod.build(d, preset="eagle-2018", author="tab 1")


def _record(path, r, gs, *, with_gains: bool = True) -> None:
    from eagle_tuner.link.recorder import Recorder
    from eagle_tuner.protocol.messages import Telemetry

    with Recorder(path, prefix="eagle") as rec:
        if with_gains:
            rec.write_gains("sim-1", gs, t=1.7e9)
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
                    gains_id=gs["id"],
                    armed=True,
                    thrust=0.56,
                    recv=1.7e9 + float(r.t[k]),
                )
            )


def test_the_recording_says_which_parameters_the_vehicles_model_had(hover, tab, tmp_path):
    r, gs = hover
    assert model_params_of(gs) == tab.params
    forged = dict(gs, provenance={**gs["provenance"], "params": presets.load("eagle-2018").params.as_dict()})
    assert model_params_of(forged) is None  # parameters that do not rebuild the set's own Ad, Bd
    path = tmp_path / "hover.mcap"
    _record(path, r, gs)
    fl = load_mcap(path)
    assert fl.model_params == tab.params and gs["id"] in fl.model_note
    bare = tmp_path / "bare.mcap"
    _record(bare, r, gs, with_gains=False)
    fl = load_mcap(bare)
    assert fl.model_params is None and "lacks the set" in fl.model_note


def test_a_fit_after_a_model_change_names_the_inertia_not_kv(hover, tab, tmp_path):
    r, gs = hover
    path = tmp_path / "hover.mcap"
    _record(path, r, gs)
    res = fit_file(path, tab.params, fs=tab.control.fs)  # the Fit tab's and the CLI's path
    notes = " ".join(res.notes)
    assert res.checks["n_hat_over_rebuilt_n"] < 0.97  # the disagreement that was blamed on k1
    assert "check Kv" not in notes and "not a k1 error" in notes, notes
    assert "airframe.Ixx = 0.034 kg m^2 in the vehicle's model" in notes, notes
    assert not res.k1_mismatch
    prop = proposal(res, tab)
    # Ixx back to the plant's; tau, Iyy and Izz: the flight agrees, so nothing is proposed for them
    assert set(prop.changes) == {"airframe.Ixx"}, prop.changes
    assert prop.changes["airframe.Ixx"]["new"] == pytest.approx(0.0321, rel=0.01)
    assert "the flight agrees with 35 ms" in prop.kept["motor.tau"]
    assert "nothing to change" in prop.kept["airframe.Iyy"]


def test_without_the_vehicles_model_the_k1_note_says_it_is_a_guess(hover, tab):
    r, _ = hover
    fl = from_arrays(r.t, r.u, r.q, r.omega, r.xhat[:, 6:9])
    res = fit(fl, tab.params)
    notes = " ".join(res.notes)
    assert res.k1_mismatch and "does not say which parameters the vehicle's model had" in notes
    # even then: no proposal of a value the flight agrees with
    assert "motor.tau" not in proposal(res, tab).changes


def test_a_kv_that_differs_from_the_vehicles_model_is_named(eagle):
    # the vehicle flies eagle-2018 (Kv 700) on its gains; the preset fitted with says Kv 750
    r = simulate(eagle.params, eagle.design(), Scenario(duration=10.0), SimOptions(noise=True, seed=0))
    fl = from_arrays(r.t, r.u, r.q, r.omega, r.xhat[:, 6:9])
    res = fit(fl, eagle.params.replace("motor.Kv", 750.0), vehicle_params=eagle.params)
    notes = " ".join(res.notes)
    assert res.k1_mismatch and "motor.Kv = 700 rpm/V there, 750 rpm/V here" in notes, notes
    assert "motor.V_max" not in notes  # only what differs
