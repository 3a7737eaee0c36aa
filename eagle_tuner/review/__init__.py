"""Flight review: recorded flights as arrays, the firmware log import, what-if and prediction checks.

Layer: above sim, core and fit; below app and cli; imports neither viser nor zenoh (docs/review.md).

- `FlightLog` (t, q, w, u, n_hat, q_ref, armed, thrust, motors, seq, flights), `FlightSpan`;
  `load_dat(path_or_bytes)`, `load_mcap(path_or_bytes)`, `load(path_or_bytes)`, `from_arrays(...)`;
  `FlightError(ValueError)` with .field, .value, .expected.
- `RECORD_DTYPE`, `RECORD_FIELDS`, `RECORD_SIZE`, `read_records`: the firmware's 208-byte records.
- `review.trim`: a flight's tracking bias and hover trim, the disturbance torque for a plant;
  `review.report.review_log`: the review (`eagle-tuner review`); `review.fitting`: fit and predictor.
"""

from .flight import (
    FLIGHT_MOTOR,
    LOOP_HZ,
    MIN_FLIGHT_S,
    RECORD_DTYPE,
    RECORD_FIELDS,
    RECORD_SIZE,
    UNIT_TOL,
    FlightError,
    FlightLog,
    FlightSpan,
    find_flights,
    from_arrays,
    load,
    load_dat,
    load_mcap,
    read_records,
)

__all__ = [
    "FlightLog",
    "FlightSpan",
    "FlightError",
    "load",
    "load_dat",
    "load_mcap",
    "from_arrays",
    "find_flights",
    "read_records",
    "RECORD_DTYPE",
    "RECORD_FIELDS",
    "RECORD_SIZE",
    "LOOP_HZ",
    "MIN_FLIGHT_S",
    "FLIGHT_MOTOR",
    "UNIT_TOL",
]
