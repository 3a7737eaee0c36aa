"""The whole path on the real link: a simulated vehicle (true tau 45 ms, I_xx 0.034) over loopback
Zenoh, telemetry recorded to MCAP by the link's Recorder while the tuner steps the reference, fit.

The simulated vehicle publishes its true rates (no gyro noise in the telemetry), so the fit is
close to exact; tests/test_fit.py covers noisy telemetry. About 8 s of real-time flight.
"""

import time

import numpy as np
import pytest

pytest.importorskip("zenoh")
pytest.importorskip("eagle_tuner.link.recorder")

from eagle_tuner.core import gainset as gs_mod  # noqa: E402
from eagle_tuner.core import presets  # noqa: E402
from eagle_tuner.core.quaternion import from_rpy  # noqa: E402
from eagle_tuner.fit import fit, load_mcap  # noqa: E402
from eagle_tuner.link import free_loopback_endpoint  # noqa: E402


def test_fit_from_a_recording_of_the_simulated_vehicle_over_zenoh(tmp_path):
    from eagle_tuner.link.airframe import SimulatedAirframe
    from eagle_tuner.link.config import LinkConfig
    from eagle_tuner.link.recorder import Recorder
    from eagle_tuner.link.tuner import TunerClient
    from eagle_tuner.link.vehicle import VehicleNode

    preset = presets.load("eagle-2018")
    true = preset.params.replace("motor.tau", 0.045).replace("airframe.Ixx", 0.034)
    d = preset.design()
    ep = free_loopback_endpoint()
    node = VehicleNode(
        SimulatedAirframe(true, fs=d.fs, seed=0, noise=True),
        gs_mod.build(d, preset="eagle-2018", author="test"),
        name="sim-1",
        link=LinkConfig(listen=(ep,)),
        # the vehicle believes the preset (its configured model); the plant it flies is the truth
        model=gs_mod.VehicleModel.from_params(preset.params, d.fs, source="preset eagle-2018"),
    )
    node.start()
    client = stream = None
    path = tmp_path / "flight.mcap"
    try:
        client = TunerClient(LinkConfig(connect=(ep,)))
        assert client.wait_for_vehicle("sim-1", 10.0)
        stream = client.subscribe_telemetry("sim-1", capacity=100_000)
        # a few disarmed samples first (about 0.3 s of them): the loader keeps the armed stretch
        assert stream.wait_for(70, 10.0)
        client.arm("sim-1")
        rng = np.random.default_rng(0)
        ang = np.zeros(3)
        with Recorder(path) as rec:
            t0 = time.monotonic()
            while time.monotonic() - t0 < 8.0:
                ang = np.where(rng.random(3) < 0.5, rng.uniform(-1, 1, 3) * [10.0, 10.0, 15.0], ang)
                client.set_reference("sim-1", from_rpy(*np.radians(ang)))
                end = time.monotonic() + 0.25
                while time.monotonic() < end:
                    for tm in stream.drain():
                        rec.write_telemetry(tm)
                    time.sleep(0.01)
            time.sleep(0.1)
            for tm in stream.drain():
                rec.write_telemetry(tm)
        lost = stream.stats().lost
    finally:
        if stream is not None:
            stream.close()
        if client is not None:
            client.close()
        node.close()
    if lost:
        pytest.skip(f"{lost} telemetry samples lost on a loaded machine: a gap the fit (rightly) refuses")
    fl = load_mcap(path)
    assert fl.vehicle == "sim-1" and "armed samples" in fl.source and fl.fs == pytest.approx(238.0)
    r = fit(fl, preset.params, fs=preset.control.fs)
    assert r.tau.value == pytest.approx(0.045, rel=0.02)
    assert r.inertia[0].value == pytest.approx(0.034, rel=0.02)
    assert r.inertia[1].value == pytest.approx(0.034, rel=0.02)
    assert np.all(r.prediction.rms_fit < 0.2 * r.prediction.rms_preset)
