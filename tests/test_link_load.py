"""Load: 8 simulated vehicles at 238 Hz for 20 s, in two processes, to one tuner on loopback.

Bounded: the fleets stop themselves after 22 s (and are ended by pid in any case); the test's
total is about 25 s. Zero lost samples means: for every vehicle, the tuner's seq count has no gap
and its last seq is the last sample the vehicle published.
"""

import json
import sys
import time

import pytest
from link_helpers import REPO, Proc, free_loopback_endpoint, tuner

from eagle_tuner.link.config import LinkConfig

NAMES = [f"load-{i}" for i in range(8)]
SECONDS = 20.0


@pytest.mark.slow
def test_eight_vehicles_at_238_hz_for_20_s_lose_nothing():
    ep = free_loopback_endpoint()
    with tuner(link=LinkConfig(listen=(ep,))) as client:
        streams = {n: client.subscribe_telemetry(n, capacity=8192) for n in NAMES}
        fleets = [
            Proc(
                [
                    sys.executable,
                    str(REPO / "tests" / "link_helpers.py"),
                    "fleet",
                    "--connect",
                    ep,
                    "--names",
                    ",".join(names),
                    "--duration",
                    str(SECONDS + 2.0),
                    "--arm",
                ]
            )
            for names in (NAMES[:4], NAMES[4:])
        ]
        try:
            for f in fleets:
                f.wait_line("fleet up", 60)
            assert all(client.wait_for_vehicle(n, 10) for n in NAMES)
            reports = {}
            for f in fleets:
                line = f.wait_line("fleet report", SECONDS + 30)
                reports.update(json.loads(line.split("fleet report ", 1)[1]))
        finally:
            for f in fleets:
                f.stop()
        # Until each vehicle's last published sample has arrived (bounded), not a guessed delay:
        # the assertions below then see everything that will ever come.
        end = time.monotonic() + 30.0
        while time.monotonic() < end and any(
            streams[n].stats().last_seq != reports[n]["published"] - 1 for n in NAMES
        ):
            time.sleep(0.05)
        for n in NAMES:
            s = streams[n].stats()
            published = reports[n]["published"]
            print(
                f"{n}: received {s.received}, lost {s.lost}, published {published}, "
                f"missed deadlines {reports[n]['missed']}, latency p99 {s.latency_p99 * 1e3:.2f} ms"
            )
            assert s.bad == 0 and s.restarts == 0
            assert s.lost == 0, f"{n} lost {s.lost} samples"
            assert s.last_seq == published - 1, (
                f"{n}: the last {published - 1 - s.last_seq} samples never arrived"
            )
            assert s.received >= SECONDS * 238
            assert reports[n]["publish_errors"] == 0
