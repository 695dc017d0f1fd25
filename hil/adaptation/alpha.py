"""Weights alpha_A + alpha_B = 1 that make the blend of demonstrations A and B
satisfy the estimated impedance of the current object C, eqs. (14)-(18)::

    den     = f_A - f_B + k (x_B - x_A) + d (x'_B - x'_A) + m (x''_B - x''_A)
    num     = H - f_B + k x_B + d x'_B + m x''_B
    alpha_A = num / den

Two rules, chosen by ``adaptation.method`` (``METHOD_PAPER`` / ``METHOD_ROBUST``):

``paper`` (:func:`alpha_step`), the paper's literal rule: alpha_A = 1 (plain MRS
with A) while the estimator has no estimate (the warm-up of Section II-D) or when
|den| < den_min (0.001 N m); otherwise num / den, clamped to [alpha_min,
alpha_max] (the clamp is ours). den can change sign between two ticks without
ever landing inside the +-den_min band, and then alpha_A jumps from one clamp
to the other in one tick (docs/control.md).

``robust`` (:func:`alpha_step_robust`, the default), of our design:

1. an exponentially weighted least-squares fit of ``den alpha = num`` over the
   last ``window_s`` with a prior alpha_A = ``prior_alpha`` (1, the paper's own
   fallback: MRS with A)::

       alpha_ls = (S_dn + lam2 prior_alpha) / (S_dd + lam2),
       S_dd = <den^2>, S_dn = <den num>,  lam2 = (den_rel_min * F)^2,
       F = max(|f_A|, |f_B|, force_floor_nm)

   S_dd is a sum of squares, so it never changes sign; where den is small
   against the forces (|den| << den_rel_min F) alpha_A goes smoothly to the
   prior instead of jumping to a clamp, and where |den| >> den_rel_min F it is
   the paper's num / den (averaged over a window much shorter than the motion);
2. out of contact, no fit: with w = contact_weight of the smaller demonstrated
   force (0 below ``contact_floor_nm``, 1 from twice it) the target is
   w alpha_ls + (1 - w) clip(alpha_A, 0, 1): unless both demonstrations press,
   alpha_A holds and moves only into [0, 1] (C's impedance says nothing about
   how to weigh two free-space motions);
2b. reach, position demonstrations (the force command completed, 5.): the target
   keeps x_C = x_B + alpha (x_A - x_B) within C's deformation under the force both
   demonstrations exert of their envelope, |x_C - [x_A, x_B]| <= min(|f_A|, |f_B|) / k
   (k: C's estimated stiffness). Position demonstrations agree on x: their spread is
   tracking error, and extrapolating it (x 11 at the clamp) is only magnified noise;
   the force C needs comes from the completion, not from alpha. In a hold the bound is
   far (1.25 N m / 6.1 N m/rad = 0.20 rad against 0.015 rad of extrapolated spread on
   hard springs); as a release unloads the demonstrations it closes with their force,
   so alpha_A is back in [0, 1] before either lets go instead of magnifying the few
   milliseconds by which two demonstrations leave their objects apart
   (docs/transitions.md, "The release ramp");
3. a rate limit: alpha_A moves by at most ``max_rate_per_ms`` per millisecond
   (from 1 at the end of the warm-up too);
4. admissibility: alpha_A is kept inside the interval where the blended position
   x_B + alpha (x_A - x_B) lies in [position_min_rad, position_max_rad] (the
   safety range), intersected with [alpha_min, alpha_max]. Admissibility wins
   over the rate limit when both cannot hold (the interval itself moved).

Then :func:`blend_commands` forms the commands of eqs. (10)-(11) and

5. completes them with C's estimated impedance (``complete``): the residual
   r = num - alpha_A den = Z_C(x_C) - f_C, averaged over ``window_s`` and
   weighted by max(w, C's own contact weight), goes into the force command
   (COMPLETE_FORCE, position demonstrations) or the position command
   (COMPLETE_POSITION, r / k, bounded by the demonstrations' spread). The residual
   is C's impedance: it holds while C presses and goes to 0 with C's deformation
   (with 2b. x_C is then the demonstrations' own), not in the 4 ms in which the
   demonstrations' smaller force passes from 2 to 1 contact floor at a release.
   Where alpha_A solves eq. (13) r = 0; where no weight can (den near 0 where A
   and B press alike, a clamp, the rate limit) the commands still agree with C
   instead of carrying A's and B's force into a sample that presses far less
   (docs/control.md, "Why far extrapolation tripped");
6. out of contact (the demonstrations and C's measured force) draws them into
   the demonstrations' envelope [min(x_A, x_B), max(x_A, x_B)] and the same for
   f, closing over ``release_s`` and opening at once; a grasp never pulls: the
   force command is clipped at 0 rather than bending alpha_A to it, because near
   first contact f_A - f_B is of the size of the noise and a bound
   -f_B / (f_A - f_B) would throw alpha_A about.

``fallback`` says which of these decided the tick (FALLBACK_*); the experiment
harness counts them per trial.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

METHOD_PAPER = 0
METHOD_ROBUST = 1
METHODS = {"paper": METHOD_PAPER, "robust": METHOD_ROBUST}

# Impedance-consistent completion (blend_commands): which command takes the blend's residual.
COMPLETE_OFF = 0
COMPLETE_FORCE = 1      # position demonstrations (they agree on x): the force command
COMPLETE_POSITION = 2   # force demonstrations (they agree on f): the position command

FALLBACK_NONE = 0
FALLBACK_WARMUP = 1
FALLBACK_SMALL_DEN = 2      # paper: |den| < den_min; robust: the prior outweighs the data
FALLBACK_CLAMPED = 3        # [alpha_min, alpha_max]
FALLBACK_RATE_LIMITED = 4   # robust: the rate limit held alpha_A back
FALLBACK_ADMISSIBLE = 5     # robust: the position range or a non-pulling force held alpha_A back
FALLBACK_REACH = 6          # robust: C's deformation under the demonstrated force bounded the extrapolation
FALLBACK_TEXT = {
    FALLBACK_NONE: "none", FALLBACK_WARMUP: "warm-up", FALLBACK_SMALL_DEN: "small den",
    FALLBACK_CLAMPED: "clamped", FALLBACK_RATE_LIMITED: "rate limited", FALLBACK_ADMISSIBLE: "admissible range",
    FALLBACK_REACH: "reach",
}

ALPHA_DTYPE = np.dtype(
    [
        ("method", "i8"),
        ("den_min", "f8"),
        ("alpha_min", "f8"),
        ("alpha_max", "f8"),
        ("alpha_a", "f8"),
        ("den", "f8"),
        ("fallback", "i8"),
        ("n_small_den", "i8"),
        # robust rule
        ("den_rel_min", "f8"),
        ("force_floor_nm", "f8"),
        ("ew_beta", "f8"),          # 1 - exp(-period / window)
        ("max_step", "f8"),         # max |delta alpha_A| per tick
        ("position_min_rad", "f8"),
        ("position_max_rad", "f8"),
        ("s_dd", "f8"),
        ("s_dn", "f8"),
        ("lam2", "f8"),
        ("prior_alpha", "f8"),
        ("started", "i8"),
        # impedance-consistent completion (blend_commands)
        ("num", "f8"),
        ("complete", "i8"),         # COMPLETE_*: which channel takes the blend's residual
        ("contact_floor_nm", "f8"),
        ("residual", "f8"),         # num - alpha_A den of the tick (N m)
        ("contact_w", "f8"),        # contact_weight of the tick
        ("res_avg", "f8"),          # the residual averaged over window_s
        ("envelope_w", "f8"),       # how far the demonstrations' envelope is open (1: contact)
        ("release_step", "f8"),     # the most envelope_w closes in a tick
        ("release_rule", "i8"),     # 1: the reach bound (2b.) and the completion held by C's contact (5.)
    ]
)


def make_alpha(
    den_min: float,
    alpha_min: float,
    alpha_max: float,
    *,
    method: str = "paper",
    period_s: float = 1e-4,
    den_rel_min: float = 0.01,
    force_floor_nm: float = 0.1,
    window_s: float = 0.002,
    max_rate_per_ms: float = 0.2,
    prior_alpha: float = 1.0,
    position_min_rad: float = -math.inf,
    position_max_rad: float = math.inf,
    complete: int = COMPLETE_OFF,
    contact_floor_nm: float = 0.05,
    release_s: float = 0.01,
    release_rule: bool = True,
) -> np.ndarray:
    """The alpha record; ``method`` 'paper' (eqs. 14-18 as written) or 'robust' (module docstring).

    ``release_rule`` False: the robust rule without the reach bound (2b.) and with the
    completion weighted by the demonstrations' contact alone, as before issue 14's 0.15 s
    release (kept to measure against, docs/transitions.md)."""
    if method not in METHODS:
        raise ValueError(f"adaptation method {method!r}: choose from {', '.join(METHODS)}")
    rec = np.zeros(1, ALPHA_DTYPE)
    r = rec[0]
    r["method"] = METHODS[method]
    r["den_min"] = den_min
    r["alpha_min"] = alpha_min
    r["alpha_max"] = alpha_max
    r["alpha_a"] = 1.0
    r["den_rel_min"] = den_rel_min
    r["force_floor_nm"] = force_floor_nm
    r["ew_beta"] = 1.0 - math.exp(-period_s / window_s)
    r["max_step"] = max_rate_per_ms * period_s * 1e3
    r["prior_alpha"] = prior_alpha
    r["position_min_rad"] = position_min_rad
    r["position_max_rad"] = position_max_rad
    r["complete"] = complete
    r["contact_floor_nm"] = contact_floor_nm
    r["release_step"] = period_s / release_s
    r["release_rule"] = 1 if release_rule else 0
    return rec


@njit(cache=True)
def alpha_step(al, have_estimate, m, d, k, h, xa, va, aa, fa, xb, vb, ab, fb):
    """The paper's rule, eqs. (14)-(18): return alpha_A for this tick (alpha_B = 1 - alpha_A)."""
    r = al[0]
    den = fa - fb + k * (xb - xa) + d * (vb - va) + m * (ab - aa)
    r.den = den
    r.num = h - fb + k * xb + d * vb + m * ab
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


@njit(cache=True)
def admissible_interval(r, xa, xb):
    """[lo, hi] of alpha_A keeping the blended position in the safety range."""
    lo = r.alpha_min
    hi = r.alpha_max
    # x_C = x_B + alpha (x_A - x_B) in [x_min, x_max]
    dx = xa - xb
    if dx != 0.0:
        a1 = (r.position_min_rad - xb) / dx
        a2 = (r.position_max_rad - xb) / dx
        if a1 > a2:
            a1, a2 = a2, a1
        lo = max(lo, a1)
        hi = min(hi, a2)
    if lo > hi:  # no alpha keeps it in range (a recording itself outside): take the nearer of A, B
        lo = hi = 1.0 if abs(1.0 - lo) <= abs(0.0 - lo) else 0.0
    return lo, hi


@njit(cache=True)
def contact_weight(f_nm, floor):
    """How far a demonstration force means contact: 0 below ``floor`` (free space), 1 from
    twice it, linear between (continuous in the force)."""
    w = (abs(f_nm) - floor) / floor
    return 0.0 if w < 0.0 else (1.0 if w > 1.0 else w)


@njit(cache=True)
def alpha_step_robust(al, have_estimate, m, d, k, h, xa, va, aa, fa, xb, vb, ab, fb):
    """The robust rule (module docstring): return alpha_A for this tick."""
    r = al[0]
    den = fa - fb + k * (xb - xa) + d * (vb - va) + m * (ab - aa)
    num = h - fb + k * xb + d * vb + m * ab
    r.den = den
    r.num = num
    prev = r.alpha_a
    if have_estimate == 0:
        r.fallback = FALLBACK_WARMUP
        r.alpha_a = 1.0
        return 1.0
    f_scale = max(abs(fa), abs(fb), r.force_floor_nm)
    lam2 = (r.den_rel_min * f_scale) ** 2
    b = r.ew_beta
    if r.started == 0:
        r.s_dd = den * den
        r.s_dn = den * num
        r.started = 1
    else:
        r.s_dd += b * (den * den - r.s_dd)
        r.s_dn += b * (den * num - r.s_dn)
    r.lam2 = lam2
    target = (r.s_dn + lam2 * r.prior_alpha) / (r.s_dd + lam2)
    # Unless both demonstrations are in contact, the impedance of C says nothing about how
    # to weigh them: alpha_A holds, and moves (at the rate limit) only as far as needed to
    # reach [0, 1], where the blend interpolates between the demonstrations' own motions.
    w = contact_weight(min(abs(fa), abs(fb)), r.contact_floor_nm)
    r.contact_w = w
    held = 0.0 if prev < 0.0 else (1.0 if prev > 1.0 else prev)
    target = w * target + (1.0 - w) * held
    state = FALLBACK_NONE
    if r.s_dd < lam2 or w < 1.0:
        state = FALLBACK_SMALL_DEN
        r.n_small_den += 1
    if r.release_rule != 0 and r.complete == COMPLETE_FORCE and k > 0.0:
        # reach (2b.): x_C = x_B + alpha (x_A - x_B) leaves the demonstrations' envelope by at most
        # C's deformation under the force both demonstrations exert, min(|f_A|, |f_B|) / k
        spread = abs(xa - xb)
        reach = min(abs(fa), abs(fb)) / k
        if spread * 1e6 > reach:    # else the bound lies beyond any clamp
            lo_r = -reach / spread
            if target < lo_r:
                target = lo_r
                state = FALLBACK_REACH
            elif target > 1.0 - lo_r:
                target = 1.0 - lo_r
                state = FALLBACK_REACH
    step = target - prev
    if step > r.max_step:
        target = prev + r.max_step
        state = FALLBACK_RATE_LIMITED
    elif step < -r.max_step:
        target = prev - r.max_step
        state = FALLBACK_RATE_LIMITED
    lo, hi = admissible_interval(r, xa, xb)
    if target < lo:
        target = lo
        state = FALLBACK_CLAMPED if lo == r.alpha_min else FALLBACK_ADMISSIBLE
    elif target > hi:
        target = hi
        state = FALLBACK_CLAMPED if hi == r.alpha_max else FALLBACK_ADMISSIBLE
    r.fallback = state
    r.alpha_a = target
    return target


@njit(cache=True)
def blend_alpha(al, have_estimate, m, d, k, h, xa, va, aa, fa, xb, vb, ab, fb):
    """alpha_A by the record's method (paper or robust)."""
    if al[0].method == METHOD_ROBUST:
        return alpha_step_robust(al, have_estimate, m, d, k, h, xa, va, aa, fa, xb, vb, ab, fb)
    return alpha_step(al, have_estimate, m, d, k, h, xa, va, aa, fa, xb, vb, ab, fb)


@njit(cache=True)
def blend_commands(al, alpha, have_estimate, k, xa, fa, xb, fb, f_meas):
    """The blended commands x_C, f_C of eqs. (10)-(11) for this tick's alpha_A.

    The robust rule completes them with the estimated impedance of C and keeps them in
    the demonstrations' envelope out of contact (module docstring, 5. and 6.); its force
    command never pulls. ``f_meas``: C's measured (filtered RFOB) force."""
    r = al[0]
    r.residual = 0.0
    if r.method != METHOD_ROBUST:
        beta = 1.0 - alpha
        return alpha * xa + beta * xb, alpha * fa + beta * fb
    beta = 1.0 - alpha
    x_cmd = alpha * xa + beta * xb
    f_cmd = alpha * fa + beta * fb
    if r.complete != COMPLETE_OFF and have_estimate != 0:
        # averaged over the rule's window like alpha_A itself (num and den carry the noise of
        # x'' and the RFOB force tick by tick); all of it while both demonstrations press
        # with twice the floor, none once either is out of contact; with the release rule
        # also all of it while C itself presses (the residual is C's impedance: it holds while
        # C is in contact, and goes to 0 with C's deformation instead of in one step)
        r.res_avg += r.ew_beta * ((r.num - alpha * r.den) - r.res_avg)
        wr = r.contact_w
        if r.release_rule != 0:
            wr = max(wr, contact_weight(f_meas, r.contact_floor_nm))
        res = r.res_avg * wr
        if r.complete == COMPLETE_FORCE:
            f_cmd += res
            r.residual = res
        elif k > 0.0:
            # x_C moves along C's estimated stiffness; never by more than the demonstrations'
            # own spread from x_C, so a poor K estimate cannot throw the position
            dx = res / k
            lim = abs(xa - xb) + abs(alpha) * abs(xa - xb)
            dx = max(-lim, min(lim, dx))
            x_cmd -= dx
            r.residual = res
    # Out of contact (the demonstrations and C) the commands stay inside the demonstrations'
    # own envelope (between A's and B's position and force). It opens with the contact
    # weight, at once; while C still presses it stays open (C leaves its own deformation
    # first); it closes over at least release_s, so the commands follow it continuously.
    w = max(r.contact_w if have_estimate != 0 else 0.0, contact_weight(f_meas, r.contact_floor_nm))
    w = max(w, r.envelope_w - r.release_step)
    r.envelope_w = w
    x_in = min(max(x_cmd, min(xa, xb)), max(xa, xb))
    f_in = min(max(f_cmd, min(fa, fb)), max(fa, fb))
    x_cmd = x_in + w * (x_cmd - x_in)
    f_cmd = f_in + w * (f_cmd - f_in)
    if f_cmd < 0.0:  # a grasp never pulls
        f_cmd = 0.0
    return x_cmd, f_cmd


class AlphaBlender:
    """Python handle on the alpha record (default: the paper's rule, as before)."""

    def __init__(self, den_min: float = 0.001, alpha_min: float = -10.0, alpha_max: float = 11.0, **robust):
        self.rec = make_alpha(den_min, alpha_min, alpha_max, **robust)

    def step(self, have_estimate: bool, m, d, k, h, xa, va, aa, fa, xb, vb, ab, fb) -> float:
        return blend_alpha(self.rec, 1 if have_estimate else 0, m, d, k, h, xa, va, aa, fa, xb, vb, ab, fb)

    @property
    def fallback(self) -> int:
        return int(self.rec[0]["fallback"])
