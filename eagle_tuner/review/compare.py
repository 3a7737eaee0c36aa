"""Several flights side by side: one time base, one table (`eagle-tuner review A B ... --overlay`).

What PlotJuggler declines and Blackbox Explorer does by hand: two or more flights, of one log or of
several, shifted onto one time axis, each with its gains and its metrics in one table.

- `Entry(label, flight)`: one flight (a FlightLog of one flight: `log.flight(i)`) and its name
  (``eagle1.dat#0``); `parse_spec("eagle1.dat#0,2")` reads the CLI's FILE[#N[,N...]].
- Alignment (`align_time(flight, how)`, s on the flight's own clock, which becomes t = 0):
  ``arm`` (the flight's first armed sample), ``takeoff`` (the first airborne sample: review.flight's
  air_start, after the throttle ramp on the ground), or an event of the pilot's reference,
  ``<axis><sign><deg>`` (``roll>5``, ``pitch<-3``, ``yaw>10``): the first airborne record where
  the reference angle of that axis, measured from its value at takeoff, passes the threshold.
  A flight without the event is refused with the reason (FlightError), not silently shifted.
- `overlay(entries, how, dt)`: every flight's attitude, reference and tracking error per axis
  (deg, frame changes undone), linearly interpolated onto one grid of `dt` s from the alignment,
  NaN where a flight has no samples (a shorter flight ends early; nothing is stretched).
- `table(entries, params)`: per flight its gains (the distinct gains ids it flew, in order; a
  firmware log's configuration word decoded where the firmware wrote a float there), duration,
  airborne part, the tracking bias and the RMS of the rest per axis, the RMS error, and the hover
  trim as n_hat in % of the hover speed (review.trim).
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..core import quaternion as quat
from ..core.params import Parameters
from .flight import FlightError, FlightLog, without_frame_jumps
from .trim import airborne, bias, trim
from .whatif import AXES, tracking_error_deg

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "Entry",
    "Overlay",
    "align_time",
    "overlay",
    "table",
    "parse_spec",
    "parse_align",
    "gains_of",
    "ALIGNS",
    "format_table",
    "figure",
    "MAX_FLIGHTS",
]

ALIGNS = ("arm", "takeoff")  #: the named alignments; an event is "<axis><sign><deg>" (module doc)
_EVENT = re.compile(r"^(roll|pitch|yaw)\s*([<>])\s*([-+]?\d+(?:\.\d+)?)$")
MAX_FLIGHTS = 8  #: flights in one comparison (colours a chart can tell apart)


@dataclass(frozen=True, eq=False)
class Entry:
    """One flight of a comparison: its label (e.g. "eagle1.dat#0") and its samples."""

    label: str
    flight: FlightLog


@dataclass(frozen=True, eq=False)
class Overlay:
    """The flights on one time base: `t` (M,) s from each flight's alignment; per flight
    (`labels`), `angle`, `ref`, `err` (F, M, 3) deg (roll, pitch, yaw; NaN outside the flight);
    `t0` (F,) the alignment on each flight's own clock, s; `align` how."""

    t: np.ndarray
    labels: tuple[str, ...]
    angle: np.ndarray
    ref: np.ndarray
    err: np.ndarray
    t0: np.ndarray
    align: str


def parse_align(how: str) -> tuple[str, int, float] | str:
    """ "arm" / "takeoff", or (axis, +1 for ">" / -1 for "<", deg) of an event; FlightError else."""
    h = str(how).strip().lower()
    if h in ALIGNS:
        return h
    m = _EVENT.match(h)
    if m is None:
        raise FlightError(
            "align",
            how,
            "arm, takeoff, or an event of the reference such as roll>5, pitch<-3 (deg from takeoff)",
        )
    return m.group(1), 1 if m.group(2) == ">" else -1, float(m.group(3))


def _angles(q: np.ndarray) -> np.ndarray:
    a = np.degrees(quat.to_rpy(np.asarray(q, dtype=float)))
    a[:, 2] = np.degrees(np.unwrap(np.radians(a[:, 2])))
    return a


def align_time(flight: FlightLog, how: str) -> float:
    """The alignment time (s, on the flight's clock) of the module doc; FlightError if the flight
    has no such event."""
    kind = parse_align(how)
    if len(flight) == 0:
        raise FlightError("flight", "0 samples", "a flight with samples")
    if kind == "arm":
        armed = np.flatnonzero(flight.armed)
        return float(flight.t[armed[0] if armed.size else 0])
    a, b = airborne(flight)
    if kind == "takeoff":
        return float(flight.t[a])
    assert not isinstance(kind, str)  # "arm" and "takeoff" returned above
    axis, sign, deg = kind
    fl, _ = without_frame_jumps(flight)
    r = _angles(fl.q_ref[a:b])[:, AXES.index(axis)]
    moved = (r - r[0]) > deg if sign > 0 else (r - r[0]) < deg
    k = np.flatnonzero(moved)
    if k.size == 0:
        span = float(np.max(r - r[0]) if sign > 0 else np.min(r - r[0])) if r.size else 0.0
        raise FlightError(
            "align",
            how,
            f"an event this flight has: its {axis} reference went only to {span:+.1f} deg from takeoff "
            f"({float(flight.t[a]):.1f}-{float(flight.t[b - 1]):.1f} s airborne)",
        )
    return float(fl.t[a + int(k[0])])


def overlay(entries: list[Entry], how: str = "arm", dt: float = 0.02) -> Overlay:
    """The flights on one time base (module doc).

    Parameters
    ----------
    entries : list of Entry
        Two or more flights (at most MAX_FLIGHTS).
    how : str
        The alignment: "arm", "takeoff" or an event such as "roll>5".
    dt : float
        The common grid's spacing, s.

    Returns
    -------
    Overlay
        Angles, references and errors per flight on one grid.

    Raises
    ------
    FlightError
        For fewer than one or more than MAX_FLIGHTS flights, or a flight without the event.
    """
    if not 1 <= len(entries) <= MAX_FLIGHTS:
        raise FlightError("flights", len(entries), f"1 to {MAX_FLIGHTS} flights to compare")
    if not (math.isfinite(dt) and dt > 0):
        raise FlightError("dt", dt, "a grid spacing in s > 0")
    t0 = np.empty(len(entries))
    for i, e in enumerate(entries):
        try:
            t0[i] = align_time(e.flight, how)
        except FlightError as why:  # say which flight lacks the event
            raise FlightError(f"align ({e.label})", why.value, why.expected) from None
    fixed = [without_frame_jumps(e.flight)[0] for e in entries]
    lo = min(float(f.t[0]) - a for f, a in zip(fixed, t0))
    hi = max(float(f.t[-1]) - a for f, a in zip(fixed, t0))
    n = int(math.floor((hi - lo) / dt)) + 1
    if n > 2_000_000:
        raise FlightError("dt", dt, f"a grid of at most 2e6 points over {hi - lo:.0f} s")
    t = lo + dt * np.arange(n)
    F = len(entries)
    angle, ref, err = (np.full((F, n, 3), np.nan) for _ in range(3))
    for i, (fl, a) in enumerate(zip(fixed, t0)):
        ft = fl.t - a
        inside = (t >= ft[0]) & (t <= ft[-1])
        cols = (_angles(fl.q), _angles(fl.q_ref), tracking_error_deg(fl.q_ref, fl.q))
        for out, v in zip((angle, ref, err), cols):
            for j in range(3):
                out[i, inside, j] = np.interp(t[inside], ft, v[:, j])
    return Overlay(t, tuple(e.label for e in entries), angle, ref, err, t0, str(how))


def _config_word(gid: str) -> str:
    """ "firmware-1065353216" -> "firmware-1065353216 (the word is float 1.0)" where it is one."""
    m = re.fullmatch(r"firmware-(\d+)", gid)
    if m is None:
        return gid
    w = int(m.group(1))
    if w < 2**32:
        f = struct.unpack("<f", struct.pack("<I", w))[0]
        if w > 1000 and math.isfinite(f) and f == round(f) and abs(f) < 100:
            return f"{gid} (the word is float {f:g}: configuration {int(f)})"
    return gid


def gains_of(flight: FlightLog) -> str:
    """The distinct gains ids a flight flew, in order, joined by " -> " ("-" if unknown)."""
    if flight.gains_id is None or len(flight.gains_id) == 0:
        return "-"
    g = np.asarray(flight.gains_id)
    change = np.concatenate([[True], g[1:] != g[:-1]])
    seen: list[str] = []
    for x in g[change]:
        if not seen or seen[-1] != x:
            seen.append(str(x))
    return " -> ".join(_config_word(x) for x in seen)


def table(entries: list[Entry], params: Parameters, how: str = "arm") -> list[dict]:
    """One JSON-ready row per flight (module doc): label, gains, aligned_at_s, duration_s,
    airborne (start_s, end_s), bias_deg / ci95 / rms_rest_deg / rms_deg per axis, trim
    (n_hat in % of the hover speed per axis, or the reason there is none)."""
    rows = []
    for e in entries:
        fl = e.flight
        a, b = airborne(fl)
        bi = bias(fl)
        tr = trim(fl, params)
        rows.append(
            {
                "label": e.label,
                "source": fl.source,
                "vehicle": fl.vehicle,
                "gains": gains_of(fl),
                "aligned_at_s": align_time(fl, how),
                "start_s": float(fl.t[0]),
                "duration_s": float(fl.t[-1] - fl.t[0]),
                "airborne_s": [float(fl.t[a]), float(fl.t[b - 1])],
                "bias_deg": dict(zip(AXES, (float(x) for x in bi.mean))),
                "bias_ci95_deg": {ax: [float(lo), float(hi)] for ax, lo, hi in zip(AXES, bi.lo, bi.hi)},
                "rms_rest_deg": dict(zip(AXES, (float(x) for x in bi.rms_rest))),
                "rms_deg": dict(zip(AXES, (float(x) for x in bi.rms))),
                "trim_pct_of_hover": None if tr.refused else [float(x) for x in tr.n_hat_pct],
                "trim_refused": tr.refused,
            }
        )
    return rows


def parse_spec(spec: str) -> tuple[str, list[int] | None]:
    """ "FILE" or "FILE#N" or "FILE#N,M": the path and the flight numbers (None: every flight)."""
    path, sep, nums = str(spec).rpartition("#")
    if not sep:
        return spec, None
    try:
        idx = [int(x) for x in nums.split(",") if x.strip() != ""]
    except ValueError:
        raise FlightError(
            "flight", spec, "FILE#N or FILE#N,M with flight numbers (0-based, as listed)"
        ) from None
    if not idx or any(i < 0 for i in idx):
        raise FlightError("flight", spec, "FILE#N or FILE#N,M with flight numbers >= 0")
    return path, idx


def format_table(rows: list[dict], how: str, steps: dict[str, dict] | None = None) -> list[str]:
    """The comparison table's text lines (eagle-tuner review --overlay); `steps`: label -> the
    step response's per-axis dict (review.step AxisStep.as_dict) to add its rise times."""
    lines = [f"{len(rows)} flights side by side, aligned at {how} (t = 0):"]
    for r in rows:
        lines.append(
            f"  {r['label']}: {r['vehicle']}, gains {r['gains']}; t = 0 at {r['aligned_at_s']:.2f} s of its clock, "
            f"{r['duration_s']:.1f} s, airborne {r['airborne_s'][0]:.1f}-{r['airborne_s'][1]:.1f} s"
        )
    w = max(12, *(len(r["label"]) for r in rows))
    lines.append(
        f"  {'flight':{w}} {'bias roll/pitch/yaw (deg)':>27} {'RMS of the rest (deg)':>23} {'RMS error (deg)':>19}"
        f" {'trim n_hat % hover x/y/z':>26}" + (f" {'step rise roll/pitch (s)':>26}" if steps else "")
    )
    for r in rows:
        b, rest, rms = r["bias_deg"], r["rms_rest_deg"], r["rms_deg"]
        trim_txt = (
            "-" if r["trim_pct_of_hover"] is None else " / ".join(f"{x:+.1f}" for x in r["trim_pct_of_hover"])
        )
        row = (
            f"  {r['label']:{w}} {' / '.join(f'{b[a]:+.2f}' for a in AXES):>27}"
            f" {' / '.join(f'{rest[a]:.2f}' for a in AXES):>23} {' / '.join(f'{rms[a]:.2f}' for a in AXES):>19}"
            f" {trim_txt:>26}"
        )
        if steps:
            st = steps.get(r["label"]) or {}
            parts = []
            for a in ("roll", "pitch"):
                s = st.get(a)
                rise = None if s is None or s["refused"] else s["metrics"].get("rise_s")
                parts.append("-" if rise is None else f"{rise:.2f}")
            row += f" {' / '.join(parts):>26}"
        lines.append(row)
    return lines


def figure(ov: Overlay, *, dpi: int = 100) -> Figure:
    """Matplotlib Figure (Agg-safe): per axis the flights' attitudes (solid) and references (dotted)
    on the common time base, and their tracking errors."""
    # lazy: matplotlib.figure costs ~280 ms (-X importtime, 2026-12-15); only a plot draws it
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 8), dpi=dpi)
    axs = fig.subplots(4, 1, sharex=True)
    for j, name in enumerate(AXES):
        for i, label in enumerate(ov.labels):
            c = f"C{i % 10}"
            axs[j].plot(ov.t, ov.angle[i, :, j], color=c, linewidth=1.0, label=label)
            axs[j].plot(ov.t, ov.ref[i, :, j], color=c, linewidth=0.8, linestyle=":")
        axs[j].set_ylabel(f"{name} (deg)")
        axs[j].grid(alpha=0.3)
    for i, label in enumerate(ov.labels):
        e = np.sqrt(np.nansum(ov.err[i] ** 2, axis=1))
        e[np.all(np.isnan(ov.err[i]), axis=1)] = np.nan
        axs[3].plot(ov.t, e, color=f"C{i % 10}", linewidth=0.8, label=label)
    axs[3].set_ylabel("|tracking error| (deg)")
    axs[3].set_xlabel(f"s from {ov.align}")
    axs[3].grid(alpha=0.3)
    axs[0].legend(fontsize=7, loc="upper right")
    axs[0].set_title("solid: attitude, dotted: reference")
    fig.tight_layout()
    return fig
