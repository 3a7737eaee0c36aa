"""The C flight-controller core (eagle_tuner/firmware/c), compiled here with the machine's C compiler
under -std=c99 -Wall -Wextra -Werror, its tests under -fsanitize=address,undefined:

- its control output agrees with the simulator's controller (sim/kernel.py, the loop every
  simulation here flies) on the sensors recorded from a 5 s closed loop with steps that saturate,
  to 1e-12 (double build) and 1e-5 (float build) of the largest |u|, for both observer forms;
  the same sources cross-built for armhf (a Cortex-A9 flight computer, run under qemu-arm) agree too;
- it builds for a Cortex-M4F (arm-none-eabi-gcc, newlib) and its code and RAM are bounded;
- its spectral radius is every eigenvalue's (numpy's to 1e-9 of the matrix's norm) and decides
  stability as core.gainset.validate does, also within 1e-9 of the unit circle;
- nothing thrown at it traps a floating-point exception, trips a sanitizer or flies a set it did
  not accept (tests/c/fc_fuzz.c).
"""

from __future__ import annotations

import re
import shutil
import struct
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from eagle_tuner.core import gainset, presets
from eagle_tuner.core.params import MOTOR_MIX
from eagle_tuner.firmware import FirmwareConfig, build, compile, write
from eagle_tuner.sim import Scenario, SimOptions, kernel
from eagle_tuner.sim.runner import prepare

HERE = Path(__file__).resolve().parent / "c"
SAN = ("-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all")
ARMHF = "arm-linux-gnueabihf-gcc"
M4 = "arm-none-eabi-gcc"
M4_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-Os")

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler (CI installs gcc)")


def _need(tool: str) -> None:
    if shutil.which(tool) is None:
        pytest.skip(f"needs {tool} (.ci/run installs it)")


def _design(form: str):
    p = presets.load("eagle-2018")
    p = replace(p, observer=replace(p.observer, form=form))
    return p, p.design()


@pytest.fixture(scope="module", params=["predictor", "current"])
def firmware(request, tmp_path_factory):
    """The sources written with the eagle-2018 design in one observer form: (dir, preset, design)."""
    p, d = _design(request.param)
    gs = gainset.build(d, preset=p.meta.name, author="test")
    out = tmp_path_factory.mktemp(f"fw-{request.param}")
    write(out, FirmwareConfig.from_params(p.params, gs))
    shutil.copy(HERE / "fc_replay.c", out)
    shutil.copy(HERE / "fc_fuzz.c", out)
    shutil.copy(HERE / "rho_check.c", out)
    return out, p, d


def _recorded_loop(p, d):
    """A 5 s closed loop of the simulator (noise, three steps that saturate u): the sensors as a
    board gives them (q with q0 >= 0, gyro), the references, the initial estimate and its u."""
    sc = Scenario.steps([("roll", 30.0, 0.5), ("pitch", -20.0, 2.0), ("yaw", 40.0, 3.0)], duration=5.0)
    pr = prepare(p.params, d, sc, SimOptions(noise=True, saturation="both", seed=3))
    n = pr.t.size
    X, XH, U, S = np.empty((n, 10)), np.empty((n, 9)), np.empty((n, 3)), np.zeros(n, dtype=np.uint8)
    rows, diverged = kernel.run(
        pr.x0, pr.xh0, pr.ctrl, pr.pc, pr.obs, pr.sat, pr.delay, pr.substeps, pr.Ts, pr.omega_limit,
        pr.qref, pr.noise, pr.torque, X, XH, U, S,
    )  # fmt: skip
    assert rows == n and not diverged
    s = np.where(X[:, 0] >= 0, 1.0, -1.0)
    q = np.column_stack([s * X[:, 0], s[:, None] * X[:, 1:4] + pr.noise[:, 0:3]])
    gyro = X[:, 4:7] + pr.noise[:, 3:6]
    stdin = (
        b"EGR1"
        + struct.pack("<I", n)
        + pr.xh0.astype("<f8").tobytes()
        + np.column_stack([q, gyro, pr.qref]).astype("<f8").tobytes()
    )
    return stdin, U, XH, S


def _replay(cmd: list[str], stdin: bytes) -> np.ndarray:
    r = subprocess.run(cmd, input=stdin, capture_output=True, timeout=120)
    assert r.returncode == 0, r.stderr.decode(errors="replace")[-2000:]
    return np.frombuffer(r.stdout, dtype="<f8").reshape(-1, 11)


REPLAY = ("eagle_fc.c", "eagle_check.c", "eagle_sha256.c", "fc_replay.c")


def test_the_core_flies_as_the_simulator_does_on_a_recorded_closed_loop(firmware):
    directory, p, d = firmware
    stdin, U, XH, S = _recorded_loop(p, d)
    peak = np.max(np.abs(U))
    assert S.any() and peak > 0.09  # the run saturates: the clamps are exercised too
    builds = []
    for real, tol in (("double", 1e-12), ("float", 1e-5)):
        host = compile(directory, directory / f"replay-{real}", sources=REPLAY, real=real, flags=SAN)
        builds.append((f"host {real} (sanitizers)", [str(host)], tol))
    if shutil.which(ARMHF) and shutil.which("qemu-arm"):
        for real, tol in (("double", 1e-12), ("float", 1e-5)):
            arm = compile(directory, directory / f"replay-armhf-{real}", sources=REPLAY, real=real, cc=ARMHF)
            builds.append(
                (f"armhf {real} (qemu-arm)", ["qemu-arm", "-L", "/usr/arm-linux-gnueabihf", str(arm)], tol)
            )
    else:
        pytest.fail(f"needs {ARMHF} and qemu-user (.ci/run installs them)")
    for what, cmd, tol in builds:
        out = _replay(cmd, stdin)
        err = np.max(np.abs(out[:, 0:3] - U)) / peak
        assert err <= tol, f"{what}: max |u_c - u_python| = {err:.3g} of max |u| (tolerance {tol:g})"
        assert np.array_equal(out[:, 10].astype(np.uint8), S), f"{what}: saturation flags differ"
        n_err = np.max(np.abs(out[:, 3:6] - XH[:, 6:9])) / max(np.max(np.abs(XH[:, 6:9])), 1e-300)
        assert n_err <= 100 * tol, f"{what}: n_hat differs by {n_err:.3g}"
        thr = p.params.derived.u_hover + out[:, 0:3] @ MOTOR_MIX.T
        assert np.allclose(out[:, 6:10], np.clip(thr, 0.0, 1.0), atol=1e-6), f"{what}: motor mixing"


def test_every_source_compiles_clean_in_c99_with_warnings_as_errors(firmware, tmp_path):
    directory, _, _ = firmware
    for real in ("float", "double"):
        compile(directory, tmp_path / f"objs-{real}", sources=build.CORE + build.HOST + build.MCU, real=real,
                flags=("-Wpedantic" if real == "double" else "-Wshadow",), objects_only=True)  # fmt: skip
        program = compile(directory, tmp_path / f"host-{real}", real=real)
        r = subprocess.run([str(program), "--info"], capture_output=True, text=True, timeout=30)
        assert r.returncode == 0 and f"real={real}" in r.stdout, r.stdout + r.stderr


def _size(objects: list[Path]) -> dict[str, tuple[int, int, int]]:
    r = subprocess.run(["arm-none-eabi-size", *map(str, objects)], capture_output=True, text=True, check=True)
    out = {}
    for line in r.stdout.splitlines()[1:]:
        text, data, bss, *_rest, name = line.split()
        out[Path(name).name] = (int(text), int(data), int(bss))
    return out


def test_the_core_builds_for_a_cortex_m4f_and_fits(firmware, tmp_path):
    _need(M4)
    directory, _, _ = firmware
    objs = tmp_path / "m4"
    compile(directory, objs, sources=build.CORE + build.MCU, cc=M4, flags=M4_FLAGS, objects_only=True)
    sizes = _size(sorted(objs.glob("*.o")))
    core = [sizes[s.replace(".c", ".o")] for s in build.CORE]
    code = sum(t + d for t, d, _ in core)
    ram = sum(d + b for _, d, b in core)
    print(f"Cortex-M4F core: code {code} B, RAM {ram} B; " + ", ".join(f"{k} {v}" for k, v in sizes.items()))
    assert code < 24_000 and ram < 4_000, sizes  # the core's own; the link's buffers are the board's
    # The link state (buffers) is a static object of the board's: its size is what eagle_link.h says.
    assert sizes["board_mcu.o"][2] < 12_000, sizes
    elf = tmp_path / "fw.elf"
    r = subprocess.run(
        [M4, *build.CFLAGS, *M4_FLAGS, "-ffunction-sections", "-fdata-sections", "-Wl,--gc-sections",
         "--specs=nosys.specs", "-I", str(directory), "-o", str(elf),
         *[str(directory / s) for s in build.CORE + build.MCU], "-lm"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr  # it links with newlib: nothing undefined


def _rho_c(directory: Path, mats: list[np.ndarray], tmp_path) -> list[tuple[int, float]]:
    prog = compile(directory, tmp_path / "rho", sources=("eagle_check.c", "rho_check.c"), flags=SAN)
    text = "".join(f"{m.shape[0]} " + " ".join(repr(float(v)) for v in m.ravel()) + "\n" for m in mats)
    r = subprocess.run([str(prog)], input=text, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    return [(int(a), float(b)) for a, b in (line.split() for line in r.stdout.splitlines())]


def test_the_spectral_radius_is_every_eigenvalues(firmware, tmp_path):
    directory, p, d = firmware
    rng = np.random.default_rng(7)
    mats = [d.Ad - d.Bd @ d.K, d.Ad - d.L @ d.Cd, (np.eye(9) - d.L @ d.Cd) @ d.Ad, d.Ad]
    for i in range(600):
        n = int(rng.integers(1, 10))
        kind = i % 4
        if kind == 0:
            m = rng.standard_normal((n, n))
        elif kind == 1:  # badly scaled: balancing matters
            m = rng.standard_normal((n, n)) * 10.0 ** rng.uniform(-5, 5, (n, n))
        elif kind == 2:  # closed loops of random gains on the model
            K = d.K * rng.uniform(0.0, 3.0) + rng.standard_normal((3, 9)) * 0.1
            m = d.Ad - d.Bd @ K
        else:  # complex pairs near the unit circle
            m = np.kron(np.eye(n), [[np.cos(0.1), -np.sin(0.1)], [np.sin(0.1), np.cos(0.1)]])[:n, :n] * 0.999
        mats.append(m)
    got = _rho_c(directory, mats, tmp_path)
    for m, (status, rho) in zip(mats, got):
        ref = float(np.max(np.abs(np.linalg.eigvals(m))))
        assert status == 0, m
        assert abs(rho - ref) <= 1e-9 * max(1.0, np.linalg.norm(m)), (rho, ref, m)
    assert got[0][1] == pytest.approx(d.spectral_radius, abs=1e-12)
    observer = got[1] if d.observer == "predictor" else got[2]
    assert observer[1] == pytest.approx(d.observer_spectral_radius, abs=1e-12)


def test_the_stability_verdict_is_right_within_1e9_of_the_unit_circle(firmware, tmp_path):
    directory, _, _ = firmware
    rng = np.random.default_rng(11)
    mats, truth = [], []
    for i in range(200):
        n = 9
        r = 1.0 + (1e-9 if i % 2 else -1e-9)
        lam = rng.uniform(-0.9, 0.9, n).astype(complex)
        if i % 4 < 2:
            lam[0] = r * (1 if i % 8 < 4 else -1)  # a real eigenvalue just inside or outside
            T = np.diag(lam.real)
        else:  # a complex pair at radius r
            th = rng.uniform(0.05, 3.0)
            T = np.diag(lam.real)
            T[0:2, 0:2] = r * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        Q, _ = np.linalg.qr(rng.standard_normal((n, n)))  # well conditioned: the verdict is decidable
        mats.append(Q @ T @ Q.T)
        truth.append(r < 1.0)
    for (status, rho), stable in zip(_rho_c(directory, mats, tmp_path), truth):
        assert status == 0 and (rho < 1.0) == stable, (rho, stable)


def test_nothing_thrown_at_the_core_traps_or_flies(firmware, tmp_path):
    directory, _, _ = firmware
    sources = ("eagle_fc.c", "eagle_check.c", "eagle_sha256.c", "eagle_link.c", "fc_fuzz.c")
    flags = (*SAN, "-fsanitize=float-divide-by-zero,float-cast-overflow")
    for real in ("float", "double"):
        prog = compile(directory, tmp_path / f"fuzz-{real}", sources=sources, real=real, flags=flags)
        r = subprocess.run([str(prog), "5", "15000"], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
        counts = dict(re.findall(r"(\w+)=(\d+)", r.stdout))
        # every path was taken: damaged frames, unknown types, uploads applied and rejected, bad sensors
        for key in ("crc_errors", "cobs_errors", "overflows", "unknown", "bad_version", "applied", "rejected",
                    "sensor_faults"):  # fmt: skip
            assert int(counts[key]) > 0, (key, r.stdout)
        assert int(counts["swaps"]) == int(counts["applied"]), r.stdout
