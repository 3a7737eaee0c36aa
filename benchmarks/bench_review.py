"""Flight review speed: the import of a firmware log, the what-if of a whole flight, the review,
and the commands `review`, `fit` and `import` on a 30 s flight from the shell against the same calls
from Python.

    python benchmarks/bench_review.py [--repeat N] [--log FLIGHT.dat] [--cli-only]

The log is ../shared/flights/eagle1.dat (12,738 records, 364 s) when present, else a synthetic log
of the same size. Peers, measured in the same run:

- import (`review.importer.import_dat`, target < 1 s): the straightforward import, one
  struct.unpack, dict and json.dumps per record and message into the same MCAP writer;
- what-if (`review.whatif.what_if` of the whole log's span, ~81,000 control samples, target < 0.2 s):
  `sim.simulate` of a Scenario with the same number of samples and no reference (the simulator's
  own cost), and the flight's references as a `Scenario.sequence` of one setpoint per record
  (measured on the shortest flight only: it costs O(setpoints x samples));
- `review_log` of the whole log (fit, and a what-if and prediction per flight);
- the commands (target < 1 s CPU each on one log, a 30 s flight: the first 42 s of records of the
  shared eagle-altitude.dat, 2.5 s on the ground, 9 s of throttle ramp, 30 s flight; a synthetic log
  of that shape without it): `python -m eagle_tuner review|fit|import` in a fresh process, CPU time
  (user + sys of the child, what contention changes least) and wall time, against the same call
  from Python in this process once its modules are loaded (review_log, fit_file, import_dat), and
  the floor every command pays, `python -c "import numpy"`; the difference is start-up. Where
  PYTHONDONTWRITEBYTECODE is set (this machine's shells), each command is measured a second time
  with its bytecode cached (in a temporary PYTHONPYCACHEPREFIX), as an installed package runs;
- what-if of the whole log flown by sim.native's C loop (review's) against numba's kernel.
Prints medians and ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _timing import fmt, median_seconds  # noqa: E402

SHARED = (
    Path(
        os.environ.get("EAGLE_SHARED_FLIGHTS")
        or Path(__file__).resolve().parents[1].parent / "shared" / "flights"
    )
    / "eagle1.dat"
)


def synthetic_log(n: int = 12738) -> bytes:
    """n records: 30 s on the ground, then hand-flown-like wobbles with motors at flight throttle."""
    from eagle_tuner.review.flight import RECORD_DTYPE

    rec = np.zeros(n, dtype=RECORD_DTYPE)
    rng = np.random.default_rng(0)
    t = 35.9 + np.cumsum(rng.choice([5, 6, 7, 8], n) / 238.0)
    rec["frametime"] = t
    a = 0.05 * np.sin(0.7 * t) + 0.01 * rng.standard_normal(n)
    rec["q"] = np.column_stack([np.cos(a / 2), np.sin(a / 2), np.zeros(n), np.zeros(n)])
    rec["q"][:800] = 0.0
    rec["q_ref"][:, 0] = 1.0
    on = t > t[0] + 30
    rec["u"] = np.where(on[:, None], 0.03 * rng.standard_normal((n, 3)), 0.0)
    rec["w"] = 0.2 * rng.standard_normal((n, 3))
    rec["n_hat"] = rng.standard_normal((n, 3))
    rec["motors"] = np.where(on[:, None], 0.6, 0.0)
    rec["size"] = 48
    return rec.tobytes()


def naive_import(data: bytes, out: str, vehicle: str = "eagle1") -> None:
    """The straightforward import (the peer): struct, dict and json.dumps per record."""
    from mcap.writer import CompressionType, Writer

    from eagle_tuner.review.flight import RECORD_FIELDS

    fmt_ = "<" + "".join(("I" if k == "u" else "f") * n for _, k, n in RECORD_FIELDS)
    with open(out, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="naive")
        s_t = w.register_schema("eagle.telemetry/1", "jsonschema", b"{}")
        s_l = w.register_schema("eagle.eagle_log/1", "jsonschema", b"{}")
        c_t = w.register_channel(f"eagle/{vehicle}/telemetry", "json", s_t)
        c_l = w.register_channel(f"eagle/{vehicle}/eagle_log", "json", s_l)
        t_first = None
        for k in range(len(data) // 208):
            words = struct.unpack_from(fmt_, data, k * 208)
            rec, i = {"record": k}, 0
            for name, _, n in RECORD_FIELDS:
                rec[name] = words[i] if n == 1 else list(words[i : i + n])
                i += n
            ns = int(rec["frametime"] * 1e9)
            w.add_message(c_l, log_time=ns, data=json.dumps(rec).encode(), publish_time=ns)
            q = rec["q"]
            if abs(sum(x * x for x in q) ** 0.5 - 1) < 1e-3:
                t = rec["frametime"]
                t_first = t if t_first is None else t_first
                msg = {
                    "schema": "eagle.telemetry/1",
                    "vehicle": vehicle,
                    "seq": round((t - t_first) * 238),
                    "t": t,
                    "q": q,
                    "w": rec["w"],
                    "n_hat": rec["n_hat"],
                    "u": rec["u"],
                    "q_ref": rec["q_ref"],
                    "gains_id": "firmware",
                    "armed": any(x != 0 for x in rec["u"]),
                    "thrust": rec["thrust"],
                }
                w.add_message(c_t, log_time=ns, data=json.dumps(msg).encode(), publish_time=ns)
        w.finish()


def cli_seconds(argv: list[str], *, repeat: int, env: dict | None = None) -> tuple[float, float]:
    """(median CPU s of the child, user + sys; median wall s) of `python argv` in a fresh process
    (environment `env`, default this one's; one unmeasured run first when it caches bytecode)."""
    import resource
    import statistics
    import subprocess
    import time

    cpu, wall = [], []
    env = dict(os.environ) if env is None else env
    if "PYTHONPYCACHEPREFIX" in env:
        subprocess.run([sys.executable, *argv], check=True, stdout=subprocess.DEVNULL, env=env)
    for _ in range(repeat):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, *argv], check=True, stdout=subprocess.DEVNULL, env=env)
        wall.append(time.perf_counter() - t0)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu.append((after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime))
    return statistics.median(cpu), statistics.median(wall)


#: What a command that flies numba's kernel (sim.simulate) pays before its own work: numba's import,
#: then its first use (numba imports scipy.linalg to find BLAS and loads its lowering registries),
#: and the cached kernel itself. `review` flies sim.native's C loop instead (NATIVE_FLOOR).
SIM_FLOOR = (
    "import eagle_tuner.sim as s; from eagle_tuner.core.params import Parameters; "
    "from eagle_tuner.core.design import ControlSpec, design; "
    "p = Parameters(); s.simulate(p, design(p, ControlSpec()), s.Scenario(duration=0.05))"
)
#: The same run flown by sim.native (the C library, built and cached by an earlier run).
NATIVE_FLOOR = (
    "import eagle_tuner.sim as s; from eagle_tuner.sim import native; from eagle_tuner.sim.runner import prepare; "
    "from eagle_tuner.core.params import Parameters; from eagle_tuner.core.design import ControlSpec, design; "
    "p = Parameters(); native.run_prepared(prepare(p, design(p, ControlSpec()), s.Scenario(duration=0.05)))"
)


def flight_30s(path: str | None) -> bytes:
    """One log with one 30 s flight (module doc)."""
    from eagle_tuner.review.flight import read_records

    src = path or (
        str(SHARED.parent / "eagle-altitude.dat") if (SHARED.parent / "eagle-altitude.dat").exists() else None
    )
    if src is None:
        return synthetic_log(2200)  # 30 s on the ground, then ~30 s of flight
    rec = read_records(src)
    t = rec["frametime"]
    return rec[t < t[0] + 42.0].tobytes()


def bench_commands(repeat: int, log: str | None) -> None:
    """The three commands from the shell against the same calls from Python (module doc)."""
    from eagle_tuner.core.presets import load as load_preset
    from eagle_tuner.review import load_dat
    from eagle_tuner.review.fitting import fit_file
    from eagle_tuner.review.importer import import_dat
    from eagle_tuner.review.report import review_log

    data = flight_30s(log)
    preset = load_preset("eagle-2018")
    with tempfile.TemporaryDirectory() as tmp:
        dat = os.path.join(tmp, "flight30.dat")
        Path(dat).write_bytes(data)
        fl = load_dat(dat)
        spans = ", ".join(f"{f.duration_s:.1f} s" for f in fl.flights)
        print(
            f"commands on one log: {len(data) // 208} records, flights {spans}; load average {os.getloadavg()[0]:.1f}"
        )
        floor_cpu, floor_wall = cli_seconds(["-c", "import numpy"], repeat=repeat)
        print(f"  floor: python -c 'import numpy'          CPU {floor_cpu:6.3f} s  wall {floor_wall:6.3f} s")
        sim_cpu, sim_wall = cli_seconds(["-c", SIM_FLOOR], repeat=repeat)
        print(
            f"  floor of a command that flies numba's kernel: import eagle_tuner.sim + one 0.05 s simulate (numba's "
            f"import and its first cached kernel) CPU {sim_cpu:6.3f} s  wall {sim_wall:6.3f} s"
        )
        try:
            nat_cpu, nat_wall = cli_seconds(["-c", NATIVE_FLOOR], repeat=repeat)
            print(
                f"  floor of one flown by sim.native (review's): the same run in the C loop "
                f"CPU {nat_cpu:6.3f} s  wall {nat_wall:6.3f} s"
            )
        except Exception as e:  # the code before sim.native (a bench of an older tree)
            print(f"  floor of one flown by sim.native: not measured ({type(e).__name__})")
        calls = {
            "review": (["-m", "eagle_tuner", "review", dat], lambda: review_log(load_dat(dat), preset)),
            "fit": (
                ["-m", "eagle_tuner", "fit", dat],
                lambda: fit_file(dat, preset.params, fs=preset.control.fs),
            ),
            "import": (
                ["-m", "eagle_tuner", "import", dat, "-o", os.path.join(tmp, "o.mcap")],
                lambda: import_dat(dat, os.path.join(tmp, "p.mcap"), vehicle="flight30"),
            ),
        }
        # Bytecode: an installed package has its .pyc files; this machine's shells set
        # PYTHONDONTWRITEBYTECODE, so every fresh process there compiles the project's sources first
        # (~0.1-0.2 s). Measured both ways; the cached one keeps its .pyc files in a temporary prefix,
        # never in the source tree.
        pyc = os.path.join(tmp, "pycache")
        cached_env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        cached_env["PYTHONPYCACHEPREFIX"] = pyc
        no_pyc = bool(os.environ.get("PYTHONDONTWRITEBYTECODE"))
        for name, (argv, call) in calls.items():
            cpu, wall = cli_seconds(argv, repeat=repeat)
            py = cpu_seconds(call, repeat=repeat)
            verdict = "met" if cpu < 1.0 else "NOT met"
            print(
                f"  {name:7} from the shell CPU {cpu:6.3f} s  wall {wall:6.3f} s (target < 1 s CPU: {verdict}); "
                f"from Python {py:6.3f} s CPU; start-up {cpu - py:6.3f} s ({(cpu - py) / cpu:.0%})"
                + ("; no bytecode cache (PYTHONDONTWRITEBYTECODE)" if no_pyc else "")
            )
            if no_pyc:
                cpu_c, wall_c = cli_seconds(argv, repeat=repeat, env=cached_env)
                print(
                    f"  {name:7} with its bytecode cached, as installed: CPU {cpu_c:6.3f} s  wall {wall_c:6.3f} s "
                    f"(target < 1 s CPU: {'met' if cpu_c < 1.0 else 'NOT met'})"
                )


def cpu_seconds(fn, *, repeat: int) -> float:
    """Median CPU time of this process (what contention on a shared machine does not change)."""
    import statistics
    import time

    fn()
    out = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        out.append(time.process_time() - t0)
    return statistics.median(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--log", default=None, help="a firmware log (default: the shared eagle1.dat)")
    ap.add_argument("--cli-only", action="store_true", help="only the commands on a 30 s flight")
    args = ap.parse_args()
    bench_commands(max(3, args.repeat), None)
    if args.cli_only:
        return

    from eagle_tuner.core.presets import load as load_preset
    from eagle_tuner.review import load_dat
    from eagle_tuner.review.importer import import_dat
    from eagle_tuner.review.report import review_log
    from eagle_tuner.review.whatif import reference_on_grid, what_if
    from eagle_tuner.sim import Scenario, native, simulate, warm_up

    path = args.log or (str(SHARED) if SHARED.exists() else None)
    data = Path(path).read_bytes() if path else synthetic_log()
    print(f"log: {path or 'synthetic'}, {len(data) // 208} records; load average {os.getloadavg()[0]:.1f}")
    warm_up()
    preset = load_preset("eagle-2018")
    design = preset.design()
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "x.mcap")
        t_imp = median_seconds(lambda: import_dat(data, out, vehicle="eagle1"), repeat=args.repeat)
        t_naive = median_seconds(lambda: naive_import(data, out), repeat=max(1, args.repeat // 2))
        t_load = median_seconds(lambda: load_dat(data), repeat=args.repeat)
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "x.mcap")
        c_imp = cpu_seconds(lambda: import_dat(data, out, vehicle="eagle1"), repeat=args.repeat)
        c_naive = cpu_seconds(lambda: naive_import(data, out), repeat=max(1, args.repeat // 2))
    print(f"import, {len(data) // 208} records to MCAP    {fmt(t_imp)}   (CPU {fmt(c_imp)}; target < 1 s)")
    print(
        f"  peer: struct + dict + json.dumps per record {fmt(t_naive)}   (CPU {fmt(c_naive)}; "
        f"{t_naive / t_imp:.1f}x wall, {c_naive / c_imp:.1f}x CPU)"
    )
    print(f"  load_dat alone (FlightLog)                 {fmt(t_load)}")

    log = load_dat(data, vehicle="eagle1")
    t_wi = median_seconds(lambda: what_if(log, preset.params, design), repeat=args.repeat)
    wi = what_if(log, preset.params, design)
    n = wi.t.size
    sc = Scenario(duration=log.span_s, q0=log.q[0], omega0=log.w[0])
    t_sim = median_seconds(lambda: simulate(preset.params, design, sc), repeat=args.repeat)
    c_wi = cpu_seconds(lambda: what_if(log, preset.params, design), repeat=args.repeat)
    c_sim = cpu_seconds(lambda: simulate(preset.params, design, sc), repeat=args.repeat)
    print(
        f"what-if, whole log ({log.span_s:.0f} s, {n} samples)    {fmt(t_wi)}   (CPU {fmt(c_wi)}; target < 0.2 s; "
        f"flown by {native.status().split(':')[0]})"
    )
    # the same what-if flown by numba's kernel (what it was before sim.native): the C loop's peer
    import eagle_tuner.review.whatif as whatif_module
    from eagle_tuner.sim import runner

    by_c = whatif_module.run_prepared
    whatif_module.run_prepared = runner.run_prepared
    try:
        t_nb = median_seconds(lambda: what_if(log, preset.params, design), repeat=args.repeat)
        c_nb = cpu_seconds(lambda: what_if(log, preset.params, design), repeat=args.repeat)
    finally:
        whatif_module.run_prepared = by_c
    print(
        f"  peer: the same what-if flown by numba's kernel {fmt(t_nb)}   (CPU {fmt(c_nb)}; C / numba "
        f"{t_wi / t_nb:.2f} wall, {c_wi / c_nb:.2f} CPU)"
    )
    print(
        f"  peer: sim.simulate, same samples, no reference {fmt(t_sim)}   (CPU {fmt(c_sim)}; what-if / simulate "
        f"{t_wi / t_sim:.2f} wall, {c_wi / c_sim:.2f} CPU)"
    )
    if log.flights:
        short = min(log.flights, key=lambda f: f.samples)
        fl = log.flight(short.index)
        t_fl = median_seconds(lambda: what_if(fl, preset.params, design), repeat=args.repeat)
        seq = Scenario.sequence([(float(t - fl.t[0]), q) for t, q in zip(fl.t, fl.q_ref)], duration=fl.span_s)
        t_seq = median_seconds(lambda: simulate(preset.params, design, seq), repeat=1, warmup=0)
        grid = fl.t[0] + np.arange(int(round(fl.span_s * 238)) + 1) / 238.0
        assert reference_on_grid(fl, grid).shape[0] == grid.size
        print(f"what-if, flight #{short.index} ({fl.span_s:.0f} s, {len(fl)} records)       {fmt(t_fl)}")
        print(
            f"  peer: Scenario.sequence of its {len(fl)} records {fmt(t_seq)}   ({t_seq / t_fl:.0f}x; "
            "O(setpoints x samples))"
        )
        t_rev = median_seconds(lambda: review_log(log, preset), repeat=max(1, args.repeat // 2))
        print(f"review_log, {len(log.flights)} flights (fit + what-if + prediction)  {fmt(t_rev)}")


if __name__ == "__main__":
    main()
