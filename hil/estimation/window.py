"""The sliding window's running sums and solver, shared by both estimator methods
(hil.estimation.impedance, hil.estimation.contact)."""

from __future__ import annotations

import math

from numba import njit

N_PARAMS = 4  # M, D, K, H

STATUS_WARMING_UP = 0
STATUS_OK = 1
STATUS_ILL_CONDITIONED = 2
STATUS_NONFINITE_INPUT = 3
STATUS_NONFINITE_RESULT = 4


@njit(cache=True)
def cascade_step(a, g, x, y1, y2):
    """One sample of the Q(s)^2 cascade y1 = Q x, y2 = Q y1 (pole ``a``, cutoff ``g``) and the
    regressors it gives exactly: (y1, y2, x''_f, x'_f, x_f) with x_f = y2, x'_f = g (y1 - y2),
    x''_f = g^2 (x - 2 y1 + y2) (hil.estimation.impedance's docstring)."""
    y1 = a * y1 + (1.0 - a) * x
    y2 = a * y2 + (1.0 - a) * y1
    return y1, y2, g * g * (x - 2.0 * y1 + y2), g * (y1 - y2), y2


@njit(cache=True)
def refresh_sums(ring, count, normal, rhs):
    normal[:, :] = 0.0
    rhs[:] = 0.0
    for s in range(count):
        for i in range(N_PARAMS):
            pi = ring[s, i]
            rhs[i] += pi * ring[s, N_PARAMS]
            for j in range(N_PARAMS):
                normal[i, j] += pi * ring[s, j]


@njit(cache=True)
def solve_scaled_cholesky(normal, rhs, work, min_pivot, out):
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
def window_add(r, ring, normal, rhs, p0, p1, p2, y):
    """Add one filtered sample to the sliding window's running sums (dropping the oldest)."""
    window_add_scaled(r, ring, normal, rhs, p0, p1, p2, 1.0, y)


@njit(cache=True)
def window_add_scaled(r, ring, normal, rhs, p0, p1, p2, p3, y):
    """:func:`window_add` of a sample scaled by sqrt(weight) = p3, its constant column: the
    sums are then those of weighted least squares (hil.estimation.contact)."""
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
        refresh_sums(ring, r.count, normal, rhs)
    else:  # keep the lower triangle mirrored for the solver
        for i in range(N_PARAMS):
            for j in range(i):
                normal[i, j] = normal[j, i]
