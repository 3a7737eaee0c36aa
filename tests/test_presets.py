"""Preset files: shipped presets, errors that name file and field, atomic saving, round trip."""

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from eagle_tuner.core.presets import (
    Preset,
    PresetError,
    PresetMeta,
    PresetStore,
    builtin_root,
    dumps,
    loads,
)

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def store(tmp_path):
    return PresetStore(tmp_path / "user", readonly=(builtin_root(),))


def test_shipped_presets_design_stably(store):
    names = {(e.group, e.name) for e in store.entries()}
    assert {("eagle", "eagle-2018"), ("eagle", "first-flight"), ("eagle", "aggressive")} <= names
    for e in store.entries():
        d = store.load(f"{e.group}/{e.name}").design()
        assert d.spectral_radius < 1 and d.observer_spectral_radius < 1


def test_eagle_2018_has_the_teams_weights(store):
    p = store.load("eagle-2018")
    assert p.control.weights.Q[0] == pytest.approx(139.6245112700232)
    assert p.control.weights.R.tolist() == [8.0, 8.0, 8.0]
    assert p.params.airframe.Ixx == 0.0321 and p.params.motor.V_max == 11.1
    assert p.observer.process.tolist() == [1e-4, 1e-4, 1e-6]


def test_round_trip_is_identical_in_meaning(store):
    p = store.load("eagle-2018")
    q = p.with_meta(name="copy", group="group-3", author="me")
    path = store.save(q)
    assert path == store.root / "group-3" / "copy.toml"
    r = store.load("group-3/copy")
    assert r.same_meaning(q)
    assert dumps(r) == dumps(q)
    np.testing.assert_array_equal(r.design().K, p.design().K)


def test_unknown_keys_and_sections_are_errors_that_name_the_file(tmp_path):
    text = (builtin_root() / "eagle" / "eagle-2018.toml").read_text()
    for bad, field in [
        (text.replace("tau = 0.035", "tau = 0.035\ncolour = 1"), "motor.colour"),
        (text + "\n[extras]\nx = 1\n", "extras"),
        (text.replace("tau = 0.035", "tau = -0.035"), "motor.tau"),
        (text.replace("Ixx = 0.0321", 'Ixx = "big"'), "airframe.Ixx"),
        (text.replace('form = "predictor"', 'form = "magic"'), "observer.form"),
        (text.replace("R = [8.0, 8.0, 8.0]", "R = [8.0, 8.0]"), "control.R"),
        (text.replace('name = "eagle-2018"', 'name = "../../etc"'), "meta.name"),
        (text.replace("[motor]", "[motor"), "toml"),
    ]:
        path = tmp_path / "bad.toml"
        path.write_text(bad)
        with pytest.raises(PresetError) as e:
            loads(bad, path=path)
        assert e.value.field == field, (field, str(e.value))
        assert str(path) in str(e.value)


@pytest.mark.parametrize("name", ["../evil", "a/b", ".hidden", "", "x" * 65, "..", "a\\b"])
def test_save_refuses_names_that_escape(store, name):
    with pytest.raises(PresetError):
        store.save(Preset(meta=PresetMeta(name=name)) if False else Preset().with_meta(name=name))
    assert not list(store.root.parent.rglob("*evil*"))


def test_save_is_atomic_and_does_not_overwrite_by_default(store):
    p = Preset().with_meta(name="mine", group="g1")
    path = store.save(p)
    before = path.read_text()
    with pytest.raises(PresetError):
        store.save(p.with_meta(description="changed"))
    assert path.read_text() == before
    store.save(p.with_meta(description="changed"), overwrite=True)
    assert "changed" in path.read_text()
    assert not [f for f in path.parent.iterdir() if f.name.endswith(".tmp")]


def test_unknown_and_ambiguous_names(store):
    with pytest.raises(PresetError) as e:
        store.load("does-not-exist")
    assert "eagle/eagle-2018" in e.value.expected
    store.save(Preset().with_meta(name="eagle-2018", group="group-7"))
    with pytest.raises(PresetError):
        store.load("eagle-2018")  # two groups have it
    assert store.load("group-7/eagle-2018").meta.group == "group-7"


def test_presets_ship_inside_a_non_editable_wheel(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    wheel = next(tmp_path.glob("eagle_tuner-*.whl"))
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        assert "eagle_tuner/_data/presets/eagle/eagle-2018.toml" in names
        # the page's assets too: the quadcopter GLBs and the frame cap script
        assert {
            "eagle_tuner/_data/web_assets/quadcopter_body.glb",
            "eagle_tuner/_data/web_assets/frame_cap.js",
        } <= set(names)
        z.extractall(tmp_path / "site")
    env = dict(os.environ, PYTHONPATH=str(tmp_path / "site"), EAGLE_TUNER_PRESETS=str(tmp_path / "user"))
    code = (
        "import eagle_tuner.core.presets as p; r = p.builtin_root(); assert '_data' in str(r), r; "
        "from eagle_tuner.app.assets import read_asset; assert b'__eagleFrameCap' in read_asset('frame_cap.js'); "
        "print(p.load('eagle-2018').design().spectral_radius)"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120
    )
    assert res.returncode == 0, res.stderr
    assert 0 < float(res.stdout) < 1


# -- a preset file is untrusted input -------------------------------------------

SECRET = "hunter2-do-not-print"


def _cli_design(env_root, ref):
    env = dict(os.environ, EAGLE_TUNER_PRESETS=str(env_root))
    return subprocess.run(
        [sys.executable, "-m", "eagle_tuner", "design", "--preset", ref],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        cwd=str(ROOT),
    )


def test_symlinks_out_of_the_presets_folder_are_refused_without_echoing_the_target(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "secret.toml").write_text(f'token = "{SECRET}"\n')
    root = tmp_path / "presets"
    (root / "g").mkdir(parents=True)
    (root / "g" / "leak.toml").symlink_to(outside / "secret.toml")
    (root / "linked").symlink_to(outside, target_is_directory=True)
    store = PresetStore(root, readonly=())
    for ref in ("g/leak", "linked/secret"):
        with pytest.raises(PresetError) as e:
            store.load(ref)
        assert e.value.field == "file" and SECRET not in str(e.value) and "outside" not in str(e.value)
        p = _cli_design(root, ref)
        assert p.returncode == 2 and SECRET not in p.stderr + p.stdout and p.stderr.count("\n") == 1, p.stderr
    # even a file that is not a preset never has its values echoed
    with pytest.raises(PresetError) as e:
        loads(f'token = "{SECRET}"\n', path="x.toml")
    assert SECRET not in str(e.value)


@pytest.mark.parametrize(
    "body, field",
    [
        ("[control]\nQ = " + "[" * 100_000 + "]" * 100_000, "toml"),  # RecursionError before
        ("[control]\nQ = [" + ", ".join(["1.0"] * 40_000) + "]", "control.Q"),  # 200 KB array
        ("[control]\nQ = [" + ", ".join(["1.0"] * 2_000_000) + "]", "file"),  # 10 MB: a 12 MB message before
        ("[airframe]\nmass = " + "9" * 400, "airframe.mass"),  # OverflowError before
        ("[control]\nR = [" + "9" * 400 + ", 1, 1]", "control.R[0]"),
        ("[control]\nQ = [[1.0, 2.0]]", "control.Q[0]"),
        ('[meta]\ndescription = "' + "d" * 5000 + '"', "meta.description"),
    ],
    ids=["deep", "long-array", "10MB", "digits", "digits-in-array", "nested", "long-text"],
)
def test_hostile_values_are_short_one_line_errors_naming_file_and_field(tmp_path, body, field):
    root = tmp_path / "presets"
    (root / "g").mkdir(parents=True)
    path = root / "g" / "bad.toml"
    path.write_text(body)
    with pytest.raises(PresetError) as e:
        PresetStore(root, readonly=()).load("g/bad")
    assert e.value.field == field, str(e.value)[:300]
    assert str(path) in str(e.value) and len(str(e.value)) < 400
    p = _cli_design(root, "g/bad")
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "Traceback" not in p.stderr, p.stderr[-500:]
    assert len(p.stderr) < 500


def test_weights_that_overflow_the_riccati_equations_are_a_design_error(tmp_path):
    from eagle_tuner.core.design import DesignError

    text = (builtin_root() / "eagle" / "eagle-2018.toml").read_text()
    q = "Q = [" + ", ".join(["1e308"] * 9) + "]"
    lines = [q if line.startswith("Q = ") else line for line in text.splitlines()]
    root = tmp_path / "presets"
    (root / "g").mkdir(parents=True)
    (root / "g" / "big.toml").write_text("\n".join(lines))
    preset = PresetStore(root, readonly=()).load("g/big")
    with pytest.raises(DesignError) as e:  # LinAlgError before
        preset.design()
    assert e.value.field == "control.Q"
    p = _cli_design(root, "g/big")
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "control.Q" in p.stderr, p.stderr[-500:]
