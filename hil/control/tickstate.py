"""The controller's records as one compiled object, so that a tick from Python unboxes one argument.

Calling a compiled function from Python costs about 170 ns per record-array argument
(numba types each record dtype in Python at every call; 60 ns for a plain float array):
the nineteen records of :func:`hil.control.method.controller_tick` cost about 3 us a
tick before any work is done. A :class:`TickState` holds references to the same
numpy records (no copy: the Python side keeps reading and writing them) and is
unboxed in one step. The compiled loops of the harness pass the records directly.
"""

from __future__ import annotations

from numba import njit
from numba.core import types
from numba.experimental import structref

TICK_FIELDS = (
    "c", "table", "vel", "acc", "err", "fb_x", "fb_f", "dob", "rfob", "exc", "exc_ring", "omega",
    "est", "est_ring", "est_normal", "est_rhs", "est_work", "al", "out",
)


@structref.register
class TickStateType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(t)) for name, t in fields)


class TickState(structref.StructRefProxy):
    """References to a controller's records, in the order of ``TICK_FIELDS``."""


structref.define_proxy(TickState, TickStateType, list(TICK_FIELDS))


@njit(cache=True)
def make_tick_state(c, table, vel, acc, err, fb_x, fb_f, dob, rfob, exc, exc_ring, omega,
                    est, est_ring, est_normal, est_rhs, est_work, al, out):
    return TickState(c, table, vel, acc, err, fb_x, fb_f, dob, rfob, exc, exc_ring, omega,
                     est, est_ring, est_normal, est_rhs, est_work, al, out)
