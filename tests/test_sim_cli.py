"""`eagle-tuner simulate` (eagle_tuner/cli/simulate.py), run in-process and once as a real subprocess."""

import json
import subprocess
import sys

import numpy as np
import pytest

from eagle_tuner.cli import main


def test_metrics_table_and_exit_code(capsys):
    assert main(["simulate", "--q0", "0.02,-0.01,0.005", "--step", "roll:10@0.5", "--no-noise"]) == 0
    out = capsys.readouterr().out
    assert "eagle-2018" in out and "-> stable" in out
    for col in ("rise_s", "overshoot_pct", "settling_s", "sse_deg", "peak_u", "saturated"):
        assert col in out
    roll = next(line for line in out.splitlines() if line.startswith("roll"))
    assert float(roll.split()[1]) == pytest.approx(0.4, abs=0.15)


def test_json_keys_and_shapes(capsys):
    assert (
        main(
            [
                "simulate",
                "--json",
                "--duration",
                "1",
                "--full-state",
                "--seed",
                "3",
                "--set",
                "motor.tau=0.04",
                "--step",
                "yaw:5@0.1",
            ]
        )
        == 0
    )
    data = json.loads(capsys.readouterr().out)
    for key in ("t", "q", "omega", "n", "u", "metrics", "verdict"):
        assert key in data
    assert len(data["t"]) == 239 and np.array(data["q"]).shape == (239, 4)
    assert np.allclose(np.linalg.norm(data["q"], axis=1), 1.0)
    assert data["metrics"]["yaw"]["rise_s"] > 0 and data["metrics"]["roll"]["rise_s"] is None


def test_csv_and_kick(tmp_path, capsys):
    path = tmp_path / "run.csv"
    assert main(["simulate", "--duration", "2", "--kick", "0,0.3,0@1", "--csv", str(path), "--no-noise"]) == 0
    assert "trajectory" in capsys.readouterr().out
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert data.shape == (477, 22)
    assert np.abs(data[data[:, 0] < 1.0, 2:4]).max() == 0.0 and np.abs(data[:, 3]).max() > 1e-3


@pytest.mark.parametrize(
    "argv, text",
    [
        (["--step", "heave:1@2"], "--step"),
        (["--q0", "1,2"], "--q0"),
        (["--duration", "-1"], "duration"),
        (["--substeps", "0"], "substeps"),
        (["--kick", "1,2@x"], "--kick"),
        (["--saturation", "soft"], "saturation"),
        (["--json", "--csv", "x.csv"], "not allowed"),
    ],
)
def test_bad_arguments_one_line_exit_2(capsys, argv, text):
    assert main(["simulate", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert text in err and "\n" not in err and "Traceback" not in err


def test_real_process_bad_argument():
    out = subprocess.run(
        [sys.executable, "-m", "eagle_tuner", "simulate", "--step", "roll:ten@1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_noise_does_not_make_settling_meaningless(capsys):
    """Noise on (the default) reported settling 4.38 s; the response settles at ~0.74 s."""
    assert main(["simulate", "--step", "roll:10@0.5"]) == 0
    out = capsys.readouterr().out
    roll = next(line for line in out.splitlines() if line.startswith("roll")).split()
    assert float(roll[3]) == pytest.approx(0.74, abs=0.02)  # settling_s, as without noise
    assert "metrics on the noise-free twin" in out and "scenario cli: step to roll 10 deg at 0.5 s" in out
    assert "nonlinear verdict: fine" in out
