"""Model fit (eagle_tuner/fit): a simulated vehicle whose true tau and I_xx differ from the preset."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from eagle_tuner.core import presets
from eagle_tuner.core.quaternion import from_rpy
from eagle_tuner.fit import FitError, fit, from_arrays, load_mcap, plot, proposal, table
from eagle_tuner.sim import Scenario, SimOptions, simulate

TRUE_TAU, TRUE_IXX = 0.045, 0.034  # the preset says 0.035 s and 0.0321 kg m^2
GYRO_STD = np.sqrt(0.005)  # the preset's gyro variance


def _random_steps(rng, duration, every=0.25):
    """A new setpoint every 0.25 s; each axis moves with probability 1/2 (+-10, +-10, +-15 deg)."""
    ang, sps = np.zeros(3), []
    for k in range(int(duration / every)):
        ang = np.where(rng.random(3) < 0.5, rng.uniform(-1, 1, 3) * [10.0, 10.0, 15.0], ang)
        sps.append((k * every, from_rpy(*np.radians(ang))))
    return Scenario.sequence(sps, duration=duration)


@pytest.fixture(scope="module")
def eagle():
    return presets.load("eagle-2018")


@pytest.fixture(scope="module")
def recorded(eagle):
    """30 s of flight of the true vehicle under the preset's controller, with sensor noise in the loop
    and independent gyro noise on the recorded rates."""
    true = eagle.params.replace("motor.tau", TRUE_TAU).replace("airframe.Ixx", TRUE_IXX)
    rng = np.random.default_rng(0)
    r = simulate(true, eagle.design(), _random_steps(rng, 30.0), SimOptions(noise=True, seed=0))
    assert r.verdict == "stable"
    w = r.omega + rng.standard_normal(r.omega.shape) * GYRO_STD
    return {"t": r.t, "u": r.u, "q": r.q, "w": w, "n_hat": r.xhat[:, 6:9], "q_ref": r.q_ref, "true": true}


@pytest.fixture(scope="module")
def result(eagle, recorded):
    fl = from_arrays(*(recorded[k] for k in ("t", "u", "q", "w", "n_hat")))
    return fit(fl, eagle.params)


def test_fit_recovers_tau_and_inertias_within_5_percent(result, recorded):
    assert result.tau.value == pytest.approx(TRUE_TAU, rel=0.05)
    assert result.inertia[0].value == pytest.approx(TRUE_IXX, rel=0.05)
    assert result.inertia[1].value == pytest.approx(0.0340, rel=0.05)
    assert result.inertia[2].value == pytest.approx(0.0575, rel=0.05)
    # the intervals are honest here (sensor noise only) and exclude the preset's wrong values
    assert result.tau.lo <= TRUE_TAU <= result.tau.hi and not result.tau.lo <= 0.035 <= result.tau.hi
    assert result.inertia[0].lo <= TRUE_IXX <= result.inertia[0].hi and result.inertia[0].lo > 0.0321
    true_gn = recorded["true"].derived.Gamma_n
    for j in range(3):
        assert result.Gamma_n[j].value == pytest.approx(true_gn[j], rel=0.05)
    assert result.Gamma_u[0].value == 0.0 and result.Gamma_u[2].value == pytest.approx(
        recorded["true"].derived.Gamma_u[2], rel=0.05
    )


def test_held_out_prediction_beats_the_preset_and_the_hold(result):
    p = result.prediction
    assert p.horizon_s == pytest.approx(24 / 238)
    assert np.all(p.rms_fit < p.rms_preset) and np.all(p.rms_fit < 0.5 * p.rms_hold)
    # at the noise floor: two independent gyro samples' noise
    assert np.all(p.rms_fit < 1.2 * np.sqrt(2) * GYRO_STD)
    assert result.test_samples > 1500 and p.measured.shape == p.fit.shape


def test_proposal_table_and_plot(result, eagle, tmp_path):
    prop = proposal(result, eagle)
    # Iyy and Izz are the preset's own (true) values: the flight agrees, so no no-op proposal
    assert set(prop.changes) == {"motor.tau", "airframe.Ixx"}, prop.changes
    assert "the flight agrees with 0.034 kg m^2" in prop.kept["airframe.Iyy"]
    assert prop.preset.params.motor.tau == pytest.approx(TRUE_TAU, rel=0.05)
    assert prop.preset.params.airframe.Ixx == pytest.approx(TRUE_IXX, rel=0.05)
    tight = proposal(result, eagle, max_rel_ci=1e-6)
    assert not tight.changes and "motor.tau" in tight.kept and tight.preset.params == eagle.params
    store = presets.PresetStore(tmp_path, readonly=())
    store.save(prop.preset.with_meta(name="fitted", group="g"))
    assert store.load("g/fitted").params.motor.tau == prop.preset.params.motor.tau
    text = table(result)
    assert "tau" in text and "ms" in text and "kg m^2" in text and "held-out" in text
    png = tmp_path / "fit.png"
    plot(result, png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20000
    json.dumps(result.as_dict())


def test_bad_data_gives_clear_errors_not_numbers(eagle, recorded):
    r = recorded
    args = [r[k] for k in ("t", "u", "q", "w", "n_hat")]
    short = [a[: int(3 * 238)] for a in args]
    with pytest.raises(FitError) as e:
        from_arrays(*short)
    assert e.value.field == "t" and "at least 5 s" in e.value.expected
    w = r["w"].copy()
    w[100, 1] = np.nan
    with pytest.raises(FitError) as e:
        from_arrays(r["t"], r["u"], r["q"], w, r["n_hat"])
    assert e.value.field == "w[100]" and "finite" in e.value.expected
    seq = np.arange(len(r["t"]))
    seq[500:] += 3
    with pytest.raises(FitError) as e:
        from_arrays(*args, seq=seq)
    assert e.value.field == "seq[500]" and "3 sample(s) lost" in e.value.expected
    with pytest.raises(FitError) as e:
        from_arrays(*args, seq=4 * np.arange(len(r["t"])))
    assert e.value.field == "seq" and "decimated" in e.value.expected
    t = r["t"].copy()
    t[200:] += 0.05
    with pytest.raises(FitError) as e:
        from_arrays(t, *args[1:])
    assert e.value.field == "t[200]" and "uniform" in e.value.expected
    with pytest.raises(FitError) as e:
        from_arrays(r["t"], r["u"][:, :2], r["q"], r["w"], r["n_hat"])
    assert e.value.field == "u.shape"
    hover = from_arrays(r["t"], np.zeros_like(r["u"]), r["q"], r["w"], r["n_hat"])
    with pytest.raises(FitError) as e:
        fit(hover, eagle.params)
    assert e.value.field == "u[x]" and "excitation" in e.value.expected
    with pytest.raises(FitError) as e:
        fit(from_arrays(*args), eagle.params, model="magic")
    assert e.value.field == "model"
    every4 = from_arrays(
        *(a[::4] for a in args)
    )  # decimated by 4 with seq renumbered, as a decimating vehicle does
    with pytest.raises(FitError) as e:
        fit(every4, eagle.params, fs=238.0)
    assert e.value.field == "fs" and e.value.value == pytest.approx(59.5) and "238 Hz" in e.value.expected


def test_free_model_finds_no_roll_pitch_feedthrough(eagle, recorded):
    fl = from_arrays(*(recorded[k] for k in ("t", "u", "q", "w", "n_hat")))
    r = fit(fl, eagle.params, model="free")
    for j in (0, 1):  # (2.2f): k4 = 0 on x and y, so Gamma_u,x = Gamma_u,y = 0 should be inside the intervals
        g = r.Gamma_u[j]
        assert g.lo <= 0.0 <= g.hi and g.hi - g.lo < 20.0
    assert r.tau.value == pytest.approx(TRUE_TAU, rel=0.05)


def _record(path, recorded, vehicles=("sim-1",), drop=None, armed=True):
    from eagle_tuner.link.recorder import Recorder
    from eagle_tuner.protocol.messages import Telemetry

    r = recorded
    with Recorder(path, prefix="eagle") as rec:
        for k in range(len(r["t"])):
            if drop is not None and k == drop:
                continue
            for v in vehicles:
                rec.write_telemetry(
                    Telemetry(
                        vehicle=v,
                        seq=1000 + k,
                        t=float(r["t"][k]),
                        q=tuple(r["q"][k]),
                        w=tuple(r["w"][k]),
                        n_hat=tuple(r["n_hat"][k]),
                        u=tuple(r["u"][k]),
                        q_ref=tuple(r["q_ref"][k]),
                        gains_id="abc",
                        armed=armed,
                        thrust=0.56,
                        recv=1.7e9 + float(r["t"][k]),
                    )
                )


def test_mcap_from_the_link_recorder_end_to_end(eagle, recorded, result, tmp_path):
    pytest.importorskip("eagle_tuner.link.recorder")
    path = tmp_path / "flight.mcap"
    _record(path, recorded)
    fl = load_mcap(path)
    assert fl.vehicle == "sim-1" and len(fl) == len(recorded["t"]) and fl.seq[0] == 1000
    assert np.array_equal(fl.w, recorded["w"])
    again = fit(fl, eagle.params)
    assert again.tau.value == pytest.approx(result.tau.value, rel=1e-9)
    # the CLI on the same file, with the figure and a saved preset
    env = dict(os.environ, EAGLE_TUNER_PRESETS=str(tmp_path / "presets"))
    png = tmp_path / "q.png"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "eagle_tuner",
            "fit",
            str(path),
            "--preset",
            "eagle-2018",
            "--plot",
            str(png),
            "--save",
            "fitted",
            "--group",
            "t",
            "--json",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["tau"]["value"] == pytest.approx(result.tau.value, rel=1e-9)
    assert png.is_file() and (tmp_path / "presets" / "t" / "fitted.toml").is_file()
    assert out["proposal"]["changes"]["motor.tau"]["old"] == 0.035


def test_mcap_errors(recorded, tmp_path):
    pytest.importorskip("eagle_tuner.link.recorder")
    two = tmp_path / "two.mcap"
    sub = {k: v[:1300] for k, v in recorded.items() if k != "true"}
    _record(two, sub, vehicles=("a", "b"))
    with pytest.raises(FitError) as e:
        load_mcap(two)
    assert e.value.field == "vehicle" and "['a', 'b']" in e.value.expected
    assert load_mcap(two, vehicle="b").vehicle == "b"
    gap = tmp_path / "gap.mcap"
    _record(gap, sub, drop=700)
    with pytest.raises(FitError) as e:
        load_mcap(gap)
    assert e.value.field == "seq[700]"
    ground = tmp_path / "ground.mcap"
    _record(ground, sub, armed=False)
    with pytest.raises(FitError) as e:
        load_mcap(ground)
    assert e.value.field == "armed" and e.value.value == "0 of 1300 samples"
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(FitError) as e:
        load_mcap(junk)
    assert e.value.field == "recording"
    env = dict(os.environ, EAGLE_TUNER_PRESETS=str(tmp_path))
    p = subprocess.run(
        [sys.executable, "-m", "eagle_tuner", "fit", str(gap)],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert p.returncode == 2 and p.stderr.startswith(f"eagle-tuner: error: fit: {gap}: seq[700]")
    assert p.stderr.count("\n") == 1


def test_a_one_sample_computation_delay_is_found_not_absorbed_into_tau(eagle, recorded):
    rng = np.random.default_rng(2)
    r = simulate(
        recorded["true"], eagle.design(), _random_steps(rng, 30.0), SimOptions(noise=True, seed=2, delay=True)
    )
    fl = from_arrays(r.t, r.u, r.q, r.omega + rng.standard_normal(r.omega.shape) * GYRO_STD, r.xhat[:, 6:9])
    auto = fit(fl, eagle.params)
    assert auto.delay_samples == 1
    assert auto.tau.value == pytest.approx(TRUE_TAU, rel=0.05)
    assert auto.inertia[0].value == pytest.approx(TRUE_IXX, rel=0.05)
    blind = fit(fl, eagle.params, delay=0)  # unmodelled, the delay lands in tau (about +20 % here)
    assert blind.tau.value > 1.1 * TRUE_TAU
    with pytest.raises(FitError) as e:
        fit(fl, eagle.params, delay=-1)
    assert e.value.field == "delay"


# -- a recording is untrusted input --------------------------------------


def _fit_cli(path, tmp_path):
    """`eagle-tuner fit PATH` in a child: (exit code, stderr, stdout)."""
    env = dict(os.environ, EAGLE_TUNER_PRESETS=str(tmp_path))
    p = subprocess.Popen(
        [sys.executable, "-m", "eagle_tuner", "fit", str(path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    out, err = p.communicate(timeout=120)
    return p.returncode, err, out


def _raw_mcap(path, records):
    """A complete MCAP file of hand-made records (magic, header, records, data end, footer, magic)."""
    from mcap.data_stream import RecordBuilder
    from mcap.records import DataEnd, Footer, Header
    from mcap.writer import MCAP0_MAGIC

    b = RecordBuilder()
    Header(profile="", library="test").write(b)
    for r in records:
        r.write(b)
    DataEnd(data_section_crc=0).write(b)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(b)
    path.write_bytes(MCAP0_MAGIC + b.end() + MCAP0_MAGIC)


def _bomb_chunk(declared):
    """1 GiB of zeros through zstd (about 33 KB), in a chunk that declares ``declared`` bytes."""
    import zstandard
    from mcap.records import Chunk

    c = zstandard.ZstdCompressor(level=3).compressobj()
    zero = bytes(1 << 20)
    data = b"".join(c.compress(zero) for _ in range(1024)) + c.flush()
    assert len(data) < 64 << 10
    return Chunk(
        compression="zstd",
        data=data,
        message_start_time=0,
        message_end_time=0,
        uncompressed_crc=0,
        uncompressed_size=declared,
    )


def test_a_zip_bomb_is_refused_quickly_in_small_memory(tmp_path):
    """A 33 KB MCAP inflating to 1 GiB made `fit` run > 90 s at 1.1 GB."""
    import resource
    import time

    honest = tmp_path / "bomb.mcap"
    _raw_mcap(honest, [_bomb_chunk(1 << 30)])
    liar = tmp_path / "liar.mcap"
    _raw_mcap(liar, [_bomb_chunk(1000)])  # declares 1000 bytes, inflates to 1 GiB
    for path in (honest, liar):
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        t0 = time.monotonic()
        with pytest.raises(FitError) as e:
            load_mcap(path)
        elapsed = time.monotonic() - t0
        grown = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
        assert e.value.field == "recording" and "declare" in str(e.value), e.value
        assert grown < 50, f"peak RSS grew {grown:.0f} MB"  # a full inflate would add 1024 MB
        print(f"{path.name}: refused in {elapsed * 1e3:.1f} ms, peak RSS +{grown:.1f} MB")
    rc, err, _ = _fit_cli(honest, tmp_path)
    assert rc == 2 and err.count("\n") == 1 and "bomb.mcap" in err, err


def _mcap_of_messages(path, datas):
    from mcap.writer import CompressionType, Writer

    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start()
        sid = w.register_schema("eagle.telemetry/1", "jsonschema", b"{}")
        ch = w.register_channel("eagle/sim-1/telemetry", "json", sid)
        for i, d in enumerate(datas):
            w.add_message(ch, log_time=i, publish_time=i, data=d, sequence=i)
        w.finish()


def _good(k, **over):
    m = {
        "schema": "eagle.telemetry/1",
        "seq": k,
        "t": k / 238,
        "u": [0.0, 0.0, 0.0],
        "q": [1.0, 0.0, 0.0, 0.0],
        "w": [0.0, 0.0, 0.0],
        "n_hat": [0.0, 0.0, 0.0],
        "armed": True,
    }
    m.update(over)
    return json.dumps(m).encode()


@pytest.mark.parametrize(
    "bad, field",
    [
        (b"[" * 30_000 + b"]" * 30_000, "eagle/sim-1/telemetry[5]"),  # deep JSON
        (_good(5, seq="5"), "eagle/sim-1/telemetry[5].seq"),
        (_good(5, seq=[5]), "eagle/sim-1/telemetry[5].seq"),
        (_good(5, seq=1e30), "eagle/sim-1/telemetry[5].seq"),
        (_good(5, seq=10**400), "eagle/sim-1/telemetry[5].seq"),
        (_good(5, u=[10**400, 0, 0]), "eagle/sim-1/telemetry[5].u"),
    ],
    ids=["deep-json", "seq-string", "seq-list", "seq-1e30", "seq-400-digits", "u-400-digits"],
)
def test_bad_messages_are_one_line_errors_naming_the_field(tmp_path, bad, field):
    path = tmp_path / "bad.mcap"
    _mcap_of_messages(path, [_good(k) for k in range(5)] + [bad] + [_good(k) for k in range(6, 2000)])
    with pytest.raises(FitError) as e:
        load_mcap(path)
    assert e.value.field == field and len(str(e.value)) < 300
    rc, err, _ = _fit_cli(path, tmp_path)
    assert rc == 2 and err.count("\n") == 1 and "bad.mcap" in err and "Traceback" not in err, err


def test_a_bit_flipped_chunk_is_a_one_line_error(recorded, tmp_path):
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    path = tmp_path / "flip.mcap"
    _record(path, {k: v[:2500] for k, v in recorded.items() if k != "true"})
    ends = []
    with open(path, "rb") as f:
        for rec in StreamReader(f, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                ends.append(f.tell())
    data = bytearray(path.read_bytes())
    for k in range(200, 260):  # inside the first chunk's compressed data
        data[ends[0] - k] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(FitError) as e:
        load_mcap(path)
    assert len(str(e.value)) < 300
    rc, err, _ = _fit_cli(path, tmp_path)
    assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err, err


def test_a_recording_cut_short_gives_the_recovered_part_with_a_note(recorded, tmp_path):
    """What kill -9 of the recorder leaves: finished chunks, a torn last one, no index."""
    full = tmp_path / "full.mcap"
    _record(full, recorded)
    cut = tmp_path / "cut.mcap"
    data = full.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.7)])
    fl = load_mcap(cut)
    assert "cut short" in fl.source and "recovered" in fl.source
    assert 5.0 <= fl.duration < 30.0 and fl.seq[0] == 1000
    env = dict(os.environ, EAGLE_TUNER_PRESETS=str(tmp_path))
    p = subprocess.run(
        [sys.executable, "-m", "eagle_tuner", "fit", str(cut)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    assert "cut short" in p.stdout.splitlines()[0]
