"""Weights alpha_A + alpha_B = 1 that make the blend of demonstrations A and B
satisfy the estimated impedance of the current object C, eqs. (14)-(18)::

    den     = f_A - f_B + k (x_B - x_A) + d (x'_B - x'_A) + m (x''_B - x''_A)
    alpha_A = (H - f_B + k x_B + d x'_B + m x''_B) / den

Fallback to alpha_A = 1 (plain MRS with A) while the estimator has no estimate
(the warm-up of Section II-D) or when |den| < den_min. alpha_A is also clamped
to [alpha_min, alpha_max], a safety bound the paper does not have.
"""

from __future__ import annotations

import numpy as np
from numba import njit

FALLBACK_NONE = 0
FALLBACK_WARMUP = 1
FALLBACK_SMALL_DEN = 2
FALLBACK_CLAMPED = 3

ALPHA_DTYPE = np.dtype(
    [
        ("den_min", "f8"),
        ("alpha_min", "f8"),
        ("alpha_max", "f8"),
        ("alpha_a", "f8"),
        ("den", "f8"),
        ("fallback", "i8"),
        ("n_small_den", "i8"),
    ]
)


def make_alpha(den_min: float, alpha_min: float, alpha_max: float) -> np.ndarray:
    rec = np.zeros(1, ALPHA_DTYPE)
    rec[0]["den_min"] = den_min
    rec[0]["alpha_min"] = alpha_min
    rec[0]["alpha_max"] = alpha_max
    rec[0]["alpha_a"] = 1.0
    return rec


@njit(cache=True)
def alpha_step(al, have_estimate, m, d, k, h, xa, va, aa, fa, xb, vb, ab, fb):
    """Return alpha_A for this tick (alpha_B = 1 - alpha_A)."""
    r = al[0]
    den = fa - fb + k * (xb - xa) + d * (vb - va) + m * (ab - aa)
    r.den = den
    if have_estimate == 0:
        r.fallback = FALLBACK_WARMUP
        r.alpha_a = 1.0
    elif abs(den) < r.den_min:
        r.fallback = FALLBACK_SMALL_DEN
        r.n_small_den += 1
        r.alpha_a = 1.0
    else:
        alpha = (h - fb + k * xb + d * vb + m * ab) / den
        r.fallback = FALLBACK_NONE
        if alpha > r.alpha_max:
            alpha = r.alpha_max
            r.fallback = FALLBACK_CLAMPED
        elif alpha < r.alpha_min:
            alpha = r.alpha_min
            r.fallback = FALLBACK_CLAMPED
        r.alpha_a = alpha
    return r.alpha_a


class AlphaBlender:
    """Python handle on the alpha record."""

    def __init__(self, den_min: float = 0.001, alpha_min: float = -10.0, alpha_max: float = 11.0):
        self.rec = make_alpha(den_min, alpha_min, alpha_max)

    def step(self, have_estimate: bool, m, d, k, h, xa, va, aa, fa, xb, vb, ab, fb) -> float:
        return alpha_step(self.rec, 1 if have_estimate else 0, m, d, k, h, xa, va, aa, fa, xb, vb, ab, fb)
