"""Online/offline and faults with real vehicle processes on loopback, each ended by its pid."""

import sys
import threading
import time

from link_helpers import Proc, free_loopback_endpoint, gainset, tuner

from eagle_tuner.link.config import LinkConfig


def _vehicle(ep: str, name: str) -> Proc:
    p = Proc(
        [sys.executable, "-m", "eagle_tuner", "vehicle", "--name", name, "--listen", ep, "--duration", "60"]
    )
    p.wait_line(f"vehicle {name} up", 30)
    return p


def _wait(pred, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


def test_killed_vehicle_is_offline_within_2s_and_comes_back_by_itself():
    ep = free_loopback_endpoint()
    with tuner(link=LinkConfig(connect=(ep,))) as client:
        events = []
        client.on_vehicles_changed(lambda name, alive: events.append((time.monotonic(), name, alive)))
        proc = _vehicle(ep, "kill-1")
        try:
            assert client.wait_for_vehicle("kill-1", 5.0)
            t_kill = time.monotonic()
            proc.kill()
            assert client.wait_for_vehicle("kill-1", 2.0, alive=False), events
            gone = [t for t, n, a in events if n == "kill-1" and not a]
            assert gone and gone[0] - t_kill <= 2.0, events
            assert client.push("kill-1", gainset(), timeout=0.5).status == "unreachable"
            # a new process under the same name and endpoint: the tuner reconnects with no help
            proc = _vehicle(ep, "kill-1")
            assert client.wait_for_vehicle("kill-1", 5.0), (events, proc.output())
            r = client.push("kill-1", gainset("aggressive"))
            assert r.status == "applied", r
        finally:
            proc.kill()


def test_frozen_vehicle_goes_offline_by_lease_and_returns_when_it_resumes():
    """A stopped process keeps its socket open: only the lease (1 s) can tell, as with a pulled cable."""
    import os
    import signal

    ep = free_loopback_endpoint()
    proc = _vehicle(ep, "frozen-1")
    try:
        with tuner(link=LinkConfig(connect=(ep,))) as client:
            assert client.wait_for_vehicle("frozen-1", 5.0)
            os.kill(proc.pid, signal.SIGSTOP)
            assert client.wait_for_vehicle("frozen-1", 2.0, alive=False)
            os.kill(proc.pid, signal.SIGCONT)
            assert client.wait_for_vehicle("frozen-1", 5.0)
            assert client.push("frozen-1", gainset("aggressive")).status == "applied"
    finally:
        proc.kill()


def test_vehicle_killed_mid_push_is_unreachable_then_next_push_after_restart_succeeds():
    import os
    import signal

    ep = free_loopback_endpoint()
    proc = _vehicle(ep, "kill-2")
    try:
        with tuner(link=LinkConfig(connect=(ep,))) as client:
            assert client.wait_for_vehicle("kill-2", 5.0)
            # Freeze the vehicle so the push is certainly in flight, then kill it during the push:
            # once the push's first request has gone out (seen by wrapping the client's get).
            os.kill(proc.pid, signal.SIGSTOP)
            result = {}
            sent = threading.Event()
            get = client._get

            def get_and_say(key, *, payload, timeout, **kw):
                if payload is not None:
                    sent.set()
                return get(key, payload=payload, timeout=timeout, **kw)

            client._get = get_and_say
            t0 = time.monotonic()
            th = threading.Thread(
                target=lambda: result.update(
                    r=client.push("kill-2", gainset("aggressive"), timeout=1.5, retries=2)
                )
            )
            th.start()
            assert sent.wait(10.0), "the push never sent its request"
            proc.kill()  # SIGKILL also ends a stopped process
            th.join(5)
            elapsed = time.monotonic() - t0
            assert result["r"].status == "unreachable" and result["r"].attempts >= 2  # it did retry
            assert elapsed < 1.5 + 0.5
            proc = _vehicle(ep, "kill-2")
            assert client.wait_for_vehicle("kill-2", 5.0)
            r = client.push("kill-2", gainset("aggressive"), timeout=2.0)
            assert r.status == "applied" and r.id == gainset("aggressive")["id"]
    finally:
        proc.kill()


def test_a_push_whose_first_attempt_times_out_is_retried_with_the_same_id():
    """The vehicle freezes for 0.7 s (shorter than the 1 s lease): attempt 1 times out, attempt 2
    (same bytes, same id) is answered, and the late first request changes nothing."""
    import os
    import signal

    ep = free_loopback_endpoint()
    proc = _vehicle(ep, "retry-1")
    try:
        with tuner(link=LinkConfig(connect=(ep,))) as client:
            assert client.wait_for_vehicle("retry-1", 5.0)
            new = gainset("aggressive")
            before = client.active_gains("retry-1")["id"]
            os.kill(proc.pid, signal.SIGSTOP)
            threading.Timer(0.7, lambda: os.kill(proc.pid, signal.SIGCONT)).start()
            r = client.push("retry-1", new, timeout=1.5, retries=2)
            assert r.status == "applied" and r.attempts >= 2, r
            assert r.id == new["id"] and r.previous_id == before
            assert client.active_gains("retry-1")["id"] == new["id"]
            info = client.info("retry-1")
            assert info.extra["gains_id"] == new["id"]
    finally:
        proc.kill()
