"""The per-tick record the runtime hands to the recorder, and fast ways to fill it.

A record is the controller's output record (``OUT_DTYPE``, all float64) followed by the
runtime's own channels. Filling a numpy structured record field by field costs ~0.3 us
a field, so the record is laid out as one float64 block and one int64 block and written
through two plain 2-D views: one row copy for the controller's 20 values, a few element
stores for the rest.
"""

from __future__ import annotations

import numpy as np

from hil.control.method import OUT_DTYPE, OUT_UNITS
from hil.recording.units import infer_units

# float64 channels after the controller's own
FLOAT_FIELDS = ("lateness_us", "tau_sent_nm", "tau_meas_nm")
# int64 channels
INT_FIELDS = ("tick", "seq", "encoder_count", "status", "fresh", "stop_code")

N_OUT = len(OUT_DTYPE.names)
N_FLOAT = N_OUT + len(FLOAT_FIELDS)
N_INT = len(INT_FIELDS)

# indices into the float and int blocks
F_LATENESS, F_TAU_SENT, F_TAU_MEAS = range(N_OUT, N_FLOAT)
I_TICK, I_SEQ, I_COUNT, I_STATUS, I_FRESH, I_STOP = range(N_INT)

if any(OUT_DTYPE.fields[n][0] != np.dtype("f8") for n in OUT_DTYPE.names) or (
        OUT_DTYPE.itemsize != 8 * N_OUT):
    raise ImportError("hil.runtime.records assumes OUT_DTYPE is packed float64 fields")

RECORD_DTYPE = np.dtype(
    OUT_DTYPE.descr
    + [(n, "<f8") for n in FLOAT_FIELDS]
    + [(n, "<i8") for n in INT_FIELDS]
)

_UNIT_OVERRIDES = {"fresh": "bool", "stop_code": "code"}


def record_units() -> dict[str, str]:
    """Unit of every channel of :data:`RECORD_DTYPE` (for the MCAP writer)."""
    units = infer_units(RECORD_DTYPE, _UNIT_OVERRIDES)
    units.update(OUT_UNITS)
    return units


def block_views(records: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(float64 view (n, N_FLOAT), int64 view (n, N_INT)) of a RECORD_DTYPE array."""
    if records.dtype != RECORD_DTYPE:
        raise TypeError(f"expected RECORD_DTYPE records, got {records.dtype}")
    raw = records.view(np.uint8).reshape(len(records), RECORD_DTYPE.itemsize)
    f = raw[:, : 8 * N_FLOAT].view(np.float64)
    i = raw[:, 8 * N_FLOAT:].view(np.int64)
    return f, i
