"""A serial cable that a test can damage: two pseudo-terminals and a relay between them.

`FaultLine(path)` opens the flight controller's pty ``path`` and offers a new one (`.path`) for
the companion; bytes are copied both ways by one thread, which can flip bits, insert garbage,
or cut the line (at once or after so many bytes towards the controller). Used as
``HilVehicle(line=FaultLine)``; closed with `close()` (the test's ``finally``).
"""

from __future__ import annotations

import os
import random
import select
import threading
import tty

__all__ = ["FaultLine"]


class FaultLine:
    def __init__(self, fc_path: str, *, seed: int = 0):
        self._fc = os.open(fc_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self.rng = random.Random(seed)
        self.flip_p = 0.0  #: probability per byte of one flipped bit (both ways)
        self.garbage_p = 0.0  #: probability per read of a burst of random bytes inserted (both ways)
        self.cut = False  #: nothing passes either way
        self.cut_after_up: int | None = None  #: cut once this many more bytes went towards the controller
        self.up = self.down = 0  #: bytes carried towards the controller / the companion
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fault-line", daemon=True)
        self._thread.start()

    def __call__(self, path: str) -> str:  # HilVehicle(line=...) hands the controller's pty
        return self.path

    def inject(self, data: bytes, *, towards_fc: bool) -> None:
        """Put ``data`` on the line as if the cable picked it up (no framing, any bytes)."""
        self._send(self._fc if towards_fc else self._master, data)

    def heal(self) -> None:
        self.flip_p = self.garbage_p = 0.0
        self.cut_after_up = None
        self.cut = False

    def _damage(self, data: bytes) -> bytes:
        if self.flip_p > 0:
            b = bytearray(data)
            for i in range(len(b)):
                if self.rng.random() < self.flip_p:
                    b[i] ^= 1 << self.rng.randrange(8)
            data = bytes(b)
        if self.garbage_p > 0 and self.rng.random() < self.garbage_p:
            junk = bytes(self.rng.randrange(256) for _ in range(self.rng.randrange(1, 300)))
            at = self.rng.randrange(len(data) + 1)
            data = data[:at] + junk + data[at:]
        return data

    def _run(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self._fc, self._master], [], [], 0.05)
            for fd in r:
                try:
                    data = os.read(fd, 4096)
                except (BlockingIOError, OSError):
                    continue
                if not data:
                    continue
                towards_fc = fd == self._master
                if towards_fc and self.cut_after_up is not None:
                    if len(data) >= self.cut_after_up:
                        data, self.cut_after_up, self.cut = data[: self.cut_after_up], None, True
                        self._send(self._fc, data)
                        self.up += len(data)
                        continue
                    self.cut_after_up -= len(data)
                if self.cut:
                    continue
                data = self._damage(data)
                self._send(self._fc if towards_fc else self._master, data)
                if towards_fc:
                    self.up += len(data)
                else:
                    self.down += len(data)

    @staticmethod
    def _send(fd: int, data: bytes) -> None:
        try:
            os.write(fd, data)
        except (BlockingIOError, OSError):
            pass  # a full line drops what does not fit, as a UART overrun does

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for fd in (self._fc, self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
