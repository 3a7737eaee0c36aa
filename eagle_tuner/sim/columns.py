"""The numbers every simulator kernel compiles in, stated once and importable without numba.

- METRIC_FIELDS: the columns of a metric array (per axis), in order; the M_* constants are their
  indices. sim/kernel.py (numba) and sim/c/eagle_sim.c (C, as -D flags of sim/native.py) write
  them by these indices; sim.metrics, sim/batch.py and auto-tune read them by the same names.
- TINY: the magnitude below which a state or estimate entry is flushed to zero (sim/kernel.py's
  module doc, step 8).

numba caches machine code keyed on sim/kernel.py's own source, with these values compiled in: a
change here must change that file too (it checks at import that the two agree), or a cached kernel
would keep the old values.
"""

from __future__ import annotations

__all__ = [
    "METRIC_FIELDS",
    "N_METRICS",
    "M_RISE",
    "M_OVERSHOOT",
    "M_SETTLING",
    "M_SSE",
    "M_PEAK_ERR",
    "M_PEAK_U",
    "M_SATURATED",
    "TINY",
]

METRIC_FIELDS = ("rise_s", "overshoot_pct", "settling_s", "sse_deg", "peak_err_deg", "peak_u", "saturated")
N_METRICS = len(METRIC_FIELDS)
M_RISE = METRIC_FIELDS.index("rise_s")
M_OVERSHOOT = METRIC_FIELDS.index("overshoot_pct")
M_SETTLING = METRIC_FIELDS.index("settling_s")
M_SSE = METRIC_FIELDS.index("sse_deg")
M_PEAK_ERR = METRIC_FIELDS.index("peak_err_deg")
M_PEAK_U = METRIC_FIELDS.index("peak_u")
M_SATURATED = METRIC_FIELDS.index("saturated")
TINY = 1e-100  # sim/kernel.py's module doc, step 8
