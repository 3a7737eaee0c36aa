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

from eagle_tuner.app._viser_private import element_id, upload_ledger
from eagle_tuner.app.server import MAX_UPLOAD_BYTES, AppOptions, start_app
from eagle_tuner.core import presets

pytestmark = pytest.mark.timeout(240)

MAGIC = b"\x89MCAP0\r\n"
INFLATED = 2**30  # what the chunk decompresses to
MiB = 2**20


def _s(text: str) -> bytes:
    b = text.encode()
    return struct.pack("<I", len(b)) + b


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def bomb_mcap(*, inflated: int = INFLATED, chunk_bytes: int | None = None) -> bytes:
    """A small MCAP whose zstd chunks hold `inflated` bytes of telemetry messages (MCAP spec).

    One chunk by default (refused before inflating: it declares more than a chunk may); with
    `chunk_bytes`, chunks of at most that size, each one allowed, so the reader must inflate and
    parse them: the slow kind of upload.
    """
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
    per_chunk = inflated if chunk_bytes is None else chunk_bytes
    blocks_per_chunk = max(1, per_chunk // len(block)) + (1 if chunk_bytes is None else 0)
    n_chunks = max(1, -(-inflated // (blocks_per_chunk * len(block))))
    records = [MAGIC, _record(0x01, _s("") + _s("bomb"))]
    records.append(
        _record(0x04, struct.pack("<HH", 1, 0) + _s("eagle/sim-1/telemetry") + _s("json") + b"\0\0\0\0")
    )
    for _ in range(n_chunks):
        cctx = zstandard.ZstdCompressor(level=3).compressobj()
        compressed = b"".join(cctx.compress(block) for _ in range(blocks_per_chunk)) + cctx.flush()
        size = len(block) * blocks_per_chunk
        chunk = (
            struct.pack("<QQQI", 0, 0, size, 0) + _s("zstd") + struct.pack("<Q", len(compressed)) + compressed
        )
        records.append(_record(0x06, chunk))
    records += [_record(0x0F, b"\0\0\0\0"), _record(0x02, struct.pack("<QQI", 0, 0, 0)), MAGIC]
    return b"".join(records)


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
    s.tab = app.shared.tabs[wait_for(lambda: set(app.shared.tabs) - before, 30.0).pop()]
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
    # Allowed chunks (30 MiB each, 8 of them) that the worker must inflate and parse: still
    # working when the tab closes (a one-chunk bomb is now refused before inflating, too fast)
    _upload(sock, element_id(fit.upload), "slow.mcap", bomb_mcap(inflated=224 * MiB, chunk_bytes=30 * MiB))
    wait_for(lambda: fit.busy and multiprocessing.active_children(), 20.0)
    sock.close()
    wait_for(lambda: not fit.busy, 20.0)
    wait_for(lambda: not multiprocessing.active_children(), 10.0)
    assert "cancelled" in fit.status.content


# -- bounded by what arrives, not by what is declared ----------------------------------------------


def _start(sock, button: str, tid: str, name: str, size: int, parts: int) -> None:
    sock.send(
        {
            "type": "FileTransferStartUpload",
            "source_component_uuid": button,
            "transfer_uuid": tid,
            "filename": name,
            "mime_type": "application/octet-stream",
            "part_count": parts,
            "size_bytes": size,
        }
    )


def _part(sock, button: str, tid: str, index: int, content: bytes) -> None:
    sock.send(
        {
            "type": "FileTransferPart",
            "source_component_uuid": button,
            "transfer_uuid": tid,
            "part_index": index,
            "content": content,
        }
    )


def _refusals(sock, name: str) -> list[str]:
    return [
        n["props"]["body"]
        for n in sock.of_type("NotificationShowMessage")
        if n["props"]["title"] == "Upload refused" and name in n["props"]["body"]
    ]


class _Peak:
    """The app's (this process's) largest RSS while it runs, sampled every 20 ms."""

    def __init__(self):
        import threading

        self.peak = _rss_mb()
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        while not self._stop.wait(0.02):
            self.peak = max(self.peak, _rss_mb())

    def stop(self) -> float:
        self._stop.set()
        self._t.join()
        return max(self.peak, _rss_mb())


@pytest.mark.parametrize(
    "declared, parts, why",
    [
        (1000, 301, "expected parts of 1024 B or more"),  # the attack as found: refused at its start
        (1000, 1, "sent more than the 1000 B it declared"),  # dropped at its first part
        (8 * MiB, 300, f"sent more than the {8 * MiB} B it declared"),  # dropped at the 9th part
    ],
    ids=["1000B-in-301-parts", "1000B-in-1-part", "8MiB-in-300-parts"],
)
def test_parts_beyond_what_was_declared_are_dropped_and_their_memory_freed(app, declared, parts, why):
    # The attack as found: declare 1000 bytes, then send 300 parts of 1 MiB and never the
    # last. viser buffered every part (app RSS 231 -> 537 MB, 529 MB after the tab closed).
    sock = _tab(app)
    try:
        fit = sock.tab.panels["Fit"]
        button = element_id(fit.upload)
        buffers = sock.tab.client.gui._current_file_upload_states  # viser's, read to see them freed
        cid = sock.tab.client.client_id
        status = fit.status.content
        name = f"attack-{declared}-{parts}.mcap"
        tid = str(uuid.uuid4())
        block = b"\xa5" * MiB  # one object sent 300 times: the test itself holds 1 MiB
        _round_trip(sock, sock.tab, 1.0)
        rss0 = _rss_mb()
        peak = _Peak()
        _start(sock, button, tid, name, declared, parts)
        for i in range(300):
            _part(sock, button, tid, i, block)
            if i == 4 and declared > 1000:  # while it is within what it declared, viser holds it
                wait_for(lambda: tid in buffers, 10.0)
        _round_trip(sock, sock.tab, 1.01)  # answered after every part before it was handled
        grown = peak.stop() - rss0
        print(f"\n{name}: app RSS {rss0:.0f} MB, peak +{grown:.0f} MB while 300 MiB arrived")
        assert grown < 60, (
            f"the app grew by {grown:.0f} MB while 300 MiB of parts beyond the declaration arrived"
        )
        assert tid not in buffers, "the dropped transfer's parts are still held by viser"
        body = wait_for(lambda: _refusals(sock, name), 30.0)[0]
        assert why in body, body
        ledger = upload_ledger(app.server)
        assert ledger is not None and ledger.in_flight(cid) == 0
        assert sock.alive and fit.status.content == status and not fit.busy  # nothing was fitted
    finally:
        sock.close()


def test_unfinished_uploads_of_one_tab_add_up_to_the_limit_at_most(app):
    # Each within the limit, together beyond it: the second start is refused before any part.
    sock = _tab(app)
    try:
        review = sock.tab.panels["Review"]
        button = element_id(review.upload)
        buffers = sock.tab.client.gui._current_file_upload_states
        first, second = str(uuid.uuid4()), str(uuid.uuid4())
        _start(sock, button, first, "first.mcap", 40 * MiB, 40)
        _part(sock, button, first, 0, b"\0" * MiB)
        _start(sock, button, second, "second.mcap", 40 * MiB, 40)
        body = wait_for(lambda: _refusals(sock, "second.mcap"), 30.0)[0]
        assert "still arriving" in body and "at most 64 MiB in all" in body, body
        assert first in buffers and second not in buffers
        assert not _refusals(sock, "first.mcap")
    finally:
        sock.close()
    # Closing the tab forgets its unfinished upload (and viser frees it).
    ledger = upload_ledger(app.server)
    wait_for(lambda: ledger.transfers() == 0, 10.0)


def test_a_complete_upload_in_parts_of_the_browsers_size_still_arrives(app, tmp_path):
    # What viser's own client sends (512 KiB parts, the last shorter): counted, and let through.
    sock = _tab(app)
    try:
        review = sock.tab.panels["Review"]
        button = element_id(review.upload)
        data = b"not a recording " * 50_000  # 800 kB: two parts
        tid = str(uuid.uuid4())
        step = 512 * 1024
        chunks = [data[i : i + step] for i in range(0, len(data), step)]
        _start(sock, button, tid, "two-parts.dat", len(data), len(chunks))
        for i, c in enumerate(chunks):
            _part(sock, button, tid, i, c)
        wait_for(
            lambda: "two-parts.dat" in review.source.content and "cannot open" in review.source.content, 20.0
        )
        assert not _refusals(sock, "two-parts.dat")
        assert upload_ledger(app.server).in_flight(sock.tab.client.client_id) == 0
    finally:
        sock.close()
