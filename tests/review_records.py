"""Synthetic firmware log records for the review tests, packed word by word from the format table
(../shared/flights/README.md) with struct, independently of eagle_tuner.review's numpy dtype."""

from __future__ import annotations

import math
import os
import struct
from pathlib import Path

#: The shared real logs: <repo>/../shared/flights (EAGLE_SHARED_FLIGHTS overrides, e.g. in a worktree).
FLIGHTS = Path(
    os.environ.get("EAGLE_SHARED_FLIGHTS")
    or Path(__file__).resolve().parents[1].parent / "shared" / "flights"
)

# word layout of one 208-byte record: (name, struct code, words)
LAYOUT = (
    ("mode", "I", 1),
    ("frametime", "f", 1),
    ("tuning", "f", 1),
    ("size", "I", 1),
    ("q_ref", "f", 4),
    ("q", "f", 4),
    ("w", "f", 3),
    ("u", "f", 3),
    ("q_hat", "f", 4),
    ("w_hat", "f", 3),
    ("n_hat", "f", 3),
    ("motors", "f", 4),
    ("h_ref", "f", 1),
    ("h", "f", 1),
    ("u_t", "f", 1),
    ("n_hat_alt", "f", 1),
    ("h_hat", "f", 1),
    ("v_hat", "f", 1),
    ("thrust", "f", 1),
    ("yaw_offset", "f", 1),
    ("rc", "f", 4),
    ("configuration", "I", 1),
    ("counters", "I", 7),
)
FORMAT = "<" + "".join(code * n for _, code, n in LAYOUT)
assert struct.calcsize(FORMAT) == 208


def record(**values) -> bytes:
    """One record; every field defaults to a distinct value derived from its word number."""
    words = []
    w = 0
    for name, code, n in LAYOUT:
        v = values.get(name)
        if v is None:
            v = [w + i + (0 if code == "I" else 0.5) for i in range(n)]
        elif n == 1:
            v = [v]
        v = list(v)
        assert len(v) == n, name
        words += [int(x) if code == "I" else float(x) for x in v]
        w += n
    return struct.pack(FORMAT, *words)


def flight_records(n: int, *, t0: float = 10.0, dt: float = 7 / 238, armed_from: int = 0, **over) -> bytes:
    """n records of a gentle flight: unit q wobbling in roll, u on, motors at 0.5 from armed_from."""
    out = []
    for k in range(n):
        a = 0.05 * math.sin(0.7 * k * dt)
        on = k >= armed_from
        fields = dict(
            frametime=t0 + k * dt,
            q=(math.cos(a / 2), math.sin(a / 2), 0.0, 0.0),
            q_ref=(1.0, 0.0, 0.0, 0.0),
            w=(0.035 * math.cos(0.7 * k * dt), 0.0, 0.0),
            u=(0.01 * math.sin(k), 0.002, -0.001) if on else (0.0, 0.0, 0.0),
            motors=(0.5, 0.52, 0.48, 0.5) if on else (0.0, 0.0, 0.0, 0.0),
            n_hat=(0.1, 0.2, 0.3),
            thrust=0.6 if on else 0.0,
        )
        fields.update({k2: v(k) if callable(v) else v for k2, v in over.items()})
        out.append(record(**fields))
    return b"".join(out)
