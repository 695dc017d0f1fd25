"""The ``contact`` estimator's extra parts (``estimator.method = "contact"``, docs/control.md):
contact detection from the RFOB force, and M, D from the excitation band.

Contact detection. The RFOB force is what a bench measures of the object. Contact is
declared when it rises above ``contact_on_nm`` and ended when it stays below
``contact_off_nm`` for ``contact_off_ticks`` ticks (hysteresis, so the RFOB's noise in
free space does not chatter). At either edge the sliding window of eq. (7) is emptied
(hil.estimation.impedance restarts it), so no free-space sample is fitted with a contact
one; the window then grows from the restart and is solved as soon as it holds
``min_samples``.

K is the tangent at the newest position. The samples harden (docs/transitions.md): across a
window of a fast closing the tangent changes by 20-40 %, and a straight line through the
window gives the secant at its middle, tens of ms late. So the window fits
f - M x'' - D x' = K u + C u^2 + H_c with u = x - x_now (x_now the newest filtered position)
and reports K = dK/du at u = 0 and H = H_c - K x_now, the paper's linear model eq. (7) as the
tangent at the finger's position. The centred sums come from raw moment sums (x^0..x^4) kept
beside the window's; a prior C = 0 with the weight of a ``quad_ridge_rad`` spread keeps C
from fitting noise when the window barely moves. The prior weighs as ``quad_ridge_fade_s`` of
samples once the window is longer (s0 q^4 n / (n + k), k samples since the restart): weighing
as the whole window, it kept C near 0 however long a closing went on, and what it took from
the curvature D absorbed (docs/control.md, item 9).

Friction and the encoder (docs/control.md, items 6 and 7). The RFOB's Coulomb term is put back
and re-evaluated on the filtered velocity x'_f, and samples where the sign of x'_f is in doubt
are weighted down (weighted least squares: the ring holds sqrt(w) times each sample, its
constant column sqrt(w)). The regressors come from the edge-timed encoder position
(:func:`edge_timed_position`), not from the reading's steps.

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

The filters' start-up transient (``transient_term``, docs/control.md item 8). The window fits
Q(s)^2-filtered signals; for 5-10 ms after a touch the filters still remember free space, where
f = 0 while K x + D x' + H is not, and no D, K, H fits that memory. The memory of the two-state
cascade is c1 a^k + c2 k a^k (a = e^(-gT), k ticks since any reference), so after each restart a
term c a^k (k from the restart's oldest sample) is fitted beside D, K, C, H: its coefficient is
eliminated from the normal equations (Schur complement) with six weighted sums of a^k times the
regressors, added while a^k > 1e-9 and removed as those samples leave the window; the term leaves
the fit once the window's oldest sample has a^k < 1e-3. One term, not two: the second also
absorbed the impact's real damping (measured in docs/control.md).

The actuation delay (``actuation_delay_periods``). The RFOB takes the last computed torque as the
one that acted over the last period; a bench acts one period later, so the RFOB's output is off
by Q (tau_prev - tau_prev2), exactly (the observer is linear in the torque).
hil.estimation.impedance.estimator_step, given the RFOB's torque each tick, subtracts it before
the estimator's own Q.
"""

from __future__ import annotations

import math

from numba import njit

from hil.estimation.friction import coulomb_nm
from hil.estimation.window import (
    STATUS_ILL_CONDITIONED,
    STATUS_NONFINITE_RESULT,
    STATUS_OK,
    STATUS_WARMING_UP,
    cascade_step,
    refresh_sums,
    solve_scaled_cholesky,
    window_add_scaled,
)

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
    ("md_skip", "i8"),           # window samples after a restart before the band sums take any
    ("quad_ridge4", "f8"),       # quad_ridge_rad ** 4
    ("quad_fade", "f8"),         # quad_ridge_fade_s in ticks n: prior weight n / (n + k), k since restart; 0: off
    ("d_ridge2", "f8"),          # d_ridge_rad_s ** 2
    ("onset_nm", "f8"),          # at a detected contact, keep the newest samples whose force exceeds this
    ("step_nm", "f8"),           # change detector: |one-step residual| above this ...
    ("step_rel", "f8"),          # ... plus this fraction of the force ...
    ("step_ticks", "i8"),        # ... with one sign for this many ticks restarts the window; 0: off
    ("step_min", "i8"),          # window samples before the detector watches
    ("step_run", "i8"),
    ("step_sign", "i8"),
    ("st_m", "f8"), ("st_d", "f8"), ("st_k", "f8"), ("st_h", "f8"),  # the fit a run of residuals is tested against
    ("steps", "i8"),             # restarts by the change detector
    ("rfob_j", "f8"),            # the RFOB's inertia (kg m^2): its pseudo-differentiation term
    ("rfob_fc", "f8"),           # the RFOB's Coulomb friction (N m) and its smoothing (rad/s)
    ("rfob_w", "f8"),
    ("cq1", "f8"), ("cq2", "f8"),  # Q and Q^2 of the RFOB's Coulomb term
    ("inv_period", "f8"),
    ("enc_step", "f8"),          # encoder step (rad): the regressors' position is edge-timed; 0: off
    ("er_started", "i8"), ("er_k", "i8"), ("er_tick", "i8"), ("er_dir", "i8"),
    ("er_last", "f8"), ("er_edge", "f8"), ("er_v", "f8"),
    ("er_span", "i8"),           # ticks between the last two edges in one direction (0: after a reversal)
    ("z1", "f8"), ("z2", "f8"),  # the Q(s)^2 cascade of the edge-timed position
    ("doubt_v", "f8"),           # weights: |x'_f| below which the Coulomb sign is in doubt (0: off) ...
    ("noise2", "f8"),            # ... against this force noise floor, squared (N m)^2
    ("zq", "f8"),                # Q(s) applied to x''_f
    ("x3", "f8"), ("x4", "f8"), ("qy", "f8"), ("qp0", "f8"), ("qp1", "f8"),  # window sums of x^3, x^4, x^2 y, ..
    # the filters' start-up transient after a restart (module docstring): a term a^k, k ticks from
    # the restart's oldest sample, fitted beside D, K, C, H while the window holds such samples
    ("tr_on", "i8"),             # 1: fit it
    ("tr_len", "i8"),            # the term is 0 from k = tr_len on (a^k < 1e-9)
    ("tr_drop", "i8"),           # it leaves the fit once the window's oldest sample has a^k < 1e-3
    ("tr_next", "i8"),           # k of the next sample: samples since the last restart
    ("tr_active", "i8"),         # 1 while it is in the fit
    ("ts", "f8"), ("tx", "f8"), ("tq", "f8"), ("tv", "f8"), ("ta", "f8"), ("ty", "f8"), ("tg", "f8"),
    # weighted window sums of a^k times 1, x, x^2, x', x'', y and a^k
    ("act_delay", "i8"),         # 1: the RFOB force is aligned with one period of actuation delay
    ("dq", "f8"),                # Q of the RFOB's torque step (that alignment) ...
    ("tau_last", "f8"),          # ... from the torque it was given the tick before
    ("xq_stages", "i8"),         # further Q stages on the fitted force and regressors (0-2)
    ("xq", "f8", (2, 4)),        # their states, one row per stage: y, x''_f, x'_f, x_f
    ("x_tangent", "f8"),         # the position K is the tangent at: x_f before those stages
]

METHOD_PAPER = 0
METHOD_CONTACT = 1
METHODS = {"paper": METHOD_PAPER, "contact": METHOD_CONTACT}


def init_contact(r, method: str, period_s: float, *, contact_on_nm: float, contact_off_nm: float,
                 contact_off_s: float, min_samples_s: float, separate_md: bool, highpass_hz: float,
                 md_memory_s: float, md_carry_s: float, md_min_s: float, md_every: int, md_skip_s: float,
                 quad_ridge_rad: float, d_ridge_rad_s: float, onset_nm: float = 0.0,
                 step_nm: float = 0.0, step_rel: float = 0.0, step_s: float = 0.002, step_min_s: float = 0.01,
                 rfob_inertia_kgm2: float = 0.0, rfob_coulomb_nm: float = 0.0,
                 rfob_smoothing_rad_s: float = 0.01, friction_doubt_rad_s: float = 0.0,
                 force_noise_nm: float = 0.001, encoder_step_rad: float = 0.0, transient_term: bool = False,
                 actuation_delay_periods: int = 0, quad_ridge_fade_s: float = 0.0,
                 regressor_stages: int = 0) -> None:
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
    r["md_skip"] = int(round(md_skip_s / period_s))
    r["quad_ridge4"] = quad_ridge_rad ** 4
    r["quad_fade"] = quad_ridge_fade_s / period_s
    r["d_ridge2"] = d_ridge_rad_s ** 2
    r["onset_nm"] = onset_nm
    r["step_nm"] = step_nm
    r["step_rel"] = step_rel
    r["step_ticks"] = max(1, int(round(step_s / period_s))) if step_nm > 0 else 0
    r["step_min"] = int(round(step_min_s / period_s))
    r["rfob_j"] = rfob_inertia_kgm2
    r["rfob_fc"] = rfob_coulomb_nm
    r["inv_period"] = 1.0 / period_s
    r["doubt_v"] = friction_doubt_rad_s
    r["enc_step"] = encoder_step_rad
    r["noise2"] = force_noise_nm ** 2
    r["rfob_w"] = rfob_smoothing_rad_s
    gt = r["g"] * period_s  # the pole a = exp(-g T): a^k < eps from k = ln(1/eps) / (g T)
    r["tr_on"] = 1 if transient_term and gt > 0 else 0
    r["tr_len"] = int(math.ceil(math.log(1e9) / gt)) if gt > 0 else 0
    r["tr_drop"] = int(math.ceil(math.log(1e3) / gt)) if gt > 0 else 0
    if actuation_delay_periods not in (0, 1):
        raise ValueError(f"actuation_delay_periods {actuation_delay_periods}: 0 or 1")
    r["act_delay"] = actuation_delay_periods
    if regressor_stages not in (0, 1, 2):
        raise ValueError(f"regressor_stages {regressor_stages}: 0, 1 or 2")
    r["xq_stages"] = regressor_stages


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
    if r.in_contact == 0 or r.count < r.md_skip:  # free space, or the contact's first transient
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
def solve3(s00, s01, s02, s11, s12, s22, t0, t1, t2, min_pivot):
    """Symmetric 3x3 solve, Jacobi-scaled, by Cramer's rule; ok False if ill-conditioned."""
    if not (s00 > 0.0 and s11 > 0.0 and s22 > 0.0):
        return False, 0.0, 0.0, 0.0
    i0 = 1.0 / math.sqrt(s00)
    i1 = 1.0 / math.sqrt(s11)
    i2 = 1.0 / math.sqrt(s22)
    a01 = s01 * i0 * i1
    a02 = s02 * i0 * i2
    a12 = s12 * i1 * i2
    b0 = t0 * i0
    b1 = t1 * i1
    b2 = t2 * i2
    det = 1.0 + 2.0 * a01 * a02 * a12 - a01 * a01 - a02 * a02 - a12 * a12
    if not (det > min_pivot):
        return False, 0.0, 0.0, 0.0
    x0 = (b0 * (1.0 - a12 * a12) - a01 * (b1 - a12 * b2) + a02 * (b1 * a12 - b2)) / det
    x1 = ((b1 - a12 * b2) - b0 * (a01 - a12 * a02) + a02 * (a01 * b2 - a02 * b1)) / det
    x2 = ((b2 - a12 * b1) - a01 * (a01 * b2 - a02 * b1) + b0 * (a01 * a12 - a02)) / det
    return True, x0 * i0, x1 * i1, x2 * i2


@njit(cache=True)
def _solve_band(r):
    """(M, D, K_band) from the band sums; keeps M, D on failure."""
    ok, m, d, _ = solve3(r.s00, r.s01, r.s02, r.s11, r.s12, r.s22, r.t0, r.t1, r.t2, 1e-9)
    if ok and math.isfinite(m) and math.isfinite(d):
        r.md_m = m
        r.md_d = d
        r.md_ok = 1


@njit(cache=True)
def discount_band(r):
    """At a detected contact: keep at most ``md_ncarry`` samples' worth of the band sums."""
    if r.md_n > r.md_ncarry:
        r.md_n = r.md_ncarry


@njit(cache=True)
def _extra_sums(r, p0, p1, p2, y, weight):
    q = p2 * p2
    r.x3 += weight * q * p2
    r.x4 += weight * q * q
    r.qy += weight * q * y
    r.qp0 += weight * q * p0
    r.qp1 += weight * q * p1


@njit(cache=True)
def _sample_sums(r, k, p0, p1, p2, y, weight):
    """Add (weight > 0) or remove (weight < 0) one sample, transient index k, to the sums kept
    beside the window's: the extra ones and, while it is in the fit, the transient term's."""
    _extra_sums(r, p0, p1, p2, y, weight)
    if r.tr_active == 1:
        _tr_add(r, k, p0, p1, p2, y, weight)


@njit(cache=True)
def _row_sums(r, ring, i, k, sign):
    """:func:`_sample_sums` of ring row i, which holds sqrt(w) times the sample (column 3: sqrt(w))."""
    s = ring[i, 3]
    _sample_sums(r, k, ring[i, 0] / s, ring[i, 1] / s, ring[i, 2] / s, ring[i, 4] / s, sign * s * s)


@njit(cache=True)
def _tr_add(r, k, p0, p1, p2, y, weight):
    """Add (weight > 0) or remove (weight < 0) the sample with transient index k to the term's sums."""
    if k < 0 or k >= r.tr_len:
        return
    ak = r.a ** k
    wf = weight * ak
    r.ts += wf
    r.tx += wf * p2
    r.tq += wf * p2 * p2
    r.tv += wf * p1
    r.ta += wf * p0
    r.ty += wf * y
    r.tg += wf * ak


@njit(cache=True)
def _tr_zero(r):
    r.ts = r.tx = r.tq = r.tv = r.ta = r.ty = r.tg = 0.0


@njit(cache=True)
def _onset_samples(r, ring):
    """How many of the window's newest samples already touch: those since the filtered force
    last was below ``onset_nm`` (the detector's threshold is crossed some ms after the onset)."""
    if r.onset_nm <= 0.0:
        return 0
    n = r.n_window
    k = 0
    while k < r.count:
        i = r.idx - 1 - k
        if i < 0:
            i += n
        if not (ring[i, 4] > r.onset_nm * ring[i, 3]):  # the force, unscaled
            break
        k += 1
    return k


@njit(cache=True)
def _keep_newest(r, ring, keep):
    """Restart the window with its ``keep`` newest samples, moved to ring rows 0..keep-1."""
    n = r.n_window
    start = r.idx - keep
    if start >= 0:
        for i in range(keep):  # ascending: the destination is below the source
            for c in range(5):
                ring[i, c] = ring[start + i, c]
    else:
        tail = -start  # samples at the ring's end, n - tail .. n - 1; then 0 .. idx - 1
        for i in range(r.idx - 1, -1, -1):  # descending: the destination is above the source
            for c in range(5):
                ring[tail + i, c] = ring[i, c]
        for i in range(tail):
            for c in range(5):
                ring[i, c] = ring[n - tail + i, c]
    r.count = keep
    r.idx = keep if keep < n else 0


@njit(cache=True)
def _restart(r, ring, normal, rhs, keep):
    """Restart the window with its ``keep`` newest samples."""
    _keep_newest(r, ring, keep)
    r.since_refresh = 0
    refresh_sums(ring, keep, normal, rhs)
    r.x3 = r.x4 = r.qy = r.qp0 = r.qp1 = 0.0
    _tr_zero(r)
    r.tr_active = r.tr_on
    r.tr_next = keep  # the kept samples are k = 0 .. keep - 1 of the new transient
    for i in range(keep):
        _row_sums(r, ring, i, i, 1.0)
    r.restarts += 1
    r.restarted = 1


@njit(cache=True)
def _refresh_live(r, ring, normal, rhs):
    """Exact sums over the window's samples, ring rows idx - count .. idx - 1 (cyclic)."""
    n = r.n_window
    normal[:, :] = 0.0
    rhs[:] = 0.0
    r.x3 = r.x4 = r.qy = r.qp0 = r.qp1 = 0.0
    _tr_zero(r)
    for k in range(r.count):
        i = r.idx - r.count + k
        if i < 0:
            i += n
        for a in range(4):
            pa = ring[i, a]
            rhs[a] += pa * ring[i, 4]
            for b in range(4):
                normal[a, b] += pa * ring[i, b]
        _row_sums(r, ring, i, r.tr_next - r.count + k, 1.0)


@njit(cache=True)
def edge_timed_position(r, x):
    """The finger's position from an encoder reading x (a multiple of the step): at the tick the
    reading changes, the finger is at the boundary it crossed (the new reading moving up, the old
    one moving down); between changes it moves on at the last edge-to-edge velocity, kept inside
    the reading's cell [x, x + step]. The velocity is used only while the motion is regular: the
    last two intervals between edges in one direction within a factor of 2 of each other, and no
    longer after the last edge than the last interval. After a reversal, in stick-slip (a burst
    across a cell, then a stop: the stiff samples under force control) or once the next edge is
    late (the finger slowed: an impact), the estimate holds at the crossed boundary instead of
    running on to the next one.
    On a regular slow ramp it is two orders of magnitude closer to the finger than the reading,
    on a slow wobbling press about 1.4 times (tests/test_estimation_edge_timing.py)."""
    if r.er_started == 0:
        r.er_started = 1
        r.er_last = x
        r.er_edge = x
        r.er_k = 0
        r.er_tick = 0
        r.er_dir = 0
        r.er_v = 0.0
    else:
        r.er_k += 1
    if x != r.er_last:
        d = 1 if x > r.er_last else -1
        b = x if d > 0 else r.er_last
        span = r.er_k - r.er_tick
        if d == r.er_dir and r.er_span > 0 and 2 * span >= r.er_span and span <= 2 * r.er_span:
            r.er_v = (b - r.er_edge) * r.inv_period / span
        else:
            r.er_v = 0.0
        r.er_span = span if d == r.er_dir else 0
        r.er_edge = b
        r.er_tick = r.er_k
        r.er_dir = d
        r.er_last = x
    if r.er_v != 0.0 and r.er_k - r.er_tick > r.er_span:
        # no edge within the last interval: the motion has slowed (an impact, a stop), so the
        # finger is not where the last velocity would put it; hold at the boundary it crossed
        return r.er_edge
    xr = r.er_edge + r.er_v * (r.er_k - r.er_tick) / r.inv_period
    if xr < x:
        return x
    if xr > x + r.enc_step:
        return x + r.enc_step
    return xr


@njit(cache=True)
def edge_timed_series(rec, readings, out):
    """:func:`edge_timed_position` over a whole series of readings into ``out`` (offline use:
    studies and tests), on the estimator record ``rec`` (a one-row array)."""
    for i in range(readings.shape[0]):
        out[i] = edge_timed_position(rec[0], readings[i])


@njit(cache=True)
def _step_reference(r):
    r.st_m = r.m
    r.st_d = r.d
    r.st_k = r.k
    r.st_h = r.h


@njit(cache=True)
def _step_sign(r, y, p0, p1, p2):
    """+1 / -1 where the sample leaves the reference fit's prediction by more than the band, else 0."""
    res = y - (r.st_m * p0 + r.st_d * p1 + r.st_k * p2 + r.st_h)
    band = r.step_nm + r.step_rel * abs(y)
    return 1 if res > band else (-1 if res < -band else 0)


@njit(cache=True)
def contact_step(r, ring, normal, rhs, work, p0, p1, p2, y, force_nm, position_rad, rfob_coulomb_nm):
    """The ``contact`` method, one filtered sample; returns the status (impedance's codes)."""
    r.restarted = 0
    # The RFOB differentiates a pseudo-differentiated velocity (s Q x), so its output is not
    # Q f but Q f + J s^2 Q x (1 - Q): after the estimator's own Q, J (1 - Q) x''_f. At an impact
    # (jerk ~3e5 rad/s^3) that is 5% of the force; M, fixed here, cannot absorb it. Subtract it.
    r.zq = r.a * r.zq + (1.0 - r.a) * p0
    y = y - r.rfob_j * (p0 - r.zq)
    # The RFOB subtracts Coulomb friction on its pseudo-differentiated velocity, which lags the
    # finger by 1/g: where the finger stops and turns, the sign is wrong for a few ms, a pulse of
    # 2 Fc that the window fits as damping (hil.experiments.error_budget). Put that term back and
    # subtract the same law on the window's x'_f of the reading instead, whose sign switches in
    # step with the filtered force's.
    if r.rfob_fc > 0.0:
        # the RFOB's own term (hil.control.observers), through its Q and then the estimator's
        a = r.a
        r.cq1 = a * r.cq1 + (1.0 - a) * rfob_coulomb_nm
        r.cq2 = a * r.cq2 + (1.0 - a) * r.cq1
        y = y + r.cq2 - coulomb_nm(p1, r.rfob_fc, r.rfob_w)
    if r.enc_step > 0.0:
        # the regressors from the edge-timed position: the encoder's steps in x'_f and x_f dilute
        # D toward zero and bias K (errors in the variables). The corrections above stay on the
        # reading: they undo what the RFOB computed from it.
        r.z1, r.z2, p0, p1, p2 = cascade_step(r.a, r.g, edge_timed_position(r, position_rad), r.z1, r.z2)
    r.x_tangent = p2  # K is the tangent here: the stages below would put it 1/g later each
    if r.xq_stages > 0:
        # further Q stages on the force and the regressors alike (the linear model holds for the
        # filtered signals): they average the edge-timed velocity's tick-quantized edges, which
        # otherwise dilute D and bias K (docs/excitation.md, "Other draws"); not the default
        a = r.a
        b = 1.0 - a
        for stage in range(r.xq_stages):
            q = r.xq[stage]
            q[0] = a * q[0] + b * y
            q[1] = a * q[1] + b * p0
            q[2] = a * q[2] + b * p1
            q[3] = a * q[3] + b * p2
            y, p0, p1, p2 = q[0], q[1], q[2], q[3]
    if detect_contact(r, force_nm):
        _restart(r, ring, normal, rhs, _onset_samples(r, ring) if r.in_contact == 1 else 0)
        r.step_run = 0
        if r.in_contact == 1:
            discount_band(r)
    elif r.step_ticks > 0 and r.in_contact == 1 and r.have_estimate == 1 and r.count >= r.step_min:
        # the object changed inside the grasp (a layer's end): the newest samples keep leaving the
        # last fit's prediction on one side; restart with them. A run is tested against the fit
        # as it was before the run's first sample: the window's own fit takes the new samples in
        # and, with a free curvature, bends toward them within the run (item 9, docs/control.md)
        if r.step_run == 0:
            _step_reference(r)
        sign = _step_sign(r, y, p0, p1, p2)
        if r.step_run > 0 and sign != r.step_sign:  # the run ends: test this sample as a new one
            r.step_run = 0
            _step_reference(r)
            sign = _step_sign(r, y, p0, p1, p2)
        r.step_sign = sign
        if sign != 0:
            r.step_run += 1
            if r.step_run >= r.step_ticks:
                _restart(r, ring, normal, rhs, min(r.step_run - 1, r.count))
                r.step_run = 0
                r.steps += 1
    if r.separate_md == 1:
        band_update(r, p0, p1, p2, y)
    if r.count >= r.n_window:  # the sample leaving the window leaves the extra sums too
        k = r.tr_next - r.n_window
        if r.tr_active == 1 and k >= r.tr_drop:  # what is left of the transient is below 0.1% of its start
            r.tr_active = 0
            _tr_zero(r)
        _row_sums(r, ring, r.idx, k, -1.0)
    # weighted least squares: where |x'_f| is too small for its sign to be known, the Coulomb
    # term (a step of 2 Fc between the signs) may be wrong by up to Fc; such samples weigh as a
    # force noise of that size against the floor (hil.experiments.error_budget)
    w = 1.0
    if r.doubt_v > 0.0:
        u = r.rfob_fc * (1.0 - math.tanh(abs(p1) / r.doubt_v))
        w = r.noise2 / (r.noise2 + u * u)
    _sample_sums(r, r.tr_next, p0, p1, p2, y, w)
    r.tr_next += 1
    sw = math.sqrt(w)
    window_add_scaled(r, ring, normal, rhs, sw * p0, sw * p1, sw * p2, sw, sw * y)
    if r.since_refresh == 0:  # window_add recomputed its sums: redo them, and the extra ones, exactly
        _refresh_live(r, ring, normal, rhs)
    if r.count < r.min_samples:
        r.status = STATUS_WARMING_UP
        return r.status
    # M from the excitation band where it has it, else none; D's prior likewise
    m = 0.0
    d = 0.0
    d_weight2 = r.d_ridge2
    if r.separate_md == 1 and r.in_contact == 1 and r.md_ok == 1:
        m = r.md_m
        d = r.md_d
        d_weight2 = 1.0  # the band's D weighs as a 1 rad/s spread of x': it dominates the window's
    return _solve_tangent(r, normal, rhs, work, m, d, r.x_tangent, d_weight2)


@njit(cache=True)
def curvature_prior4(r):
    """quad_ridge_rad^4 as this sample's solve weighs it (times s0): faded to the weight of
    ``quad_fade`` samples, k = ``tr_next`` since the restart (item 9)."""
    q4 = r.quad_ridge4
    if r.quad_fade > 0.0:
        q4 *= r.quad_fade / (r.quad_fade + r.tr_next)
    return q4


@njit(cache=True)
def _solve_tangent(r, normal, rhs, work, m, d0, x0, d_weight2):
    """D, K (tangent at x0), C, H of the window with M given: the centred quadratic fit with
    priors D = d0 and C = 0 (ridge). Scratch: rows 5-9 of ``work``."""
    s0 = normal[3, 3]
    s1 = normal[2, 3]
    s2 = normal[2, 2]
    s3 = r.x3
    s4 = r.x4
    y0 = rhs[3] - m * normal[0, 3]
    y1 = rhs[2] - m * normal[0, 2]
    y2 = r.qy - m * r.qp0
    c = -x0
    u1 = s1 + c * s0
    u2 = s2 + c * (2.0 * s1 + c * s0)
    u3 = s3 + c * (3.0 * s2 + c * (3.0 * s1 + c * s0))
    u4 = s4 + c * (4.0 * s3 + c * (6.0 * s2 + c * (4.0 * s1 + c * s0)))
    a = work[5:9, 0:4]
    b = work[9, 0:4]
    lam_d = s0 * d_weight2
    a[0, 0] = normal[1, 1] + lam_d
    a[0, 1] = normal[1, 2] + c * normal[1, 3]
    a[0, 2] = r.qp1 + c * (2.0 * normal[1, 2] + c * normal[1, 3])
    a[0, 3] = normal[1, 3]
    a[1, 1] = u2
    a[1, 2] = u3
    a[1, 3] = u1
    a[2, 2] = u4 + s0 * curvature_prior4(r)
    a[2, 3] = u2
    a[3, 3] = s0
    b[0] = rhs[1] - m * normal[0, 1] + lam_d * d0
    b[1] = y1 + c * y0
    b[2] = y2 + c * (2.0 * y1 + c * y0)
    b[3] = y0
    if r.tr_active == 1 and r.tg > 0.0:
        # the transient term's coefficient eliminated (Schur complement): a - q q' / tg,
        # b - q ty / tg, with q its cross sums with D, K, C, H (u = x + c) and ty its rhs
        q0 = r.tv
        q1 = r.tx + c * r.ts
        q2 = r.tq + c * (2.0 * r.tx + c * r.ts)
        q3 = r.ts
        ty = r.ty - m * r.ta
        inv = 1.0 / r.tg
        a[0, 0] -= q0 * q0 * inv
        a[0, 1] -= q0 * q1 * inv
        a[0, 2] -= q0 * q2 * inv
        a[0, 3] -= q0 * q3 * inv
        a[1, 1] -= q1 * q1 * inv
        a[1, 2] -= q1 * q2 * inv
        a[1, 3] -= q1 * q3 * inv
        a[2, 2] -= q2 * q2 * inv
        a[2, 3] -= q2 * q3 * inv
        a[3, 3] -= q3 * q3 * inv
        b[0] -= q0 * ty * inv
        b[1] -= q1 * ty * inv
        b[2] -= q2 * ty * inv
        b[3] -= q3 * ty * inv
    for i in range(4):
        for j in range(i):
            a[i, j] = a[j, i]
    out = work[4]
    if not solve_scaled_cholesky(a, b, work, r.min_pivot, out):
        r.status = STATUS_ILL_CONDITIONED  # keep the last estimate
        return r.status
    d = out[0]
    k = out[1]
    h = out[3] - k * x0
    if not (math.isfinite(k) and math.isfinite(h) and math.isfinite(d)):
        r.status = STATUS_NONFINITE_RESULT
        return r.status
    r.m = m
    r.d = d
    r.k = k
    r.h = h
    r.have_estimate = 1
    r.status = STATUS_OK
    return r.status
