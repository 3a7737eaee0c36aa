"""Speed of the Zenoh link on loopback, against a raw zenoh peer measured in the same run.

    python benchmarks/bench_link.py [--pushes 400] [--seconds 5] [--cpu-seconds 10] \
        [--flood-seconds 10] [--rounds 2] [--only push|latency|cpu|flood]

1. push-to-ack round trip (target p99 <= 5 ms): TunerClient.push to a vehicle process (validation,
   swap, gains/active put, ack) vs a raw `get` with the same payload to a raw queryable process that
   answers a fixed ack.
2. telemetry end-to-end latency (target p99 <= 5 ms): vehicle process -> TelemetryStream, from the
   message's "stamp" (publisher wall clock) to reception, vs raw `put` of a same-sized JSON with a
   stamp -> raw subscriber.
3. CPU share of the tuner while it receives 8 x 238 Hz (two fleet processes of 4 simulated vehicles)
   through 8 TelemetryStreams, vs raw subscribers that only count.
4. the control loop under a push flood: missed deadlines of an armed vehicle (policy in_flight, so
   every push is validated and applied) while nothing is sent, vs while one session pushes as fast
   as it can (16 requests in flight, two real sets alternating), for the default rate limit and
   for a vehicle without one (``--push-limit 1000000``), all three measured in the same rounds
   with both vehicles running throughout (``--flood-seconds``, ``--rounds``); and each vehicle
   process's CPU share (Linux /proc), less at the mercy of other jobs than deadlines are.

Everything binds 127.0.0.1 on ports picked at runtime; every process started is ended by its pid.
Medians/percentiles are printed with ratios ours/raw; on a shared 2-core machine compare ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from eagle_tuner.link.config import LinkConfig, free_loopback_endpoint, open_session, wait_connected  # noqa: E402


def pct(a, q):
    return float(np.percentile(np.asarray(a), q)) * 1e3


def spawn(args):
    p = subprocess.Popen(
        [sys.executable, *args],
        stdout=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
        cwd=str(REPO),
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    line = p.stdout.readline()
    if "up" not in line:
        raise SystemExit(f"helper did not start: {line!r}")
    return p


def stop(p):
    if p.poll() is None:
        os.kill(p.pid, signal.SIGTERM)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            os.kill(p.pid, signal.SIGKILL)
            p.wait(10)


# -- helper processes --------------------------------------------------------------------------------


def serve_raw(ep: str, size: int) -> None:
    """A raw queryable answering a fixed ack, and a raw 238 Hz publisher of `size`-byte JSON with a stamp."""
    s = open_session(LinkConfig(listen=(ep,)))
    ack = json.dumps(
        {"schema": "eagle.ack/1", "status": "applied", "id": "0" * 16, "previous_id": "1" * 16, "t": 0.0}
    ).encode()
    q = s.declare_queryable("raw/gains", lambda query: query.reply("raw/gains", ack))
    pub = s.declare_publisher("raw/telemetry")
    stopped = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stopped.set())
    print("raw up", flush=True)
    pad = "x" * max(0, size - 60)
    k, t0 = 0, time.monotonic()
    while not stopped.is_set():
        pub.put(json.dumps({"seq": k, "stamp": time.time(), "pad": pad}).encode())
        k += 1
        left = t0 + k / 238.0 - time.monotonic()
        if left > 0:
            stopped.wait(left)
    q.undeclare()
    s.close()


def fleet(ep: str, names: list[str], *, raw: bool) -> None:
    """Simulated vehicles (or raw 238 Hz publishers of the same size) connecting to the tuner at ep."""
    stopped = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stopped.set())
    if raw:
        s = open_session(LinkConfig(connect=(ep,)))
        pubs = [s.declare_publisher(f"raw/{n}/telemetry") for n in names]
        print("fleet up", flush=True)
        pad = "x" * 380
        k, t0 = 0, time.monotonic()
        while not stopped.is_set():
            for p in pubs:
                p.put(json.dumps({"seq": k, "stamp": time.time(), "pad": pad}).encode())
            k += 1
            left = t0 + k / 238.0 - time.monotonic()
            if left > 0:
                stopped.wait(left)
        s.close()
        return
    from eagle_tuner.link.vehicle import VehicleNode

    nodes = [VehicleNode.simulated(n, link=LinkConfig(connect=(ep,)), seed=i) for i, n in enumerate(names)]
    for n in nodes:
        n.start()
        n.arm()
    print("fleet up", flush=True)
    stopped.wait()
    for n in nodes:
        n.close()


# -- measurements ------------------------------------------------------------------------------------


def bench_push(n: int) -> tuple[list[float], list[float]]:
    from eagle_tuner.core import gainset, presets
    from eagle_tuner.link.tuner import TunerClient

    ep_v, ep_r = free_loopback_endpoint(), free_loopback_endpoint()
    sets = [gainset.build(presets.load(p).design(), preset=p) for p in ("aggressive", "first-flight")]
    size = len(json.dumps(sets[0]).encode())
    # the RTT is measured, not the rate limit (section 4): a limit no loop of pushes reaches
    veh = spawn(
        ["-m", "eagle_tuner", "vehicle", "--name", "bench-1", "--listen", ep_v, "--push-limit", "1000000"]
    )
    raw = spawn([__file__, "--serve-raw", ep_r, "--size", str(size)])
    try:
        ours, theirs = [], []
        with TunerClient(LinkConfig(connect=(ep_v,))) as c:
            assert c.wait_for_vehicle("bench-1", 10)
            for i in range(n + 20):
                r = c.push("bench-1", sets[i % 2], timeout=2.0, retries=0)
                assert r.status == "applied", r
                if i >= 20:  # warm-up
                    ours.append(r.rtt)
        s = open_session(LinkConfig(connect=(ep_r,)))
        try:
            wait_connected(s, 5)
            time.sleep(0.3)
            payload = json.dumps(sets[0]).encode()
            for i in range(n + 20):
                t0 = time.perf_counter()
                replies = list(s.get("raw/gains", payload=payload, timeout=2.0))
                dt = time.perf_counter() - t0
                assert replies and replies[0].ok is not None
                if i >= 20:
                    theirs.append(dt)
        finally:
            s.close()
        return ours, theirs
    finally:
        stop(veh)
        stop(raw)


def bench_latency(seconds: float) -> tuple[np.ndarray, np.ndarray]:
    from eagle_tuner.link.tuner import TunerClient

    ep_v, ep_r = free_loopback_endpoint(), free_loopback_endpoint()
    veh = spawn(["-m", "eagle_tuner", "vehicle", "--name", "bench-2", "--listen", ep_v, "--arm"])
    raw = spawn([__file__, "--serve-raw", ep_r, "--size", "420"])
    try:
        with TunerClient(LinkConfig(connect=(ep_v,))) as c:
            assert c.wait_for_vehicle("bench-2", 10)
            with c.subscribe_telemetry("bench-2", capacity=100_000) as st:
                time.sleep(seconds)
                ours = st.latencies()
                lost = st.stats().lost
        lat: list[float] = []
        s = open_session(LinkConfig(connect=(ep_r,)))
        try:
            sub = s.declare_subscriber(
                "raw/telemetry",
                lambda smp: lat.append(time.time() - json.loads(smp.payload.to_bytes())["stamp"]),
            )
            time.sleep(seconds)
            sub.undeclare()
        finally:
            s.close()
        print(f"   (telemetry samples: ours {len(ours)} with {lost} lost, raw {len(lat)})")
        return ours, np.array(lat)
    finally:
        stop(veh)
        stop(raw)


def bench_cpu(seconds: float) -> tuple[float, float, int, int]:
    from eagle_tuner.link.tuner import TunerClient

    names = [f"cpu-{i}" for i in range(8)]
    # ours: TelemetryStreams (parse, count, ring) for 8 simulated vehicles
    ep = free_loopback_endpoint()
    with TunerClient(LinkConfig(listen=(ep,))) as c:
        streams = [c.subscribe_telemetry(n, capacity=100_000) for n in names]
        fleets = [
            spawn([__file__, "--fleet", ep, "--names", ",".join(part)]) for part in (names[:4], names[4:])
        ]
        try:
            assert all(c.wait_for_vehicle(n, 15) for n in names)
            time.sleep(1.0)
            r0 = sum(s.received for s in streams)
            c0, w0 = time.process_time(), time.monotonic()
            time.sleep(seconds)
            ours = (time.process_time() - c0) / (time.monotonic() - w0)
            n_ours = sum(s.received for s in streams) - r0
        finally:
            for f in fleets:
                stop(f)
    # raw: subscribers that only count, for 8 raw publishers of the same size and rate
    ep = free_loopback_endpoint()
    s = open_session(LinkConfig(listen=(ep,)))
    count = [0]

    def on(_):
        count[0] += 1

    subs = [s.declare_subscriber(f"raw/{n}/telemetry", on) for n in names]
    fleets = [
        spawn([__file__, "--fleet", ep, "--names", ",".join(part), "--raw"])
        for part in (names[:4], names[4:])
    ]
    try:
        time.sleep(1.5)
        r0 = count[0]
        c0, w0 = time.process_time(), time.monotonic()
        time.sleep(seconds)
        theirs = (time.process_time() - c0) / (time.monotonic() - w0)
        n_raw = count[0] - r0
    finally:
        for f in fleets:
            stop(f)
        for x in subs:
            x.undeclare()
        s.close()
    return ours, theirs, n_ours, n_raw


def _missed(s, name: str) -> int:
    replies = list(s.get(f"eagle/{name}/info", timeout=5.0))
    return int(json.loads(replies[0].ok.payload.to_bytes())["missed"])


def _cpu(pid: int) -> float:
    """CPU seconds (user + system) the process has used so far (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _flood(s, name: str, sets: list[bytes], seconds: float) -> tuple[int, int]:
    """Push as fast as 16 requests in flight allow, for ``seconds``; (answers, applied)."""
    answers = applied = 0
    end = time.monotonic() + seconds
    k = 0
    while time.monotonic() < end:
        pending = [s.get(f"eagle/{name}/gains", payload=sets[(k + i) % 2], timeout=5.0) for i in range(16)]
        k += 16
        for h in pending:
            for r in h:
                answers += 1
                applied += r.ok is not None
    return answers, applied


def bench_flood(seconds: float, rounds: int) -> dict:
    from eagle_tuner.core import gainset, presets

    sets = [
        json.dumps(gainset.build(presets.load(p).design(), preset=p, allow_in_flight=True)).encode()
        for p in ("aggressive", "first-flight")
    ]
    ep_l, ep_o = free_loopback_endpoint(), free_loopback_endpoint()
    common = ["--policy", "in_flight", "--arm", "--no-audit"]
    out: dict = {
        "quiet-lim": [],
        "quiet-open": [],
        "flood-lim": [],
        "flood-open": [],
        "pushes": {},
        "cpu": {},
    }
    vehicle = ("-m", "eagle_tuner", "vehicle", "--listen")
    procs = []
    try:
        procs.append(spawn([*vehicle, ep_l, "--name", "fl-lim", *common]))
        procs.append(spawn([*vehicle, ep_o, "--name", "fl-open", *common, "--push-limit", "1000000"]))
        s = open_session(LinkConfig(connect=(ep_l, ep_o)))
        try:
            end = time.monotonic() + 10
            while len(list(s.info.peers_zid())) < 2 and time.monotonic() < end:
                time.sleep(0.05)
            time.sleep(1.0)
            pid = {"fl-lim": procs[0].pid, "fl-open": procs[1].pid}
            cpu = out["cpu"]
            for _ in range(rounds):
                m = (_missed(s, "fl-lim"), _missed(s, "fl-open"))
                c = (_cpu(pid["fl-lim"]), _cpu(pid["fl-open"]), time.monotonic())
                time.sleep(seconds)
                out["quiet-lim"].append(_missed(s, "fl-lim") - m[0])
                out["quiet-open"].append(_missed(s, "fl-open") - m[1])
                wall = time.monotonic() - c[2]
                cpu.setdefault("quiet-lim", []).append((_cpu(pid["fl-lim"]) - c[0]) / wall)
                cpu.setdefault("quiet-open", []).append((_cpu(pid["fl-open"]) - c[1]) / wall)
                for name, key in (("fl-lim", "flood-lim"), ("fl-open", "flood-open")):
                    m0, c0, t0 = _missed(s, name), _cpu(pid[name]), time.monotonic()
                    answers, applied = _flood(s, name, sets, seconds)
                    out[key].append(_missed(s, name) - m0)
                    cpu.setdefault(key, []).append((_cpu(pid[name]) - c0) / (time.monotonic() - t0))
                    a, b = out["pushes"].get(key, (0, 0))
                    out["pushes"][key] = (a + answers, b + applied)
        finally:
            s.close()
    finally:
        for p in procs:
            stop(p)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pushes", type=int, default=400)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--cpu-seconds", type=float, default=10.0)
    ap.add_argument("--flood-seconds", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--only", choices=("push", "latency", "cpu", "flood"), default=None)
    ap.add_argument("--serve-raw", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--size", type=int, default=400, help=argparse.SUPPRESS)
    ap.add_argument("--fleet", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--names", default="", help=argparse.SUPPRESS)
    ap.add_argument("--raw", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.serve_raw:
        return serve_raw(a.serve_raw, a.size)
    if a.fleet:
        return fleet(a.fleet, a.names.split(","), raw=a.raw)

    print(
        f"bench_link: loopback, {os.cpu_count()} cores (shared, load average {os.getloadavg()[0]:.1f}); "
        "ratios = ours / raw zenoh peer"
    )
    if a.only in (None, "push"):
        print_push(a.pushes)
    if a.only in (None, "latency"):
        print_latency(a.seconds)
    if a.only in (None, "cpu"):
        print_cpu(a.cpu_seconds)
    if a.only in (None, "flood"):
        print_flood(a.flood_seconds, a.rounds)


def print_push(pushes: int) -> None:
    ours, theirs = bench_push(pushes)
    print(f"1. push-to-ack RTT ({pushes} pushes, alternating two real sets, vehicle in its own process)")
    print(f"   ours  p50 {pct(ours, 50):.3f} ms  p99 {pct(ours, 99):.3f} ms   (target p99 <= 5 ms)")
    print(f"   raw   p50 {pct(theirs, 50):.3f} ms  p99 {pct(theirs, 99):.3f} ms   (raw get -> fixed reply)")
    print(f"   ratio p50 {pct(ours, 50) / pct(theirs, 50):.2f}x  p99 {pct(ours, 99) / pct(theirs, 99):.2f}x")


def print_latency(seconds: float) -> None:
    ours, theirs = bench_latency(seconds)
    print(f"2. telemetry end-to-end latency ({seconds:g} s at 238 Hz, stamp -> TelemetryStream)")
    print(
        f"   ours  p50 {pct(ours, 50):.3f} ms  p90 {pct(ours, 90):.3f} ms  p99 {pct(ours, 99):.3f} ms   (target p99 <= 5 ms)"
    )
    print(
        f"   raw   p50 {pct(theirs, 50):.3f} ms  p90 {pct(theirs, 90):.3f} ms  p99 {pct(theirs, 99):.3f} ms   (raw put -> raw subscriber)"
    )
    print(f"   ratio p50 {pct(ours, 50) / pct(theirs, 50):.2f}x  p99 {pct(ours, 99) / pct(theirs, 99):.2f}x")


def print_cpu(cpu_seconds: float) -> None:
    cpu_ours, cpu_raw, n_ours, n_raw = bench_cpu(cpu_seconds)
    print(f"3. tuner CPU share receiving 8 x 238 Hz for {cpu_seconds:g} s (share of one core)")
    print(
        f"   ours  {cpu_ours * 100:.1f} %  ({n_ours / cpu_seconds:.0f} msg/s, TelemetryStream parse + ring)"
    )
    print(f"   raw   {cpu_raw * 100:.1f} %  ({n_raw / cpu_seconds:.0f} msg/s, counting callback)")
    print(f"   ratio {cpu_ours / max(cpu_raw, 1e-9):.2f}x")


def print_flood(seconds: float, rounds: int) -> None:
    f = bench_flood(seconds, rounds)
    total = seconds * rounds
    med = {k: float(np.median(v)) for k, v in f.items() if k not in ("pushes", "cpu")}
    cpu = {k: float(np.median(v)) for k, v in f["cpu"].items()}
    print(
        f"4. missed deadlines of an armed 238 Hz vehicle, median of {rounds} rounds of {seconds:g} s "
        f"(load average {os.getloadavg()[0]:.1f})"
    )
    for key, what in (
        ("quiet-lim", "quiet, default limit      "),
        ("quiet-open", "quiet, no limit           "),
        ("flood-lim", "flooded, default limit    "),
        ("flood-open", "flooded, no limit         "),
    ):
        line = f"   {what} {med[key]:7.1f} per {seconds:g} s  (rounds: {f[key]}), vehicle CPU {cpu[key] * 100:.0f} %"
        if key in f["pushes"]:
            answers, applied = f["pushes"][key]
            line += f"; {answers / total:.0f} pushes answered/s, {applied / total:.1f} applied/s"
        print(line)
    q = max(med["quiet-lim"], 1.0)
    print(
        f"   ratio flooded/quiet: default limit {med['flood-lim'] / q:.2f}x, "
        f"no limit {med['flood-open'] / max(med['quiet-open'], 1.0):.2f}x; vehicle CPU "
        f"{cpu['flood-lim'] / cpu['quiet-lim']:.2f}x and {cpu['flood-open'] / cpu['quiet-open']:.2f}x"
    )


if __name__ == "__main__":
    main()
