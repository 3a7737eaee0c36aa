"""Figures of the C flight-controller core (eagle_tuner/firmware) on this machine, with peers
measured in the same run.

    python benchmarks/bench_firmware.py [--seconds 60] [--uploads 100] [--quick]

1. C step time per control sample (float and double builds, cc -O2), and the full check of a
   pushed set (SHA-256 of its bytes, limits, model, two spectral radii by QR), against the
   project's Python: the numpy controller of sim/reference.py per sample and
   core.gainset.validate of the same set.
2. The state stream on the pseudo-terminal over --seconds: frames per second, lost frames (seq
   gaps at the companion), CRC errors, commands the simulator got too late, and the bytes per
   second with the serial rate they take (10 bits a byte).
3. Upload-to-ack latency: SerialAirframe.upload of 1992 bytes (BEGIN, 10 chunks, COMMIT, RESULT
   after the swap at a sample boundary), against a HELLO -> INFO round trip on the same line.
4. Code and RAM of the core: arm-none-eabi-size of the Cortex-M4F objects (-Os, hard float) and
   `size` of the host objects (-O2), and the deepest stack frame (-fstack-usage).

Everything runs on this machine only (a pseudo-terminal and a socketpair; no network). The load
average is printed: on a shared 2-core machine compare the ratios, not the absolute times.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from _timing import fmt, median_seconds  # noqa: E402

from eagle_tuner.core import gainset, presets  # noqa: E402
from eagle_tuner.core.model import C_D  # noqa: E402
from eagle_tuner.core.quaternion import error  # noqa: E402
from eagle_tuner.firmware import FirmwareConfig, build, compile, wire, write  # noqa: E402
from eagle_tuner.link.hil import HilVehicle  # noqa: E402
from eagle_tuner.sim.reference import saturate  # noqa: E402

M4 = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-Os")


def load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def step_and_check(directory: Path, p, d, gs) -> None:
    print("\n1. C step per sample and the check of a set, vs the project's Python")
    shutil.copy(REPO / "benchmarks" / "fc_step_bench.c", directory)
    got = {}
    for real in ("float", "double"):
        prog = compile(
            directory, directory / f"bench-{real}", sources=(*build.CORE[:3], "fc_step_bench.c"), real=real
        )
        out = subprocess.run([str(prog)], capture_output=True, text=True, check=True, timeout=600).stdout
        got[real] = {k: float(v) for k, v in re.findall(r"(\w+_ns)=([\d.]+)", out)}
    # Peer: the same sample in numpy (sim/reference.py's controller lines), and validate.
    c = d.controller()
    xh = np.zeros(9)
    y = np.array([0.003, 0.0, 0.0, 0.01, 0.0, 0.0])
    qref = np.array([0.9961946980917455, 0.08715574274765817, 0.0, 0.0])
    u_h = p.params.derived.u_hover

    def numpy_sample():
        nonlocal xh
        q_hat = np.concatenate([[np.sqrt(max(0.0, 1.0 - xh[0:3] @ xh[0:3]))], xh[0:3]])
        e = np.concatenate([error(qref, q_hat)[1:], xh[3:9]])
        u, _ = saturate(-c.K @ e, "both", c.u_max, u_h)
        xh = c.Ad @ xh + c.Bd @ u + c.L @ (y - C_D @ xh)

    py_step = median_seconds(lambda: [numpy_sample() for _ in range(200)], repeat=15) / 200
    rules = gainset.VehicleRules(model=gainset.VehicleModel.from_params(p.params, d.fs))
    py_check = median_seconds(lambda: gainset.validate(gs, rules), repeat=15)
    for real in ("float", "double"):
        s, g = got[real]["step_ns"] * 1e-9, got[real]["stage_ns"] * 1e-9
        print(
            f"   C {real:6s}: step {fmt(s)} ({py_step / s:6.0f}x faster than numpy {fmt(py_step).strip()}); "
            f"check {fmt(g)} ({py_check / g:5.1f}x faster than validate {fmt(py_check).strip()})"
        )
    period = 1.0 / d.fs
    print(
        f"   a sample every {period * 1e3:.2f} ms: the float step takes {got['float']['step_ns'] * 1e-9 / period:.3%}"
    )


def stream_and_uploads(seconds: float, uploads: int, cache: Path) -> None:
    print(f"\n2. state stream over {seconds:g} s on the pty; 3. upload-to-ack latency ({uploads} uploads)")
    hil = HilVehicle("bench", cache=cache)
    try:
        hil.prepare()
        a = hil.airframe
        assert a is not None and hil.plant is not None
        time.sleep(1.0)
        st0, late0, seq0 = a.link_stats(), hil.plant.late, a.state.seq
        t0 = time.monotonic()
        time.sleep(seconds)
        dt = time.monotonic() - t0
        st, late, seq = a.link_stats(), hil.plant.late, a.state.seq
        frames = st["state_frames"] - st0["state_frames"]
        nbytes = st["bytes"] - st0["bytes"]
        info = a.request_info()
        print(
            f"   {frames / dt:.1f} frames/s (samples stepped: {(seq - seq0) / dt:.1f}/s), "
            f"lost {st['lost_frames'] - st0['lost_frames']} of {frames}, CRC errors {st['crc_errors'] - st0['crc_errors']}, "
            f"dropped by the controller {info.state_dropped}, late commands {late - late0} "
            f"({(late - late0) / max(1, seq - seq0):.2%})"
        )
        print(
            f"   {nbytes / dt / 1e3:.1f} kB/s = {nbytes * 10 / dt / 1e3:.0f} kbit/s on a UART "
            f"({wire.STATE_FRAME_BYTES} bytes a frame): 460800 baud {nbytes * 10 / dt / 460800:.0%} busy, "
            f"921600 {nbytes * 10 / dt / 921600:.0%}"
        )
        p = hil.preset
        sets = []
        for q0 in (300.0, 310.0):
            gs = gainset.build(p.with_value("control.Q[0]", q0).design(), preset="bench")
            sets.append(wire.gain_bytes(gainset.validate(gs, gainset.VehicleRules(model=a.model))))
        lat = []
        for i in range(uploads):
            time.sleep(0.06)  # below the controller's commit rate limit (20/s): latency, not throughput
            t = time.perf_counter()
            r = a.upload(sets[i % 2])
            lat.append(time.perf_counter() - t)
            assert r.applied, r
        busy0 = a.stats["busy_waits"]
        t = time.perf_counter()
        for i in range(uploads):
            assert a.upload(sets[i % 2], timeout=5.0).applied
        flood = uploads / (time.perf_counter() - t)
        rtt = []
        for _ in range(max(20, uploads // 2)):
            t = time.perf_counter()
            a.request_info()
            rtt.append(time.perf_counter() - t)
        med, p99 = statistics.median(lat), float(np.percentile(lat, 99))
        print(
            f"   upload to ack: median {med * 1e3:.2f} ms, p99 {p99 * 1e3:.2f} ms "
            f"(HELLO -> INFO round trip: median {statistics.median(rtt) * 1e3:.2f} ms; "
            f"{med / statistics.median(rtt):.1f} round trips)"
        )
        print(
            f"   back to back: {flood:.1f} uploads/s applied ({a.stats['busy_waits'] - busy0} busy answers "
            "waited out: the controller takes at most 5 at once, then 20 a second)"
        )
    finally:
        hil.close()


def sizes(directory: Path) -> None:
    print("\n4. code and RAM of the core")
    core = build.CORE
    if shutil.which("arm-none-eabi-gcc"):
        objs = directory / "m4"
        compile(
            directory, objs, sources=core + build.MCU, cc="arm-none-eabi-gcc", flags=M4, objects_only=True
        )
        out = subprocess.run(
            ["arm-none-eabi-size", *[str(objs / s.replace(".c", ".o")) for s in core + build.MCU]],
            capture_output=True, text=True, check=True,
        ).stdout  # fmt: skip
        print("   Cortex-M4F (arm-none-eabi-gcc -Os, fpv4-sp-d16 hard float), bytes:")
        for line in out.splitlines():
            print("     " + line.replace(str(objs) + "/", ""))
        rows = [line.split() for line in out.splitlines()[1:]]
        text = sum(int(r[0]) + int(r[1]) for r in rows if not r[-1].endswith("board_mcu.o"))
        bss = sum(int(r[1]) + int(r[2]) for r in rows if not r[-1].endswith("board_mcu.o"))
        print(
            f"   core: code {text} B, static RAM {bss} B; with the board's state (eagle_fc_t, eagle_link_t) see --info"
        )
    else:
        print("   (arm-none-eabi-gcc not installed: no Cortex-M4F figures)")
    objs = directory / "host"
    compile(directory, objs, sources=core, flags=("-fstack-usage",), objects_only=True)
    out = subprocess.run(
        ["size", *[str(objs / s.replace(".c", ".o")) for s in core]],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    print("   host x86-64 (cc -O2), bytes:")
    for line in out.splitlines():
        print("     " + line.replace(str(objs) + "/", ""))
    frames = []
    for su in objs.glob("*.su"):
        for line in su.read_text().splitlines():
            where, n, kind = line.rsplit(None, 2)
            frames.append((int(n), where.split(":")[-1], su.stem))
    frames.sort(reverse=True)
    print("   deepest stack frames (host): " + ", ".join(f"{f} in {m}.c {n} B" for n, f, m in frames[:4]))
    prog = compile(directory, directory / "eagle-fc-host", real="float")
    print(
        "   "
        + subprocess.run([str(prog), "--info"], capture_output=True, text=True, check=True).stdout.strip()
    )


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--uploads", type=int, default=100)
    ap.add_argument("--quick", action="store_true", help="10 s of stream, 30 uploads")
    a = ap.parse_args()
    if a.quick:
        a.seconds, a.uploads = 10.0, 30
    print(f"load average {load()} (2 cores shared; compare ratios)")
    p = presets.load("eagle-2018")
    d = p.design()
    gs = gainset.build(d, preset=p.meta.name)
    with tempfile.TemporaryDirectory(prefix="bench-fw-") as tmp:
        directory = Path(tmp)
        write(directory, FirmwareConfig.from_params(p.params, gs))
        step_and_check(directory, p, d, gs)
        stream_and_uploads(a.seconds, a.uploads, directory / "cache")
        sizes(directory)
    print(f"\nload average {load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
