"""`SerialAirframe`: a flight controller running the EAGLE C core (eagle_tuner/firmware), behind a
serial line, as the `Airframe` a `VehicleNode` puts on Zenoh (docs/firmware.md, "The companion
computer").

What stays here, on the companion computer: the protocol on Zenoh, the node's own validation of
every push (the controller checks again, on its own model), the translation of the controller's
state stream into ``eagle.telemetry/1``, and the line's statistics. What the controller decides
alone: whether a set flies (its RESULT), when it swaps (a sample boundary), arming.

One reader thread reads the line, resynchronises after garbage (`firmware.wire.Deframer`), calls
``on_sample`` once per STATE frame and hands replies to the caller that waits for them by token.
`apply` uploads the set in chunks (stop and wait, each chunk acked with the next offset, resent on
silence) and returns once the controller says it flies it; it raises `core.gainset.Rejected` with
the controller's code, or `FlightControllerUnreachable` if the line is silent. A line silent for
longer than ``link_timeout`` fails every request at once (no request waits on a cut cable).
"""

from __future__ import annotations

import itertools
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np
import serial  # pyserial

from ..core import gainset as gs_mod
from ..core.vehicle_loop import LOOP_HZ
from ..firmware import wire
from .airframe import Airframe, AirframeSample, FlightControllerUnreachable, Kind

__all__ = ["SerialAirframe", "DEFAULT_BAUD", "LinkStats"]

log = logging.getLogger(__name__)

#: 238 state frames of 101 bytes are 24 kB/s, 240 kbit/s with start and stop bits: 460800 baud is
#: the smallest standard rate that carries them (52 % busy); 921600 leaves room for uploads.
DEFAULT_BAUD = 921600
#: Gain-set bytes in flight during an upload: 4 chunks (~0.9 kB of frames) fit a 1 kB receive ring.
_WINDOW = 4 * wire.CHUNK_MAX
_CMD_NAMES = {wire.Msg.ARM: "arm", wire.Msg.DISARM: "disarm", wire.Msg.REFERENCE: "reference"}


#: What the reader files under a (type, token) key for a waiting request (never a State).
_Reply = wire.Info | wire.ChunkAck | wire.Result | wire.CmdAck | wire.WireErrorReply


class SerialLine(Protocol):
    """What `SerialAirframe` uses of an open line: a pyserial ``Serial`` (pyserial has no types) or a
    test's stand-in."""

    def read(self, size: int = 1, /) -> bytes: ...

    def write(self, data: bytes, /) -> int | None: ...

    def close(self) -> None: ...


class LinkStats(dict):
    """Counters of the serial line (a dict: frames, crc_errors, cobs_errors, overflows, bytes,
    state_frames, lost_frames, replies, unparsed, reconnects, busy_waits (uploads the controller
    asked to retry later), last_rx_age_s)."""


class SerialAirframe(Airframe):
    """The `Airframe` of a flight controller on a serial line (module doc).

    Parameters (keyword-only after ``port``): ``baud`` (ignored by a pseudo-terminal),
    ``model`` (the companion's model of the airframe, e.g. ``VehicleModel.from_params``; the node
    judges pushes on it and the controller reports whether its own is the same), ``kind``,
    ``link_timeout`` (s of silence after which the line counts as down: 2 s is 476 missing state
    frames, and long enough that a loaded companion computer's late reader is not taken for a cut
    cable), ``upload_timeout`` (s
    one apply may take), ``connect_timeout`` (s to wait for the controller's INFO).
    ``port`` is a device path, a pyserial URL, or an open pyserial-like object (read/write/close).
    """

    kind: Kind = "hardware"

    def __init__(
        self,
        port: str | SerialLine,
        *,
        baud: int = DEFAULT_BAUD,
        model: gs_mod.VehicleModel | None = None,
        kind: Kind = "hardware",
        link_timeout: float = 2.0,
        upload_timeout: float = 1.5,
        connect_timeout: float = 5.0,
    ) -> None:
        if isinstance(baud, bool) or not isinstance(baud, int) or not 50 <= baud <= 20_000_000:
            raise ValueError(f"baud = {baud!r}: expected an integer rate in [50, 20000000] bit/s")
        self.kind = kind
        self._port_name = port if isinstance(port, str) else None
        self._baud = baud
        self._model = model
        self.link_timeout = float(link_timeout)
        self.upload_timeout = float(upload_timeout)
        self._ser = self._open(port)
        self._write_lock = threading.Lock()
        self._upload_lock = threading.Lock()
        self._cond = threading.Condition()
        self._replies: dict[tuple[int, int], _Reply] = {}
        self._tokens = itertools.count(1)
        self._deframer = wire.Deframer()
        self._stop = threading.Event()
        self._on_sample: Callable[[AirframeSample], None] | None = None
        self._state: wire.State | None = None
        self._info: wire.Info | None = None
        self._last_rx = 0.0
        self._last_seq: int | None = None
        self._armed = False
        self._q_ref: tuple = (1.0, 0.0, 0.0, 0.0)
        self._fs = LOOP_HZ
        self.stats = LinkStats(
            state_frames=0, lost_frames=0, replies=0, unparsed=0, reconnects=0, sample_errors=0, busy_waits=0
        )
        self.last_result: wire.Result | None = None  #: the controller's answer to the last upload
        #: called with every RESULT the controller sends (quick; the CLI prints them)
        self.on_result: Callable[[wire.Result], None] | None = None
        self.results: list[wire.Result] = []  #: its last 100 answers, oldest first
        self._reader = threading.Thread(target=self._read_loop, name="eagle-serial-reader", daemon=True)
        self._reader.start()
        try:
            self._info = self.request_info(timeout=connect_timeout)
        except FlightControllerUnreachable:
            self.close()
            raise
        self._fs = self._info.fs
        self._armed = self._info.armed
        if model is not None and wire.model_id(model) != self._info.model_id:
            log.warning(
                "the flight controller's own model (%s) differs from the companion's (%s, %s): "
                "pushes designed on the companion's model will be refused `model` by the controller",
                self._info.model_id,
                wire.model_id(model),
                model.source,
            )

    # -- the line ----------------------------------------------------------------------------------
    def _open(self, port: str | SerialLine) -> SerialLine:
        if not isinstance(port, str):
            return port
        try:
            return serial.serial_for_url(port, baudrate=self._baud, timeout=0.05, write_timeout=0.5)
        except (serial.SerialException, OSError, ValueError) as e:
            raise FlightControllerUnreachable(f"cannot open serial port {port!r}: {e}") from None

    def _write(self, data: bytes) -> None:
        try:
            with self._write_lock:
                self._ser.write(data)
        except (serial.SerialException, OSError) as e:
            raise FlightControllerUnreachable(f"serial write failed: {e}") from None

    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                n = getattr(self._ser, "in_waiting", 0) or 1
                data = self._ser.read(min(max(n, 1), 4096))
            except (serial.SerialException, OSError, TypeError, AttributeError) as e:
                if self._stop.is_set():
                    return
                log.warning("serial read failed (%s); reopening", e)
                self._reopen()
                continue
            if data:
                self._last_rx = time.monotonic()
                for msg_type, version, payload in self._deframer.feed(data):
                    self._dispatch(msg_type, version, payload)

    def _reopen(self) -> None:
        """A port that vanished (a cable pulled, a controller reset) is opened again when it returns."""
        try:
            self._ser.close()
        except Exception:
            pass
        while not self._stop.wait(0.5):
            if self._port_name is None:
                continue
            try:
                self._ser = serial.serial_for_url(
                    self._port_name, baudrate=self._baud, timeout=0.05, write_timeout=0.5
                )
                self.stats["reconnects"] += 1
                return
            except (serial.SerialException, OSError, ValueError):
                continue

    def _dispatch(self, msg_type: int, version: int, payload: bytes) -> None:
        try:
            msg = wire.parse(msg_type, version, payload)
        except wire.WireError:
            self.stats["unparsed"] += 1
            return
        if isinstance(msg, wire.State):
            self._on_state(msg)
            return
        self.stats["replies"] += 1
        if isinstance(msg, wire.Info):
            key = (wire.Msg.INFO, 0)
            self._armed = msg.armed
        elif isinstance(msg, (wire.ChunkAck, wire.Result)):
            key = (wire.Msg.CHUNK_ACK, msg.token)
        elif isinstance(msg, wire.CmdAck):
            key = (wire.Msg.CMD_ACK, msg.token)
            self._armed = msg.armed
        else:  # ERROR: wakes whoever waits on that message type
            key = (wire.Msg.ERROR, msg.msg_type)
        with self._cond:
            self._replies[key] = msg
            if len(self._replies) > 64:  # answers nobody waits for any more
                for k in list(self._replies)[:32]:
                    del self._replies[k]
            self._cond.notify_all()

    def _on_state(self, st: wire.State) -> None:
        self.stats["state_frames"] += 1
        if self._last_seq is not None and st.seq > self._last_seq + 1:
            self.stats["lost_frames"] += st.seq - self._last_seq - 1
        self._last_seq = st.seq
        self._state = st
        self._armed = st.armed
        self._q_ref = st.q_ref
        cb = self._on_sample
        if cb is None:
            return
        try:
            cb(
                AirframeSample(
                    seq=st.seq,
                    t=st.t,
                    q=st.q,
                    w=st.w,
                    n_hat=st.n_hat,
                    u=st.u,
                    q_ref=st.q_ref,
                    gains_id=st.gains_id,
                    armed=st.armed,
                    thrust=st.thrust,
                    saturated=st.saturated,
                    missed=self.missed,
                )
            )
        except Exception:  # the node's callback never raises; if it did, the line keeps being read
            self.stats["sample_errors"] += 1

    def _expect(
        self, key: tuple[int, int], timeout: float, *, error_type: int | None = None
    ) -> _Reply | None:
        """The reply filed under ``key`` within ``timeout`` s (taken), or None."""
        end = time.monotonic() + timeout
        with self._cond:
            while True:
                msg = self._replies.pop(key, None)
                if msg is not None:
                    return msg
                if error_type is not None and (wire.Msg.ERROR, error_type) in self._replies:
                    return self._replies.pop((wire.Msg.ERROR, error_type))
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def _forget(self, key: tuple[int, int]) -> None:
        with self._cond:
            self._replies.pop(key, None)

    def _check_alive(self, what: str) -> None:
        if self.line_up:
            return
        age = time.monotonic() - self._last_rx if self._last_rx else math.inf
        raise FlightControllerUnreachable(
            f"{what}: the flight controller's serial line has been silent for {age:.1f} s"
        )

    @property
    def line_up(self) -> bool:
        """Bytes arrived from the controller within ``link_timeout``."""
        return self._last_rx > 0 and time.monotonic() - self._last_rx <= self.link_timeout

    # -- requests ----------------------------------------------------------------------------------
    def request_info(self, *, timeout: float = 1.0) -> wire.Info:
        """Ask for INFO (HELLO, repeated every 0.2 s); `FlightControllerUnreachable` on silence."""
        end = time.monotonic() + timeout
        key = (wire.Msg.INFO, 0)
        self._forget(key)
        while time.monotonic() < end:
            self._write(wire.hello())
            info = self._expect(key, min(0.2, max(0.0, end - time.monotonic())))
            if isinstance(info, wire.Info):
                self._info = info
                return info
        raise FlightControllerUnreachable(f"the flight controller did not answer HELLO within {timeout:g} s")

    @property
    def info(self) -> wire.Info | None:
        """The last INFO (what the controller said about itself)."""
        return self._info

    def upload(
        self, blob: bytes, *, timeout: float | None = None, claimed: bytes | None = None
    ) -> wire.Result:
        """Send gain-set bytes and wait for the controller's RESULT (applied or rejected).

        Busy answers are waited out within ``timeout`` (default ``upload_timeout``); silence
        raises `FlightControllerUnreachable`. ``claimed``: the SHA-256 prefix announced in BEGIN
        (default: the bytes' own). Used by `apply`; tests send forged bytes and claims with it.
        """
        deadline = time.monotonic() + (self.upload_timeout if timeout is None else timeout)
        if claimed is None:
            claimed = bytes.fromhex(wire.wire_id(blob))
        total = len(blob)
        with self._upload_lock:
            self._check_alive("upload")
            token = next(self._tokens) & 0xFFFF
            key = (wire.Msg.CHUNK_ACK, token)
            acked: int | None = None  # bytes the controller has in order (None: BEGIN not acked yet)
            sent = 0  # bytes sent of this upload (go back to `acked` on a loss)
            rewound_at = -1
            while time.monotonic() < deadline:
                if acked is None:  # BEGIN (again)
                    self._write(wire.begin(token, total, claimed))
                    r = self._expect(key, self._step(deadline), error_type=wire.Msg.BEGIN)
                elif acked < total:  # keep a window of chunks in flight
                    while sent < total and sent - acked < _WINDOW:
                        self._write(wire.chunk(token, sent, blob[sent : sent + wire.CHUNK_MAX]))
                        sent = min(total, sent + wire.CHUNK_MAX)
                    r = self._expect(key, self._step(deadline), error_type=wire.Msg.CHUNK)
                else:
                    self._write(wire.commit(token))
                    r = self._expect(key, self._step(deadline, 0.3), error_type=wire.Msg.COMMIT)
                if r is None:
                    self._check_alive("upload")
                    if acked is not None:
                        sent = acked  # silence: send again from what arrived
                    continue
                if isinstance(r, wire.WireErrorReply):
                    raise gs_mod.Rejected(
                        "schema", f"the flight controller could not read the upload ({r.code})"
                    )
                if isinstance(r, wire.ChunkAck):
                    if r.next == 0xFFFF:  # it has no upload of this token (any more): begin again
                        acked, sent = None, 0
                    elif acked is None or r.next > acked:
                        acked = min(r.next, total)
                        sent = max(sent, acked)
                    elif sent > acked and rewound_at != acked:
                        rewound_at, sent = acked, acked  # no progress: a chunk was lost, go back once
                    continue
                if (
                    isinstance(r, wire.Result)
                    and r.code == "busy"
                    and time.monotonic() + r.retry_after_s < deadline
                ):
                    self.stats["busy_waits"] += 1
                    time.sleep(max(r.retry_after_s, 0.002))
                    if acked is not None and acked < total:
                        acked, sent = None, 0
                    continue
                assert isinstance(r, wire.Result), r
                self.last_result = r
                self.results.append(r)
                del self.results[:-100]
                if self.on_result is not None:
                    try:
                        self.on_result(r)
                    except Exception:
                        log.exception("on_result")
                return r
            raise FlightControllerUnreachable(
                f"the flight controller did not finish the upload within {self.upload_timeout:g} s"
            )

    @staticmethod
    def _step(deadline: float, most: float = 0.1) -> float:
        return max(0.0, min(most, deadline - time.monotonic()))

    def _command(self, msg_type: int, q: np.ndarray | None = None) -> wire.CmdAck | wire.WireErrorReply:
        name = _CMD_NAMES[msg_type]
        self._check_alive(name)
        token = next(self._tokens) & 0xFFFF
        key = (wire.Msg.CMD_ACK, token)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            if msg_type == wire.Msg.REFERENCE:
                assert q is not None, "set_reference passes the quaternion of a REFERENCE"
                self._write(wire.reference(token, q))
            else:
                self._write(wire.arm(token) if msg_type == wire.Msg.ARM else wire.disarm(token))
            ack = self._expect(key, self._step(end, 0.2), error_type=msg_type)
            if isinstance(ack, wire.CmdAck) and ack.code == "busy":
                time.sleep(0.005)
                continue
            if ack is not None:
                if isinstance(ack, wire.CmdAck):
                    self._armed = ack.armed
                    if ack.code:
                        log.warning("flight controller refused %s: %s", name, ack.code)
                # the reader files only a CMD_ACK under its key and an ERROR under (ERROR, msg_type)
                assert isinstance(ack, (wire.CmdAck, wire.WireErrorReply)), ack
                return ack
        raise FlightControllerUnreachable(f"the flight controller did not acknowledge {name} within 1 s")

    # -- the Airframe interface --------------------------------------------------------------------
    @property
    def fs(self) -> float:
        return self._fs

    @property
    def armed(self) -> bool:
        return self._armed

    @property
    def q_ref(self) -> tuple:
        return self._q_ref

    @property
    def missed(self) -> int:
        st = self._state
        return st.missed if st is not None else 0

    @property
    def model(self) -> gs_mod.VehicleModel | None:
        return self._model

    @property
    def state(self) -> wire.State | None:
        """The controller's last state frame."""
        return self._state

    @property
    def gains_id(self) -> str:
        """The id of the set the controller flies (its last state frame, else its INFO)."""
        if self._state is not None:
            return self._state.gains_id
        return self._info.gains_id if self._info is not None else ""

    def link_stats(self) -> LinkStats:
        """The line's counters (LinkStats) with the deframer's and the age of the last byte (s)."""
        d = self._deframer
        out = LinkStats(self.stats)
        out.update(
            frames=d.frames,
            crc_errors=d.crc_errors,
            cobs_errors=d.cobs_errors,
            overflows=d.overflows,
            bytes=d.bytes,
            last_rx_age_s=time.monotonic() - self._last_rx if self._last_rx else math.inf,
        )
        return out

    def start(self, on_sample: Callable[[AirframeSample], None]) -> None:
        self._on_sample = on_sample

    def stop(self) -> None:
        self._on_sample = None

    def close(self) -> None:
        """Stop the reader and close the port."""
        self._on_sample = None
        self._stop.set()
        try:
            self._ser.close()
        except Exception:
            pass
        if self._reader is not threading.current_thread():
            self._reader.join(timeout=2.0)

    def apply(self, controller: gs_mod.Controller) -> None:
        """Upload ``controller`` and return once the flight controller flies it (module doc)."""
        if controller.id and controller.id == self.gains_id:
            return  # it flies this set already (e.g. the set its firmware was built with)
        blob = wire.gain_bytes(controller)
        r = self.upload(blob)
        if not r.applied:
            fs = self._info
            raise gs_mod.Rejected(
                r.code if r.code in gs_mod.REJECT_CODES else "schema",
                wire.reject_reason(
                    r,
                    u_limit=fs.u_limit if fs else gs_mod.U_LIMIT,
                    k_limit=fs.k_limit if fs else 1000.0,
                ),
                controller.id,
            )
        sent = wire.wire_id(blob)
        if r.wire_id != sent or r.gains_id != controller.id:  # cannot happen with a working controller
            raise gs_mod.Rejected(
                "integrity",
                f"the flight controller applied {r.gains_id} ({r.wire_id}), not {controller.id} ({sent})",
            )
        log.info(
            "flight controller applied %s: it computed %s over the %d bytes it received (previous %s)",
            r.gains_id,
            r.wire_id,
            len(blob),
            r.previous_id,
        )

    def arm(self) -> None:
        self._command(wire.Msg.ARM)

    def disarm(self) -> None:
        self._command(wire.Msg.DISARM)

    def set_reference(self, q_ref: Sequence[float]) -> None:
        q = np.asarray(q_ref, dtype=float).reshape(-1)
        q = q / np.linalg.norm(q)
        ack = self._command(wire.Msg.REFERENCE, q)
        if isinstance(ack, wire.CmdAck) and not ack.code:
            self._q_ref = tuple(float(x) for x in q)
