"""The ``contact`` estimator's extra parts (``estimator.method = "contact"``, docs/control.md):
contact detection from the RFOB force, and M, D from the excitation band.

Contact detection. The RFOB force is what a bench measures of the object. Contact is
declared when it rises above ``contact_on_nm`` and ended when it stays below
``contact_off_nm`` for ``contact_off_ticks`` ticks (hysteresis, so the RFOB's noise in
free space does not chatter). At either edge the sliding window of eq. (7) is emptied
(hil.estimation.impedance restarts it), so no free-space sample is fitted with a contact
one; the window then grows from the restart and is solved as soon as it holds
``min_samples``.

M and D from the excitation band. Over the 0.1 s window the slow grasp motion makes x'
nearly a linear combination of x and the constant, so the window's least squares lets
K and H absorb damping (bias about D x''/x'; tests/test_estimation_damping_leak.py).
In the band of the multisine (eqs. 8-9, 50-100 Hz) x and x' are in quadrature and the
slow motion, the hardening's curvature and H are absent. So the Q(s)^2-filtered
regressors and force are high-passed (first order, ``highpass_hz``), and
f_hp = M x''_hp + D x'_hp + K x_hp is fitted by exponentially forgetting least squares
(memory ``md_memory_s``) over the ticks in detected contact only. At a detected contact
the memory is cut to ``md_carry_s`` (old data discounted, not thrown away: the next grasp
is usually the same object). The window's fit then solves for K and H with M and D fixed
(the partitioned normal equations: an exact sub-solve of the same running sums).
"""

from __future__ import annotations

import math

from numba import njit

CONTACT_FIELDS = [
    ("method", "i8"),            # 0 paper, 1 contact
    ("contact_on_nm", "f8"),
    ("contact_off_nm", "f8"),
    ("contact_off_ticks", "i8"),
    ("in_contact", "i8"),        # the detector's state
    ("below_ticks", "i8"),
    ("restarts", "i8"),          # window restarts so far (contact and release edges)
    ("min_samples", "i8"),
    ("separate_md", "i8"),       # 1: M, D from the excitation band; 0: all four from the window
    ("hp_a", "f8"),              # high-pass coefficient
    ("hu0", "f8"), ("hu1", "f8"), ("hu2", "f8"), ("huy", "f8"),   # last inputs
    ("hh0", "f8"), ("hh1", "f8"), ("hh2", "f8"), ("hhy", "f8"),   # high-passed outputs
    ("s00", "f8"), ("s01", "f8"), ("s02", "f8"), ("s11", "f8"), ("s12", "f8"), ("s22", "f8"),
    ("t0", "f8"), ("t1", "f8"), ("t2", "f8"),
    ("md_n", "f8"),              # effective sample count of the band sums
    ("md_nmax", "f8"),
    ("md_ncarry", "f8"),
    ("md_nmin", "f8"),
    ("md_m", "f8"),
    ("md_d", "f8"),
    ("md_ok", "i8"),
    ("md_every", "i8"),
    ("md_tick", "i8"),
]

METHOD_PAPER = 0
METHOD_CONTACT = 1
METHODS = {"paper": METHOD_PAPER, "contact": METHOD_CONTACT}


def init_contact(r, method: str, period_s: float, *, contact_on_nm: float, contact_off_nm: float,
                 contact_off_s: float, min_samples_s: float, separate_md: bool, highpass_hz: float,
                 md_memory_s: float, md_carry_s: float, md_min_s: float, md_every: int) -> None:
    """Write the contact settings into the estimator record ``r`` (one row)."""
    r["method"] = METHODS[method]
    r["contact_on_nm"] = contact_on_nm
    r["contact_off_nm"] = contact_off_nm
    r["contact_off_ticks"] = max(1, int(round(contact_off_s / period_s)))
    r["min_samples"] = max(4, int(round(min_samples_s / period_s)))
    r["separate_md"] = 1 if separate_md else 0
    wc = 2.0 * math.pi * highpass_hz
    r["hp_a"] = 1.0 / (1.0 + wc * period_s)   # backward-Euler first-order high-pass
    r["md_nmax"] = max(1.0, md_memory_s / period_s)
    r["md_ncarry"] = max(1.0, md_carry_s / period_s)
    r["md_nmin"] = max(1.0, md_min_s / period_s)
    r["md_every"] = max(1, int(md_every))


@njit(cache=True)
def detect_contact(r, force_nm):
    """Update the detector with the RFOB force; returns 1 on a contact or release edge."""
    if r.in_contact == 0:
        if force_nm > r.contact_on_nm:
            r.in_contact = 1
            r.below_ticks = 0
            return 1
        return 0
    if force_nm < r.contact_off_nm:
        r.below_ticks += 1
        if r.below_ticks >= r.contact_off_ticks:
            r.in_contact = 0
            r.below_ticks = 0
            return 1
    else:
        r.below_ticks = 0
    return 0


@njit(cache=True)
def band_update(r, p0, p1, p2, y):
    """High-pass the filtered regressors; in contact, add them to the M, D, K band sums and
    re-solve every ``md_every`` ticks."""
    a = r.hp_a
    h0 = a * (r.hh0 + p0 - r.hu0)
    h1 = a * (r.hh1 + p1 - r.hu1)
    h2 = a * (r.hh2 + p2 - r.hu2)
    hy = a * (r.hhy + y - r.huy)
    r.hu0, r.hu1, r.hu2, r.huy = p0, p1, p2, y
    r.hh0, r.hh1, r.hh2, r.hhy = h0, h1, h2, hy
    if r.in_contact == 0:
        return
    n = r.md_n + 1.0
    if n > r.md_nmax:
        n = r.md_nmax
    r.md_n = n
    w = 1.0 / n
    v = 1.0 - w
    r.s00 = v * r.s00 + w * h0 * h0
    r.s01 = v * r.s01 + w * h0 * h1
    r.s02 = v * r.s02 + w * h0 * h2
    r.s11 = v * r.s11 + w * h1 * h1
    r.s12 = v * r.s12 + w * h1 * h2
    r.s22 = v * r.s22 + w * h2 * h2
    r.t0 = v * r.t0 + w * h0 * hy
    r.t1 = v * r.t1 + w * h1 * hy
    r.t2 = v * r.t2 + w * h2 * hy
    r.md_tick += 1
    if r.md_tick < r.md_every or n < r.md_nmin:
        return
    r.md_tick = 0
    _solve_band(r)


@njit(cache=True)
def _solve_band(r):
    """3x3 Jacobi-scaled solve of the band sums for (M, D, K_band); keeps M, D on failure."""
    if not (r.s00 > 0.0 and r.s11 > 0.0 and r.s22 > 0.0):
        return
    i0 = 1.0 / math.sqrt(r.s00)
    i1 = 1.0 / math.sqrt(r.s11)
    i2 = 1.0 / math.sqrt(r.s22)
    a01 = r.s01 * i0 * i1
    a02 = r.s02 * i0 * i2
    a12 = r.s12 * i1 * i2
    b0 = r.t0 * i0
    b1 = r.t1 * i1
    b2 = r.t2 * i2
    det = 1.0 + 2.0 * a01 * a02 * a12 - a01 * a01 - a02 * a02 - a12 * a12
    if not (det > 1e-9):
        return
    # Cramer's rule on the unit-diagonal scaled matrix
    x0 = (b0 * (1.0 - a12 * a12) - a01 * (b1 - a12 * b2) + a02 * (b1 * a12 - b2)) / det
    x1 = ((b1 - a12 * b2) - b0 * (a01 - a12 * a02) + a02 * (a01 * b2 - a02 * b1)) / det
    m = x0 * i0
    d = x1 * i1
    if math.isfinite(m) and math.isfinite(d):
        r.md_m = m
        r.md_d = d
        r.md_ok = 1


@njit(cache=True)
def discount_band(r):
    """At a detected contact: keep at most ``md_ncarry`` samples' worth of the band sums."""
    if r.md_n > r.md_ncarry:
        r.md_n = r.md_ncarry
