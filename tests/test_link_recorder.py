"""link/recorder.py: MCAP with JSON schemas; a recording killed mid-flight loses at most the last second."""

import json
import os
import signal
import time

import pytest
from link_helpers import Proc, free_loopback_endpoint, gainset, vehicle_node

from eagle_tuner.link.recorder import Recorder
from eagle_tuner.protocol.messages import Telemetry


def _tm(seq):
    return Telemetry(
        vehicle="rec-1",
        seq=seq,
        t=seq / 238,
        q=(1, 0, 0, 0),
        w=(0.1, 0, 0),
        n_hat=(0, 0, 0),
        u=(0.01, 0, 0),
        q_ref=(1, 0, 0, 0),
        gains_id="abc",
        armed=True,
        thrust=0.5,
        stamp=1e9 + seq / 238,
        recv=1e9 + seq / 238 + 0.001,
    )


def _messages_of_truncated(path):
    """Read records until the file ends (a killed writer leaves no footer): what a viewer recovers."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    out, channels = [], {}
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, emit_chunks=False).records:
                if isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                elif isinstance(rec, Message):
                    out.append((channels[rec.channel_id], rec.log_time, json.loads(rec.data)))
        except Exception:  # the truncated tail
            pass
    return out


def test_round_trip_with_schemas(tmp_path):
    from mcap.reader import make_reader

    path = tmp_path / "r.mcap"
    with Recorder(path, metadata={"vehicle": "rec-1"}) as rec:
        rec.write_gains("rec-1", gainset())
        for i in range(500):
            rec.write_telemetry(_tm(i))
    with open(path, "rb") as f:
        reader = make_reader(f)
        msgs = list(reader.iter_messages())
        assert len(msgs) == 501
        schema, channel, message = [m for m in msgs if m[1].topic.endswith("telemetry")][-1]
        assert channel.topic == "eagle/rec-1/telemetry" and channel.message_encoding == "json"
        assert schema.encoding == "jsonschema" and json.loads(schema.data)["title"] == "eagle.telemetry/1"
        body = json.loads(message.data)
        assert (
            body["seq"] == 499
            and body["q"] == [1, 0, 0, 0]
            and message.log_time == int((1e9 + 499 / 238 + 0.001) * 1e9)
        )
        assert [m.sequence for _, c, m in msgs if c.topic.endswith("telemetry")] == list(range(500))


def test_options_are_checked(tmp_path):
    with pytest.raises(ValueError, match="flush_interval"):
        Recorder(tmp_path / "x.mcap", flush_interval=5.0)
    with pytest.raises(ValueError, match="writable"):
        Recorder(tmp_path / "no" / "such" / "dir.mcap")


def test_flushes_at_least_every_interval(tmp_path):
    path = tmp_path / "f.mcap"
    rec = Recorder(path, flush_interval=0.1)
    try:
        rec.write_telemetry(_tm(0))
        time.sleep(0.15)
        rec.tick()  # nothing new arrived, the clock alone finishes the chunk
        assert rec.flushes >= 1
        assert [m[2]["seq"] for m in _messages_of_truncated(path)] == [0]
    finally:
        rec.close()


def test_a_killed_recording_loses_at_most_one_second(tmp_path):
    import sys

    ep = free_loopback_endpoint()
    path = tmp_path / "crash.mcap"
    with vehicle_node(ep, name="rec-1"):
        proc = Proc(
            [
                sys.executable,
                "-m",
                "eagle_tuner",
                "telemetry",
                "--vehicle",
                "rec-1",
                "--connect",
                ep,
                "--record",
                str(path),
            ]
        )
        try:
            proc.wait_line("rec-1:", 15)  # the first once-a-second status line: samples are flowing
            time.sleep(1.7)
            t_kill = time.time()
            os.kill(proc.pid, signal.SIGKILL)
            proc.p.wait(10)
        finally:
            proc.kill()
    msgs = [m for m in _messages_of_truncated(path) if m[0] == "eagle/rec-1/telemetry"]
    assert len(msgs) > 238
    last = max(m[1] for m in msgs) / 1e9
    assert t_kill - last <= 1.0, f"lost {t_kill - last:.2f} s"
    seqs = [m[2]["seq"] for m in msgs]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))


def test_times_that_do_not_fit_mcap_are_skipped_and_the_file_stays_valid(tmp_path):
    import dataclasses

    from mcap.reader import make_reader

    path = tmp_path / "bad.mcap"
    with Recorder(path) as rec:
        assert rec.write_telemetry(_tm(0))
        assert not rec.write_telemetry(dataclasses.replace(_tm(1), stamp=1e12))  # struct.error before
        assert not rec.write_telemetry(dataclasses.replace(_tm(2), stamp=-5.0))
        assert not rec.write_telemetry(dataclasses.replace(_tm(3), gains_id="\ud800"))
        assert not rec.write_gains("rec-1", {**gainset(), "K": float("inf")})
        assert rec.write_telemetry(_tm(4))
        assert rec.skipped == 4 and "stamp" in rec.last_skip
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None  # the index was written
        seqs = [json.loads(m.data)["seq"] for _s, _c, m in reader.iter_messages()]
    assert seqs == [0, 4]


def _telemetry(n, **over):
    msg = {
        "schema": "eagle.telemetry/1",
        "vehicle": "spoof-1",
        "seq": n,
        "t": n / 238,
        "q": [1.0, 0.0, 0.0, 0.0],
        "w": [0.0, 0.0, 0.0],
        "n_hat": [0.0, 0.0, 0.0],
        "u": [0.0, 0.0, 0.0],
        "q_ref": [1.0, 0.0, 0.0, 0.0],
        "gains_id": "0123456789abcdef",
        "armed": True,
        "thrust": 0.5,
        "stamp": time.time(),
    }
    msg.update(over)
    return json.dumps(msg).encode()


BAD_TELEMETRY = [
    {"stamp": 1e12},
    {"stamp": -5},
    {"gains_id": "\ud800"},  # sent as the JSON escape
    {"gains_id": "x" * 5000},
    {"seq": "12"},
    {"seq": [1]},
    {"seq": 1e30},
    {"seq": 10**400},
    {"t": 1e400},
    {"q": [1, 0, 0, "0"]},
    {"armed": "yes"},
    {"vehicle": "\ud800"},
]


def test_the_recorder_counts_and_skips_bad_telemetry_from_a_real_publisher(tmp_path):
    """`eagle-tuner telemetry --record` once died of "stamp": 1e12 (struct.error, no index) and of a
    gains_id "\\ud800" in its status line. Every bad message is now counted; the MCAP stays valid."""
    import zenoh
    from link_helpers import base_protocol_vehicle, raw_session, spawn_cli
    from mcap.reader import make_reader

    ep = free_loopback_endpoint()
    path = tmp_path / "spoof.mcap"
    # A base-protocol vehicle that checks nothing publishes bad fields (link_helpers).
    with raw_session(listen=(ep,)) as pub_s, base_protocol_vehicle(pub_s, "spoof-1"):
        pub = pub_s.declare_publisher("eagle/spoof-1/telemetry", encoding=zenoh.Encoding.APPLICATION_JSON)
        with spawn_cli(
            "telemetry", "--vehicle", "spoof-1", "--record", str(path), "--duration", "3", "--connect", ep
        ) as proc:
            # Until the CLI has run its 3 s (its start takes seconds on a loaded machine), at most 30 s.
            end = time.monotonic() + 30.0
            seq = 0
            while time.monotonic() < end and proc.p.poll() is None:
                pub.put(_telemetry(seq))
                seq += 1
                for over in BAD_TELEMETRY:
                    pub.put(_telemetry(seq, **over))
                pub.put(b"\xff\xfe not json")
                time.sleep(0.01)
            rc = proc.p.wait(timeout=20)
            out = proc.p.stdout.read()
    assert rc == 0, out
    summary = [line for line in out.splitlines() if line.startswith("summary spoof-1")]
    assert summary, out
    received = int(summary[0].split("received ")[1].split(",")[0])
    bad = int(summary[0].split("bad ")[1].split(",")[0])
    assert received > 20 and bad >= 10 * received, summary[0]  # 13 bad per good one, minus start-up loss
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        msgs = [json.loads(m.data) for _s, c, m in reader.iter_messages() if c.topic.endswith("telemetry")]
    assert len(msgs) == received and all(m["gains_id"] == "0123456789abcdef" for m in msgs)
