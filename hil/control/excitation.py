"""Persistent excitation, eqs. (8)-(9): a 50-100 Hz multisine added to the force
reference, its amplitude the mean DOB output over the last window times ``scale``.

The amplitude follows the contact: small at first touch (no vibration at
contact), larger when a large contact force would otherwise swamp it. ``scale``
is not in the paper (it is 1 there); docs/excitation.md shows why the default
is smaller.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

EXCITATION_DTYPE = np.dtype(
    [
        ("scale", "f8"),
        ("enabled", "i8"),
        ("period_s", "f8"),
        ("n_window", "i8"),
        ("count", "i8"),
        ("idx", "i8"),
        ("sum_nm", "f8"),
        ("amplitude_nm", "f8"),
        ("out_nm", "f8"),
    ]
)


class ExcitationBuffers:
    def __init__(self, frequencies_hz, scale: float, window_s: float, period_s: float, enabled: bool):
        n = int(round(window_s / period_s))
        self.rec = np.zeros(1, EXCITATION_DTYPE)
        r = self.rec[0]
        r["scale"] = scale
        r["enabled"] = 1 if enabled else 0
        r["period_s"] = period_s
        r["n_window"] = n
        self.ring = np.zeros(n)
        self.omega_rad_s = np.array([2.0 * math.pi * f for f in frequencies_hz], dtype=np.float64)


@njit(cache=True)
def excitation_step(x, ring, omega_rad_s, tick, dob_output_nm):
    """Push this tick's DOB output into the window; return the multisine value (Nm)."""
    r = x[0]
    n = r.n_window
    if r.count >= n:
        r.sum_nm -= ring[r.idx]
    else:
        r.count += 1
    ring[r.idx] = dob_output_nm
    r.sum_nm += dob_output_nm
    r.idx = r.idx + 1 if r.idx + 1 < n else 0
    if r.enabled == 0:
        r.out_nm = 0.0
        return 0.0
    r.amplitude_nm = r.scale * r.sum_nm / n  # eq. (8): (1/N) sum over the window
    t = tick * r.period_s
    s = 0.0
    for w in omega_rad_s:
        s += math.sin(w * t)
    r.out_nm = r.amplitude_nm * s
    return r.out_nm
