"""Time values from the network or a file are bounded where they enter, and the review says in one
line what it cannot do.

As found: the protocol accepted any finite `t`; a recording with an extreme `t` (which `eagle-tuner
telemetry --record` writes from whatever the network sends) killed the Review tab's loader thread
with an OverflowError and the page never answered; `eagle-tuner review` of a flight longer than
3600 s printed a SimError traceback. Here: the range (protocol.messages.T_RANGE) on the wire, in a
recording, in an ack and in a firmware log; the per-vehicle rate of change (ClockCheck) where the
stream is read, through a real Zenoh session and the real `telemetry --record`; the review's
refusals; and a Review-tab loader that fails tells the page.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import threading
import time

import numpy as np
import pytest
from link_helpers import base_protocol_vehicle, free_loopback_endpoint, raw_session
from mcap.writer import CompressionType, Writer
from review_records import flight_records

from eagle_tuner.cli import main
from eagle_tuner.core import presets
from eagle_tuner.protocol.messages import (
    T_RANGE,
    T_RATE_MAX,
    T_SLACK_S,
    ClockCheck,
    MessageError,
    ack_message,
    encode,
    parse_push_reply,
    parse_telemetry,
    telemetry_bytes,
    telemetry_fields,
)
from eagle_tuner.review import FlightError, load
from eagle_tuner.review.whatif import MAX_SPAN_S
from eagle_tuner.sim import Scenario
from eagle_tuner.sim.scenario import SimError

pytestmark = pytest.mark.timeout(180)


def _sample(t: float, seq: int, *, name: str = "tb-1", roll_deg: float = 0.0) -> dict:
    a = math.radians(roll_deg)
    return json.loads(
        telemetry_bytes(
            vehicle=name,
            seq=seq,
            t=1.0,
            q=(math.cos(a / 2), math.sin(a / 2), 0.0, 0.0),
            w=(0.0, 0.0, 0.0),
            n_hat=(0.0, 0.0, 0.0),
            u=(0.01, 0.0, 0.0),
            q_ref=(1.0, 0.0, 0.0, 0.0),
            gains_id="tb",
            armed=True,
            thrust=0.5,
        )
    ) | {"t": t}


def _write_mcap(path, samples: list[dict], *, name: str = "tb-1") -> None:
    """A recording as a hostile or broken source may have made it: any `t` the JSON holds."""
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start()
        ch = w.register_channel(
            f"eagle/{name}/telemetry", "json", w.register_schema("eagle.telemetry/1", "jsonschema", b"{}")
        )
        for i, s in enumerate(samples):
            w.add_message(ch, log_time=i, publish_time=i, data=json.dumps(s).encode(), sequence=i)
        w.finish()


def _review(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(["review", *argv])
        except SystemExit as e:
            code = int(e.code or 0)
    return code, out.getvalue(), err.getvalue()


# -- the range, where a time enters --------------------------------------------------------------


@pytest.mark.parametrize("t", [1e300, -1.0, T_RANGE[1] * 1.0001, 10**400])
def test_a_time_outside_the_range_is_refused_on_the_wire_in_a_recording_and_in_an_ack(t):
    obj = _sample(0.0, 1) | {"t": t}
    payload = json.dumps(obj).encode()
    with pytest.raises(MessageError) as live:
        parse_telemetry(payload)
    with pytest.raises(MessageError) as rec:
        telemetry_fields(obj, ("t",))
    assert live.value.field == rec.value.field == "t"
    assert "the vehicle's clock in s, in [0, 1.8e+10]" in str(live.value)
    ack = ack_message(id="a" * 16, previous_id="b" * 16, t=0.0) | {"t": t}
    with pytest.raises(MessageError) as a:
        parse_push_reply(json.dumps(ack).encode(), ok=True)
    assert a.value.field == "t"
    # The ends themselves are times: a clock started at boot, a Unix time
    for good in (0.0, 1.7e9, T_RANGE[1]):
        assert parse_telemetry(json.dumps(obj | {"t": good}).encode()).t == good


def test_a_firmware_log_with_a_frametime_out_of_range_is_refused_naming_the_record():
    log = flight_records(40, frametime=lambda k: 3e38 if k == 17 else 10.0 + k * 0.03)
    with pytest.raises(FlightError) as e:
        load(log)
    assert e.value.field == "record 17 frametime" and "[0, 1.8e+10]" in str(e.value)


def test_the_what_if_limit_is_the_simulators():
    Scenario(duration=MAX_SPAN_S)
    with pytest.raises(SimError):
        Scenario(duration=MAX_SPAN_S * 1.0001)


# -- the rate of change, where the stream is read ------------------------------------------------


def test_a_vehicles_clock_advances_at_most_at_the_documented_rate():
    c = ClockCheck()
    assert c.check(100.0, 1000.0) is None  # the first sample anchors the clock
    assert c.check(100.004, 1000.004) is None
    why = c.check(1.7e10, 1000.008)  # one sample a long way ahead
    assert why is not None and "expected at most" in why
    assert c.check(100.012, 1000.012) is None  # the real samples go on
    # A run of samples each a little ahead of the last gets no further than the rate allows.
    believed = [t for k in range(1, 50) if c.check(t := 100.012 + 4.9 * k, 1000.012 + 0.004 * k) is None]
    assert max(believed) <= 100.0 + T_RATE_MAX * (0.012 + 0.004 * 49) + T_SLACK_S
    # Late delivery: a minute of silence, then samples a minute on.
    assert c.check(160.0, 1060.0) is None
    # A restarted vehicle: its clock starts again from 0, which anchors anew.
    assert c.check(0.5, 1061.0) is None and c.check(0.6, 1061.1) is None
    assert c.check(3600.0, 1061.2) is not None
    # A receiver clock set back counts as no time passed (not as a negative allowance).
    assert c.check(0.7, 1050.0) is None and c.check(4.0, 1050.0) is None


def test_extreme_times_from_the_network_are_not_recorded_and_the_recording_reviews(tmp_path):
    """A base-protocol "vehicle" (unsigned, nothing checks what it sends) streams 3 s of a flight and
    mixes in a sample at t = 1e300, one at t = 1.7e10 and a run each 4.9 s ahead of the last;
    `eagle-tuner telemetry --record` records what it believes and `eagle-tuner review` reviews it.
    Before: all of them were recorded and the review died of a SimError / OverflowError traceback."""
    ep = free_loopback_endpoint()
    path = tmp_path / "rec.mcap"
    stop = threading.Event()
    sent = {"bad": 0, "good": 0}

    def publish(raw) -> None:
        t0, seq = time.monotonic(), 0
        injected = False
        while not stop.is_set():
            now = time.monotonic() - t0
            seq += 1
            raw.put("eagle/tb-1/telemetry", encode(_sample(now, seq, roll_deg=2.0 * math.sin(now))))
            sent["good"] += 1
            if now > 1.0 and not injected:
                injected = True
                for k, t in enumerate([1e300, 1.7e10] + [now + 4.9 * j for j in range(1, 20)]):
                    raw.put("eagle/tb-1/telemetry", encode(_sample(t, seq + 1 + k)))
                    sent["bad"] += 1
                seq += 21
            time.sleep(0.005)

    with raw_session(listen=(ep,)) as raw, base_protocol_vehicle(raw, "tb-1"):
        th = threading.Thread(target=publish, args=(raw,), daemon=True)
        th.start()
        out = io.StringIO()
        try:
            with contextlib.redirect_stdout(out):
                code = main(
                    [
                        "telemetry",
                        "--vehicle",
                        "tb-1",
                        "--connect",
                        ep,
                        "--record",
                        str(path),
                        "--duration",
                        "4",
                        "--quiet",
                        "--no-audit",
                    ]
                )
        finally:
            stop.set()
            th.join(5.0)
    assert code == 0, out.getvalue()
    summary = out.getvalue().strip().splitlines()[-1]
    assert sent["bad"] == 21 and sent["good"] > 100, sent
    log = load(str(path))
    print(f"\n{summary}; recorded t in [{log.t.min():.3f}, {log.t.max():.3f}] s")
    assert log.t.max() < 10.0, "an extreme t was recorded"
    bad = int(summary.split(", bad ")[1].split(",")[0])
    assert bad >= 20, summary  # the range refused one, the rate all but at most one of the run
    code, text, err = _review(str(path), "--no-fit")
    assert code == 0 and "Traceback" not in err, err
    assert "what-if with" in text


# -- the review says what it cannot do -----------------------------------------------------------


def test_a_flight_longer_than_the_simulator_flies_is_refused_in_one_line(tmp_path):
    path = tmp_path / "long.mcap"
    _write_mcap(path, [_sample(10.0 + k, k, roll_deg=math.sin(k)) for k in range(4000)])  # 3999 s armed
    code, text, err = _review(str(path), "--no-fit")
    assert code == 0 and err == "", err
    line = next(s for s in text.splitlines() if s.startswith("flight #0"))
    print("\n" + line)
    assert "what-if: cannot, because flight span (s) = 3999.0: expected at most 3600 s" in line
    assert "tracking bias (mean error, airborne)" in text  # the rest of the review is there
    code, text, _ = _review(str(path), "--no-fit", "--json")
    fl = json.loads(text)["flights"][0]
    assert fl["what_if"] is None and "at most 3600 s" in fl["what_if_error"]


def test_a_recording_with_an_extreme_time_is_refused_in_one_line(tmp_path):
    path = tmp_path / "extreme.mcap"
    _write_mcap(path, [_sample(1e300 if k == 7 else k * 0.01, k) for k in range(50)])
    code, text, err = _review(str(path))
    assert code == 1 and text == "", text
    assert err.strip().count("\n") == 0 and "eagle/tb-1/telemetry[7].t = 1e+300" in err, err


def test_the_review_tab_says_what_it_cannot_open_or_fly_and_a_failing_loader_tells_the_page(
    tmp_path, viser_socket, wait_for, panel_context
):
    import viser

    from eagle_tuner.app.panels.review import ReviewPanel
    from eagle_tuner.app.session import TuningSession

    extreme, long = tmp_path / "extreme.mcap", tmp_path / "long.mcap"
    _write_mcap(extreme, [_sample(1e300 if k == 7 else k * 0.01, k) for k in range(50)])
    _write_mcap(long, [_sample(10.0 + 2.0 * k, k) for k in range(2000)])  # 3998 s
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    built = []
    session = TuningSession(presets.load("eagle-2018"))
    server.on_client_connect(lambda client: built.append(ReviewPanel(panel_context(client, session))))
    try:
        viser_socket(server.get_port())
        rv = wait_for(lambda: built and built[0], 10.0)
        assert rv.open_bytes("extreme.mcap", extreme.read_bytes())
        wait_for(lambda: rv.error is not None, 15.0)
        assert "cannot open extreme.mcap" in rv.source.content and "[7].t = 1e+300" in rv.source.content

        assert rv.open_bytes("long.mcap", long.read_bytes())
        wait_for(lambda: rv.track is not None and rv.error is None, 15.0)
        assert rv._job.wait(5.0)
        assert rv.start_whatif()
        wait_for(lambda: "what-if failed" in rv.whatif_state.content, 15.0)
        assert "at most 3600 s to simulate" in rv.whatif_state.content

        # Whatever the loader meets that nobody expected is said on the page; the open track stays.
        track = rv.track
        real = rv._set_track

        def broken(tr, **kw):
            if tr is not track:
                raise OverflowError("cannot convert float infinity to integer")
            return real(tr, **kw)

        rv._set_track = broken
        assert rv.open_bytes("again.mcap", long.read_bytes())
        wait_for(lambda: rv.error is not None, 15.0)
        assert "cannot show again.mcap" in rv.source.content and "OverflowError" in rv.source.content
        assert rv.track is track and rv._job.wait(5.0)
        # And a job that raises outside every panel's own catch: the page is told all the same.
        rv._job.start(lambda: 1 / 0)
        wait_for(lambda: "review failed" in rv.source.content, 5.0)
        assert "ZeroDivisionError" in rv.source.content and rv._job.failures == 1
    finally:
        for rv in built:
            with contextlib.suppress(Exception):
                rv.close()
        server.stop()


def test_a_long_flight_still_opens_in_the_review_data():
    # The timeline's arithmetic at the range's end: no overflow, a finite slider.
    from eagle_tuner.app.panels.review import _slider_range

    a, b = _slider_range(0.0, T_RANGE[1])
    assert np.isfinite([a, b]).all() and b >= T_RANGE[1]
