"""GainSet JSON and the C header for flight firmware (compiled with the system C compiler)."""

import json
import shutil
import subprocess

import numpy as np
import pytest

from eagle_tuner.core import gainset
from eagle_tuner.core.export import c_header, gainset_json
from eagle_tuner.core.presets import load


@pytest.fixture(scope="module")
def gs():
    return gainset.build(load("eagle-2018").design(), preset="eagle-2018", author="ci")


def test_json_export_validates(gs):
    back = json.loads(gainset_json(gs))
    assert gainset.validate(back).id == gs["id"]


@pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler")
@pytest.mark.parametrize("real", ["float", "double"])
def test_c_header_compiles_and_carries_the_numbers(tmp_path, gs, real):
    (tmp_path / "gains.h").write_text(c_header(gs))
    (tmp_path / "main.c").write_text(
        f'#define EAGLE_REAL {real}\n#include <stdio.h>\n#include "gains.h"\n#include "gains.h"\n'
        'int main(void) { printf("%s %s %.17g %d\\n", EAGLE_GAINS_ID, EAGLE_GAINS_PRESET, EAGLE_FS_HZ, EAGLE_NX);\n'
        '  for (int i = 0; i < 3; i++) for (int j = 0; j < 9; j++) printf("%.17g\\n", (double)EAGLE_K[i][j]);\n'
        '  for (int i = 0; i < 9; i++) for (int j = 0; j < 6; j++) printf("%.17g\\n", (double)EAGLE_L[i][j]);\n'
        '  printf("%d\\n", EAGLE_OBSERVER_PREDICTOR); return 0; }\n'
    )
    subprocess.run(
        [
            "cc",
            "-std=c99",
            "-Wall",
            "-Werror",
            "-Wno-unused-const-variable",
            "-o",
            str(tmp_path / "m"),
            str(tmp_path / "main.c"),
        ],
        check=True,
        capture_output=True,
        timeout=60,
    )
    out = subprocess.run([str(tmp_path / "m")], capture_output=True, text=True, check=True).stdout.split()
    assert out[0] == gs["id"] and out[1] == "eagle-2018" and float(out[2]) == 238.0 and out[3] == "9"
    values = np.array(out[4 : 4 + 27 + 54], dtype=float)
    rtol = 1e-7 if real == "float" else 1e-16
    np.testing.assert_allclose(values[:27], np.ravel(gs["K"]), rtol=rtol)
    np.testing.assert_allclose(values[27:], np.ravel(gs["L"]), rtol=rtol)
    assert out[-1] == "1"
