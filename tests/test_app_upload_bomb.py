"""An upload must not hurt the other users (issue 11 item 7).

The attack: a 33 KB MCAP whose zstd chunk inflates to 1 GiB, uploaded to the Fit tab, added 1 GB
to the app and other tabs' round trips rose from 13 ms to 90-350 ms while `fit` ran for > 90 s.
Here the same kind of file is made in the test (streamed: the test never holds the inflated
gigabyte) and uploaded through viser's websocket upload messages from one tab while a second tab
keeps editing a weight; the upload is refused with a message, the app's memory does not take the
gigabyte, and the other tab gets every answer. An upload declaring more than the app's limit is
dropped before any of it is buffered, with a notice.
"""

from __future__ import annotations

import json
import statistics
import struct
import time
import uuid

import pytest
import zstandard
from browser_helpers import CallbackWatch, ViserSocket, wait_for

from eagle_tuner.app._viser_private import element_id
from eagle_tuner.app.server import MAX_UPLOAD_BYTES, AppOptions, start_app
from eagle_tuner.core import presets

pytestmark = pytest.mark.timeout(240)

MAGIC = b"\x89MCAP0\r\n"
INFLATED = 2**30  # what the chunk decompresses to


def _s(text: str) -> bytes:
    b = text.encode()
    return struct.pack("<I", len(b)) + b


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def bomb_mcap() -> bytes:
    """A small MCAP whose one zstd chunk holds INFLATED bytes of telemetry messages (MCAP spec)."""
    tm = json.dumps(
        {
            "schema": "eagle.telemetry/1",
            "vehicle": "sim-1",
            "seq": 0,
            "t": 0.0,
            "q": [1, 0, 0, 0],
            "w": [0, 0, 0],
            "n_hat": [0, 0, 0],
            "u": [0, 0, 0],
            "q_ref": [1, 0, 0, 0],
            "gains_id": "0" * 16,
            "armed": True,
            "thrust": 0.0,
        }
    ).encode()
    message = _record(0x05, struct.pack("<HIQQ", 1, 0, 0, 0) + tm)
    block = message * (2**20 // len(message))  # about 1 MiB of whole records
    n_blocks = INFLATED // len(block) + 1
    cctx = zstandard.ZstdCompressor(level=3).compressobj()
    parts = [cctx.compress(block) for _ in range(n_blocks)]
    compressed = b"".join(parts) + cctx.flush()
    size = len(block) * n_blocks
    chunk = struct.pack("<QQQI", 0, 0, size, 0) + _s("zstd") + struct.pack("<Q", len(compressed)) + compressed
    channel = _record(0x04, struct.pack("<HH", 1, 0) + _s("eagle/sim-1/telemetry") + _s("json") + b"\0\0\0\0")
    return b"".join(
        [
            MAGIC,
            _record(0x01, _s("") + _s("bomb")),
            channel,
            _record(0x06, chunk),
            _record(0x0F, b"\0\0\0\0"),
            _record(0x02, struct.pack("<QQI", 0, 0, 0)),
            MAGIC,
        ]
    )


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return 0.0


def _upload(sock, button_uuid: str, name: str, data: bytes, *, declared: int | None = None) -> None:
    """What viser's client sends for an upload: a start, then parts of at most 1 MiB."""
    tid = str(uuid.uuid4())
    step = 2**20
    parts = [data[i : i + step] for i in range(0, len(data), step)] or [b""]
    sock.send(
        {
            "type": "FileTransferStartUpload",
            "source_component_uuid": button_uuid,
            "transfer_uuid": tid,
            "filename": name,
            "mime_type": "application/octet-stream",
            "part_count": len(parts),
            "size_bytes": len(data) if declared is None else declared,
        }
    )
    for i, p in enumerate(parts):
        sock.send(
            {
                "type": "FileTransferPart",
                "source_component_uuid": button_uuid,
                "transfer_uuid": tid,
                "part_index": i,
                "content": p,
            }
        )


def _round_trip(sock, tab, value: float) -> float:
    """Seconds from a weight edit sent to its K table received by that tab's socket."""
    gains = element_id(tab.tuning.gains)
    n = len(sock.updates_of(gains))
    t0 = time.perf_counter()
    sock.set_value(element_id(tab.tuning.handles["control.Q[2]"]), value)
    wait_for(lambda: len(sock.updates_of(gains)) > n, 15.0, interval=0.002)
    return time.perf_counter() - t0


@pytest.fixture(scope="module")
def app():
    handle = start_app(
        presets.load("eagle-2018"), options=AppOptions(port=0, connect=(), sim_vehicle=False, live_sim=False)
    )
    try:
        assert handle.wait_ready(60.0), handle.shared.warm_error
        yield handle
    finally:
        handle.stop()


def _tab(app):
    before = set(app.shared.tabs)
    s = ViserSocket(app.port)
    s.tab = app.shared.tabs[wait_for(lambda: set(app.shared.tabs) - before, 10.0).pop()]
    return s


def test_a_zip_bomb_upload_is_refused_and_the_other_tab_keeps_its_answers(app):
    data = bomb_mcap()
    assert len(data) < 200_000  # a small file...
    uploader, other = _tab(app), _tab(app)
    try:
        fit = uploader.tab.panels["Fit"]
        quiet = [_round_trip(other, other.tab, 1.0 + 0.01 * (i % 2)) for i in range(10)]
        rss0 = _rss_mb()
        _upload(uploader, element_id(fit.upload), "bomb.mcap", data)
        wait_for(lambda: "fitting" in fit.status.content, 10.0)
        during, peak = [], rss0
        # Until the outcome is there, not while the job runs: the status says "fitting" a moment
        # before the job's thread exists, and a loop on `running` could end before it began (CI)
        while fit.error is None and fit.result is None:
            during.append(_round_trip(other, other.tab, 1.0 + 0.01 * (len(during) % 2)))
            peak = max(peak, _rss_mb())
            time.sleep(0.05)
            assert len(during) < 3000, "the fit did not end"
        assert fit.wait(30.0), "the fit's thread did not end"
        assert fit.error is not None, f"no refusal: status {fit.status.content!r}, result {fit.result!r}"
        assert "cannot fit" in fit.status.content, fit.status.content
        print(
            f"\nround trip of the other tab: median {statistics.median(quiet) * 1e3:.1f} ms quiet, "
            f"{statistics.median(during) * 1e3:.1f} ms during the upload's fit ({len(during)} edits); "
            f"app RSS {rss0:.0f} -> peak {peak:.0f} MB; refused with: {fit.status.content}"
        )
        assert during, "no edit was answered while the fit ran"
        assert peak - rss0 < 300, "the inflated upload was held by the app itself"
        assert uploader.alive and other.alive
    finally:
        uploader.close()
        other.close()


def test_an_upload_declaring_more_than_the_limit_is_dropped_with_a_notice(app):
    sock = _tab(app)
    watch = CallbackWatch(app.server)
    try:
        fit = sock.tab.panels["Fit"]
        status = fit.status.content
        _upload(sock, element_id(fit.upload), "huge.mcap", b"x" * 1000, declared=MAX_UPLOAD_BYTES + 1)
        note = wait_for(
            lambda: next(
                (
                    n
                    for n in sock.of_type("NotificationShowMessage")
                    if n["props"]["title"] == "Upload refused"
                ),
                None,
            ),
            10.0,
        )
        assert "huge.mcap" in note["props"]["body"] and "at most 64 MiB" in note["props"]["body"]
        # Every message of the upload handled, and every callback that queued run: whatever the
        # upload was going to start has started by now.
        sock.handled(sock.tab.client)
        watch.drain()
        assert fit.status.content == status and not fit.busy  # nothing was fitted
    finally:
        watch.close()
        sock.close()


def test_closing_the_tab_ends_its_upload_worker(app):
    import multiprocessing

    sock = _tab(app)
    fit = sock.tab.panels["Fit"]
    _upload(sock, element_id(fit.upload), "bomb.mcap", bomb_mcap())
    wait_for(lambda: fit.busy and multiprocessing.active_children(), 20.0)
    sock.close()
    wait_for(lambda: not fit.busy, 20.0)
    wait_for(lambda: not multiprocessing.active_children(), 10.0)
    assert "cancelled" in fit.status.content
