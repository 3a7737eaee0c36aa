"""`eagle-tuner design` and `eagle-tuner export` as a user runs them (real subprocesses)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from eagle_tuner.core import gainset


def run(*args, timeout=120):
    return subprocess.run(
        [sys.executable, "-m", "eagle_tuner", *args], capture_output=True, text=True, timeout=timeout
    )


def test_design_json_has_the_documented_keys():
    r = run("design", "--preset", "eagle-2018", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for key in (
        "n_h",
        "k1",
        "k2",
        "Gamma_n",
        "Gamma_u",
        "Ad",
        "Bd",
        "Cd",
        "K",
        "L",
        "observer",
        "spectral_radius",
    ):
        assert key in d
    assert d["k1"] == pytest.approx(116.55)
    assert np.array(d["K"]).shape == (3, 9) and np.array(d["L"]).shape == (9, 6)
    assert 0 < d["spectral_radius"] < 1


def test_set_overrides_change_the_design():
    base = json.loads(run("design", "--json").stdout)
    r = run(
        "design", "--json", "--set", "motor.tau=0.045", "--set", "control.Q[0]=500", "--set", "control.R=4"
    )
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["k2"] == pytest.approx(1 / 0.045)
    assert d["K"][0][0] > base["K"][0][0] and d["K"][1][1] != base["K"][1][1]


def test_human_output_has_units():
    r = run("design")
    assert r.returncode == 0
    for text in ("rps", "Hz", "spectral radius", "phase margin", "K (3x9)"):
        assert text in r.stdout


@pytest.mark.parametrize(
    "args",
    [
        ["design", "--set", "motor.tau=-1"],
        ["design", "--set", "motor.tau=abc"],
        ["design", "--set", "nonsense"],
        ["design", "--set", "control.Q=1,2"],
        ["design", "--set", "warp.drive=9"],
        ["design", "--preset", "no-such-preset"],
        ["export", "--format", "pdf"],
        ["no-such-command"],
        ["design", "--bogus-flag"],
    ],
)
def test_bad_arguments_give_one_line_and_exit_2(args):
    r = run(*args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "error" in lines[0] and "Traceback" not in r.stderr


def test_export_json_and_c_header(tmp_path):
    out = tmp_path / "gains.json"
    r = run("export", "--preset", "eagle-2018", "--format", "json", "-o", str(out))
    assert r.returncode == 0, r.stderr
    gs = json.loads(out.read_text())
    assert gainset.validate(gs).id == gs["id"] == gainset.gainset_id(gs)
    h = run("export", "--format", "c-header")
    assert h.returncode == 0 and f'#define EAGLE_GAINS_ID "{gs["id"]}"' in h.stdout
    r = run("export", "-o", str(tmp_path / "no" / "such" / "dir.json"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
