"""link/recorder.py: MCAP with JSON schemas; a recording killed mid-flight loses at most the last second."""

import json
import os
import signal
import time

import pytest
from link_helpers import Proc, free_loopback_endpoint, gainset, vehicle_node

from eagle_tuner.link.messages import Telemetry
from eagle_tuner.link.recorder import Recorder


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
