"""The model-fit panel (eagle_tuner/app/panels/fit.py) on a real viser server and a real MCAP file."""

import os

import numpy as np
import pytest

viser = pytest.importorskip("viser")
pytest.importorskip("eagle_tuner.link.recorder")

from eagle_tuner.app.panels.fit import FitPanel  # noqa: E402
from eagle_tuner.app.session import TuningSession  # noqa: E402
from eagle_tuner.core import presets  # noqa: E402
from eagle_tuner.core.quaternion import from_rpy  # noqa: E402
from eagle_tuner.link.recorder import Recorder  # noqa: E402
from eagle_tuner.protocol.messages import Telemetry  # noqa: E402
from eagle_tuner.sim import Scenario, SimOptions, simulate  # noqa: E402


@pytest.fixture()
def server():
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


def _ctx(panel_context, server, preset, recording):
    """A panel context over a fresh session of `preset` whose newest recording is `recording`."""
    ctx = panel_context(server, TuningSession(preset))
    ctx.values.recording.set(None if recording is None else str(recording))
    return ctx


def _flight(path, preset, *, duration=20.0, excite=True):
    true = preset.params.replace("motor.tau", 0.045)
    rng = np.random.default_rng(5)
    ang, sps = np.zeros(3), []
    for k in range(int(duration / 0.25)):
        if excite:
            ang = np.where(rng.random(3) < 0.5, rng.uniform(-1, 1, 3) * [10.0, 10.0, 15.0], ang)
        sps.append((k * 0.25, from_rpy(*np.radians(ang))))
    r = simulate(
        true, preset.design(), Scenario.sequence(sps, duration=duration), SimOptions(noise=excite, seed=1)
    )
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
                    gains_id="x",
                    armed=True,
                    thrust=0.56,
                )
            )


def test_fit_panel_fits_the_latest_recording_and_applies(server, tmp_path, panel_context):
    preset = presets.load("eagle-2018")
    path = tmp_path / "flight.mcap"
    _flight(path, preset)
    session = TuningSession(preset)
    ctx = panel_context(server, session)
    panel = FitPanel(ctx)
    assert not panel.start() and "no recording" in panel.status.content
    ctx.values.recording.set(str(path))  # what the Vehicle panel publishes when a recording stops
    assert panel.start()
    assert panel.wait(30.0)
    assert panel.error is None and panel.result.tau.value == pytest.approx(0.045, rel=0.05)
    assert "tau (ms)" in panel.table.content and "proposed" in panel.table.content
    assert panel.image.image.shape[2] == 3 and panel.image.image.shape[0] > 200
    assert not panel.apply_button.disabled and panel.apply()
    # Applied on top of the loaded preset: the session flies the fitted tau, "modified from" its file.
    assert session.current.params.motor.tau == pytest.approx(0.045, rel=0.05)
    assert session.loaded.meta.name == "eagle-2018" and session.modified()


def test_fit_panel_reports_bad_data(server, tmp_path, panel_context):
    preset = presets.load("eagle-2018")
    path = tmp_path / "hover.mcap"
    _flight(path, preset, duration=8.0, excite=False)
    panel = FitPanel(_ctx(panel_context, server, preset, path))
    assert panel.start() and panel.wait(30.0)
    assert panel.result is None and "cannot fit" in panel.status.content and "excitation" in panel.error
    assert panel.apply_button.disabled and not panel.apply()


def test_fit_panel_fits_an_upload_and_deletes_its_copy(server, tmp_path, panel_context):
    import tempfile

    preset = presets.load("eagle-2018")
    path = tmp_path / "flight.mcap"
    _flight(path, preset, duration=12.0)
    panel = FitPanel(_ctx(panel_context, server, preset, None))
    before = set(os.listdir(tempfile.gettempdir()))
    assert panel.fit_bytes("flight.mcap", path.read_bytes())
    assert panel.wait(30.0) and panel.error is None and panel.result.flight.vehicle == "sim-1"
    left = {n for n in set(os.listdir(tempfile.gettempdir())) - before if n.startswith("eagle-upload-")}
    assert not left
    assert not panel.fit_bytes("junk.mcap", b"junk") or (
        panel.wait(10.0) and "cannot fit" in panel.status.content
    )


def test_an_upload_refused_at_once_keeps_its_refusal_on_the_status_line(server, tmp_path, panel_context):
    # Found reading fit_bytes: it wrote "fitting uploaded ..." after the job had started, so a job
    # that ended at once (here: the app's one worker slot is busy with another panel's fit) could
    # have its "cannot fit" overwritten, and the page said "fitting" for ever. The race needs the
    # job's thread to finish before start() returns, so this guards the outcome rather than
    # reproducing the race every time (it passed on the old code here).
    preset = presets.load("eagle-2018")
    path = tmp_path / "flight.mcap"
    _flight(path, preset, duration=12.0)
    first = FitPanel(_ctx(panel_context, server, preset, path))
    second = FitPanel(_ctx(panel_context, server, preset, None))
    assert first.start()
    try:
        assert second.fit_bytes("flight.mcap", path.read_bytes())
        assert second.wait(10.0)
        assert "cannot fit" in second.status.content and "another upload" in second.status.content
        assert second.error is not None and "fitting" not in second.status.content
    finally:
        first.wait(30.0)
