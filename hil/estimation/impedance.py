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

from hil.estimation.contact import (
    CONTACT_FIELDS,
    METHOD_CONTACT,
    band_update,
    detect_contact,
    discount_band,
    init_contact,
)

N_PARAMS = 4  # M, D, K, H

STATUS_WARMING_UP = 0
STATUS_OK = 1
STATUS_ILL_CONDITIONED = 2
STATUS_NONFINITE_INPUT = 3
STATUS_NONFINITE_RESULT = 4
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
        self.work = np.zeros((N_PARAMS + 1, N_PARAMS + 1))  # scaled factor | rhs, plus a row for theta


@njit(cache=True)
def _refresh_sums(ring, count, normal, rhs):
    normal[:, :] = 0.0
    rhs[:] = 0.0
    for s in range(count):
        for i in range(N_PARAMS):
            pi = ring[s, i]
            rhs[i] += pi * ring[s, N_PARAMS]
            for j in range(N_PARAMS):
                normal[i, j] += pi * ring[s, j]


@njit(cache=True)
def _solve_scaled_cholesky(normal, rhs, work, min_pivot, out):
    """Solve normal @ theta = rhs with Jacobi scaling; returns False if ill-conditioned."""
    n = N_PARAMS
    # scale: A_s = S A S, S = diag(1/sqrt(A_ii))
    for i in range(n):
        if not (normal[i, i] > 0.0):
            return False
    for i in range(n):
        si = 1.0 / math.sqrt(normal[i, i])
        work[i, n] = rhs[i] * si
        for j in range(n):
            work[i, j] = normal[i, j] * si / math.sqrt(normal[j, j])
    # in-place Cholesky of the scaled matrix (lower triangle)
    for j in range(n):
        s = work[j, j]
        for k in range(j):
            s -= work[j, k] * work[j, k]
        if s < min_pivot:
            return False
        ljj = math.sqrt(s)
        work[j, j] = ljj
        for i in range(j + 1, n):
            t = work[i, j]
            for k in range(j):
                t -= work[i, k] * work[j, k]
            work[i, j] = t / ljj
    # forward then back substitution on the rhs column
    for i in range(n):
        t = work[i, n]
        for k in range(i):
            t -= work[i, k] * work[k, n]
        work[i, n] = t / work[i, i]
    for i in range(n - 1, -1, -1):
        t = work[i, n]
        for k in range(i + 1, n):
            t -= work[k, i] * out[k]
        out[i] = t / work[i, i]
    for i in range(n):
        out[i] /= math.sqrt(normal[i, i])
    return True


@njit(cache=True)
def estimator_step(e, ring, normal, rhs, work, position_rad, force_nm):
    """Take one sample of (position, RFOB force); update the estimate. Returns status."""
    r = e[0]
    if not (math.isfinite(position_rad) and math.isfinite(force_nm)):
        r.n_rejected += 1
        r.status = STATUS_NONFINITE_INPUT
        return r.status
    a = r.a
    g = r.g
    r.y1 = a * r.y1 + (1.0 - a) * position_rad
    r.y2 = a * r.y2 + (1.0 - a) * r.y1
    r.ff = a * r.ff + (1.0 - a) * force_nm
    p0 = g * g * (position_rad - 2.0 * r.y1 + r.y2)  # x''_f
    p1 = g * (r.y1 - r.y2)  # x'_f
    p2 = r.y2  # x_f
    y = r.ff
    if r.method == METHOD_CONTACT:
        return _contact_step(r, ring, normal, rhs, work, p0, p1, p2, y, force_nm)
    _window_add(r, ring, normal, rhs, p0, p1, p2, y)
    if r.count < r.n_window:
        r.status = STATUS_WARMING_UP
        return r.status
    _solve_into_record(r, normal, rhs, work)
    return r.status


@njit(cache=True)
def _contact_step(r, ring, normal, rhs, work, p0, p1, p2, y, force_nm):
    """The ``contact`` method (hil.estimation.contact): restart the window at contact and
    release edges, take M and D from the excitation band, solve from ``min_samples`` on."""
    r.restarted = 0
    if detect_contact(r, force_nm):
        r.count = 0
        r.idx = 0
        r.since_refresh = 0
        normal[:, :] = 0.0
        rhs[:] = 0.0
        r.restarts += 1
        r.restarted = 1
        if r.in_contact == 1:
            discount_band(r)
    if r.separate_md == 1:
        band_update(r, p0, p1, p2, y)
    _window_add(r, ring, normal, rhs, p0, p1, p2, y)
    if r.count < r.min_samples:
        r.status = STATUS_WARMING_UP
        return r.status
    # a window of a few ms cannot separate D x' from K x + H (x' is nearly constant): K and H
    # only, with M and D from the excitation band where it has them, else none
    if r.separate_md == 1 and r.in_contact == 1 and r.md_ok == 1:
        _solve_kh_into_record(r, normal, rhs, r.md_m, r.md_d)
    else:
        _solve_kh_into_record(r, normal, rhs, 0.0, 0.0)
    return r.status


@njit(cache=True)
def _solve_kh_into_record(r, normal, rhs, m, d):
    """K and H from the window's normal equations with M and D given (partitioned solve)."""
    c2 = rhs[2] - normal[2, 0] * m - normal[2, 1] * d
    c3 = rhs[3] - normal[3, 0] * m - normal[3, 1] * d
    n22 = normal[2, 2]
    n33 = normal[3, 3]
    if not (n22 > 0.0 and n33 > 0.0):
        r.status = STATUS_ILL_CONDITIONED
        return False
    s2 = 1.0 / math.sqrt(n22)
    s3 = 1.0 / math.sqrt(n33)
    a = normal[2, 3] * s2 * s3
    det = 1.0 - a * a
    if det < r.min_pivot:
        r.status = STATUS_ILL_CONDITIONED
        return False
    b2 = c2 * s2
    b3 = c3 * s3
    k = s2 * (b2 - a * b3) / det
    h = s3 * (b3 - a * b2) / det
    if not (math.isfinite(k) and math.isfinite(h)):
        r.status = STATUS_NONFINITE_RESULT
        return False
    r.m = m
    r.d = d
    r.k = k
    r.h = h
    r.have_estimate = 1
    r.status = STATUS_OK
    return True


@njit(cache=True)
def _window_add(r, ring, normal, rhs, p0, p1, p2, y):
    """Add one filtered sample to the sliding window's running sums (dropping the oldest)."""
    p3 = 1.0
    n = r.n_window
    idx = r.idx
    if r.count >= n:  # remove the sample leaving the window
        q0 = ring[idx, 0]
        q1 = ring[idx, 1]
        q2 = ring[idx, 2]
        q3 = ring[idx, 3]
        qy = ring[idx, 4]
        normal[0, 0] -= q0 * q0
        normal[0, 1] -= q0 * q1
        normal[0, 2] -= q0 * q2
        normal[0, 3] -= q0 * q3
        normal[1, 1] -= q1 * q1
        normal[1, 2] -= q1 * q2
        normal[1, 3] -= q1 * q3
        normal[2, 2] -= q2 * q2
        normal[2, 3] -= q2 * q3
        normal[3, 3] -= q3 * q3
        rhs[0] -= q0 * qy
        rhs[1] -= q1 * qy
        rhs[2] -= q2 * qy
        rhs[3] -= q3 * qy
    else:
        r.count += 1
    ring[idx, 0] = p0
    ring[idx, 1] = p1
    ring[idx, 2] = p2
    ring[idx, 3] = p3
    ring[idx, 4] = y
    normal[0, 0] += p0 * p0
    normal[0, 1] += p0 * p1
    normal[0, 2] += p0 * p2
    normal[0, 3] += p0 * p3
    normal[1, 1] += p1 * p1
    normal[1, 2] += p1 * p2
    normal[1, 3] += p1 * p3
    normal[2, 2] += p2 * p2
    normal[2, 3] += p2 * p3
    normal[3, 3] += p3 * p3
    rhs[0] += p0 * y
    rhs[1] += p1 * y
    rhs[2] += p2 * y
    rhs[3] += p3 * y
    r.idx = idx + 1 if idx + 1 < n else 0
    r.since_refresh += 1
    if r.since_refresh >= n:  # exact recompute: bounds round-off drift of the running sums
        r.since_refresh = 0
        _refresh_sums(ring, r.count, normal, rhs)
    else:  # keep the lower triangle mirrored for the solver
        for i in range(N_PARAMS):
            for j in range(i):
                normal[i, j] = normal[j, i]


@njit(cache=True)
def _solve_into_record(r, normal, rhs, work):
    out = work[N_PARAMS]  # spare row of the preallocated work array: no allocation per tick
    if not _solve_scaled_cholesky(normal, rhs, work, r.min_pivot, out):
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

    def step(self, position_rad: float, force_nm: float) -> int:
        b = self.buf
        return estimator_step(b.rec, b.ring, b.normal, b.rhs, b.work, position_rad, force_nm)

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
