"""Sliding-window regression of f = M x'' + D x' + K x + H, eq. (7).

Why the regressors are filtered: the RFOB force is the object force passed
through Q(s) = g/(s+g) (hil.control.observers). Regressing it on raw x, x', x''
would fit a lagged force with unlagged motion and bias K and D at the 50-100 Hz
excitation. So the force goes through one more Q(s) and the position through
Q(s)^2, whose derivatives come exactly from the cascade's states::

    y1 = Q x,  y2 = Q y1  ->  x_f = y2,  x'_f = g (y1 - y2),  x''_f = g^2 (x - 2 y1 + y2)

Both sides then carry the same Q(s)^2 and the linear model holds between them.

Work per sample is O(1): the 4x4 normal equations are kept as running sums over
a ring buffer of the last N = window_s * rate samples (added/removed one at a
time, recomputed exactly once every N samples to stop round-off drift). The solve
is Jacobi-scaled, then Cholesky; a pivot below ``min_relative_pivot`` (the window
is not persistently exciting) or a non-finite result keeps the last good estimate
and says so in ``status``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hil.estimation.contact import CONTACT_FIELDS, METHOD_CONTACT, contact_step, init_contact
from hil.estimation.window import (
    N_PARAMS,
    STATUS_ILL_CONDITIONED,
    STATUS_NONFINITE_INPUT,
    STATUS_NONFINITE_RESULT,
    STATUS_OK,
    STATUS_WARMING_UP,
    cascade_step,
    solve_scaled_cholesky,
    window_add,
)

STATUS_TEXT = {
    STATUS_WARMING_UP: "warming up: window not full yet",
    STATUS_OK: "ok",
    STATUS_ILL_CONDITIONED: "window not persistently exciting (ill-conditioned); kept last estimate",
    STATUS_NONFINITE_INPUT: "non-finite position or force sample ignored; kept last estimate",
    STATUS_NONFINITE_RESULT: "solve gave a non-finite result; kept last estimate",
}

ESTIMATOR_DTYPE = np.dtype(
    [
        ("g", "f8"),  # filter cutoff (rad/s): the RFOB's
        ("a", "f8"),  # exp(-g T)
        ("y1", "f8"),
        ("y2", "f8"),
        ("ff", "f8"),
        ("n_window", "i8"),
        ("count", "i8"),  # samples taken (saturates at n_window)
        ("idx", "i8"),  # ring write position
        ("since_refresh", "i8"),
        ("min_pivot", "f8"),
        ("m", "f8"),
        ("d", "f8"),
        ("k", "f8"),
        ("h", "f8"),
        ("have_estimate", "i8"),
        ("status", "i8"),
        ("n_rejected", "i8"),
        ("restarted", "i8"),  # 1 in the tick the contact method restarted its window
    ]
    + CONTACT_FIELDS
)


class EstimatorBuffers:
    """The record plus its ring buffer and running sums (all preallocated)."""

    def __init__(self, cutoff_rad_s: float, window_s: float, period_s: float, min_relative_pivot: float,
                 method: str = "paper", **contact):
        """``method``: "paper" (the fixed window) or "contact" (hil.estimation.contact, whose
        settings ``contact`` gives: see :func:`hil.estimation.contact.init_contact`)."""
        n = int(round(window_s / period_s))
        if n < 8:
            raise ValueError(f"estimator window {window_s} s holds only {n} samples at this rate")
        self.rec = np.zeros(1, ESTIMATOR_DTYPE)
        r = self.rec[0]
        r["g"] = cutoff_rad_s
        r["a"] = math.exp(-cutoff_rad_s * period_s)
        r["n_window"] = n
        r["min_pivot"] = min_relative_pivot
        if method == "contact":
            init_contact(r, method, period_s, **contact)
        elif method != "paper" or contact:
            raise ValueError(f"estimator method {method!r} with settings {sorted(contact)}")
        self.ring = np.zeros((n, N_PARAMS + 1))  # phi (4) and force
        self.normal = np.zeros((N_PARAMS, N_PARAMS))
        self.rhs = np.zeros(N_PARAMS)
        # scaled factor | rhs, a row for theta; rows 5-9: the contact method's scratch system
        self.work = np.zeros((2 * N_PARAMS + 2, N_PARAMS + 1))


@njit(cache=True)
def estimator_step(e, ring, normal, rhs, work, position_rad, force_nm, rfob_coulomb_nm, rfob_tau_nm=0.0):
    """Take one sample of (position, RFOB force, and the Coulomb friction the RFOB subtracted
    in it: the contact method re-evaluates that term; the torque the RFOB was given: the
    contact method can align the force with the actuation delay); update the estimate.
    Returns status."""
    r = e[0]
    if not (math.isfinite(position_rad) and math.isfinite(force_nm)):
        r.n_rejected += 1
        r.status = STATUS_NONFINITE_INPUT
        return r.status
    a = r.a
    r.y1, r.y2, p0, p1, p2 = cascade_step(a, r.g, position_rad, r.y1, r.y2)  # x''_f, x'_f, x_f
    f_in = force_nm
    if r.method == METHOD_CONTACT and r.act_delay == 1:
        # the RFOB took the last torque as acting over the last period; with one period of
        # actuation delay the one before it did: its output is off by Q (tau_prev - tau_prev2)
        r.dq = a * r.dq + (1.0 - a) * (rfob_tau_nm - r.tau_last)
        r.tau_last = rfob_tau_nm
        f_in = force_nm - r.dq
    r.ff = a * r.ff + (1.0 - a) * f_in
    y = r.ff
    if r.method == METHOD_CONTACT:
        return contact_step(r, ring, normal, rhs, work, p0, p1, p2, y, force_nm, position_rad, rfob_coulomb_nm)
    window_add(r, ring, normal, rhs, p0, p1, p2, y)
    if r.count < r.n_window:
        r.status = STATUS_WARMING_UP
        return r.status
    _solve_into_record(r, normal, rhs, work)
    return r.status


@njit(cache=True)
def _solve_into_record(r, normal, rhs, work):
    out = work[N_PARAMS]  # spare row of the preallocated work array: no allocation per tick
    if not solve_scaled_cholesky(normal, rhs, work, r.min_pivot, out):
        r.status = STATUS_ILL_CONDITIONED
        return False
    for i in range(N_PARAMS):
        if not math.isfinite(out[i]):
            r.status = STATUS_NONFINITE_RESULT
            return False
    r.m = out[0]
    r.d = out[1]
    r.k = out[2]
    r.h = out[3]
    r.have_estimate = 1
    r.status = STATUS_OK
    return True


class ImpedanceEstimator:
    """Python handle: ``step(position_rad, rfob_force_nm)`` then read ``m, d, k, h, status``."""

    def __init__(self, cutoff_rad_s: float, window_s: float, period_s: float, min_relative_pivot: float = 1e-9,
                 method: str = "paper", **contact):
        self.buf = EstimatorBuffers(cutoff_rad_s, window_s, period_s, min_relative_pivot, method, **contact)

    def step(self, position_rad: float, force_nm: float, rfob_coulomb_nm: float = 0.0,
             rfob_tau_nm: float = 0.0) -> int:
        b = self.buf
        return estimator_step(b.rec, b.ring, b.normal, b.rhs, b.work, position_rad, force_nm, rfob_coulomb_nm,
                              rfob_tau_nm)

    @property
    def estimate(self) -> tuple[float, float, float, float]:
        r = self.buf.rec[0]
        return float(r["m"]), float(r["d"]), float(r["k"]), float(r["h"])

    @property
    def status(self) -> int:
        return int(self.buf.rec[0]["status"])

    @property
    def status_text(self) -> str:
        return STATUS_TEXT[self.status]
