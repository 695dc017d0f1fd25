"""The method's pieces against the paper's equations, expected values computed here.

alpha (eqs. 10-18) is checked by solving the paper's two conditions, eq. (14) and
eq. (15) with eqs. (10)-(13) substituted, as a 2x2 linear system with numpy; the
excitation (eqs. 8-9) against the window mean and the six sines written out; the
estimator (eq. 7) on an analytic trajectory, stopped mid-window and off the exact
recompute that bounds round-off drift.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.adaptation.alpha import FALLBACK_CLAMPED, FALLBACK_NONE, FALLBACK_SMALL_DEN, FALLBACK_WARMUP, AlphaBlender
from hil.control.excitation import ExcitationBuffers, excitation_step
from hil.control.filters import LowPass
from hil.estimation.impedance import STATUS_OK, ImpedanceEstimator

# ----------------------------------------------------------------------- alpha


def _alpha_by_solving(m, d, k, h, a, b):
    """alpha_A, alpha_B from eq. (14) and eq. (15) with eqs. (10)-(13): a 2x2 solve.

    ``a`` and ``b`` are (x, x', x'', f) of demonstrations A and B. Eq. (15) on the blend,
    sum_i alpha_i (f_i - m x''_i - d x'_i - k x_i) = H, is linear in the alphas.
    """
    row = [fi - m * ai - d * vi - k * xi for xi, vi, ai, fi in (a, b)]
    sol = np.linalg.solve(np.array([[1.0, 1.0], row]), np.array([1.0, h]))
    return float(sol[0]), float(sol[1])


def _step(ab, m, d, k, h, a, b, have=True):
    (xa, va, aa, fa), (xb, vb, bb, fb) = a, b
    return ab.step(have, m, d, k, h, xa, va, aa, fa, xb, vb, bb, fb)


def _cases(seed=11, n=400):
    """Random nonzero m, d, k, H and demonstrations with nonzero velocities and accelerations."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        m = rng.uniform(1e-6, 5e-5)
        d = rng.uniform(1e-3, 0.05)
        k = rng.uniform(0.5, 20.0)
        h = rng.uniform(-0.1, 0.1)
        a = (rng.uniform(0.02, 0.4), rng.uniform(-2, 2), rng.uniform(-400, 400), rng.uniform(0, 2))
        b = (rng.uniform(0.02, 0.4), rng.uniform(-2, 2), rng.uniform(-400, 400), rng.uniform(0, 2))
        yield m, d, k, h, a, b


def test_alpha_solves_eqs_14_and_15_with_nonzero_m_d_velocities_and_accelerations():
    ab = AlphaBlender(den_min=0.001, alpha_min=-10.0, alpha_max=11.0)
    n_pos = n_neg = 0
    for m, d, k, h, a, b in _cases():
        alpha_a, alpha_b = _alpha_by_solving(m, d, k, h, a, b)
        if not (-10.0 < alpha_a < 11.0):
            continue
        got = _step(ab, m, d, k, h, a, b)
        den = float(ab.rec[0]["den"])
        if abs(den) < 0.01:
            continue  # near-singular draws: the 2x2 solve itself loses digits
        assert ab.rec[0]["fallback"] == FALLBACK_NONE
        assert got == pytest.approx(alpha_a, rel=1e-9, abs=1e-12)
        assert 1.0 - got == pytest.approx(alpha_b, rel=1e-9, abs=1e-12)  # eq. (14)
        # the blended command satisfies the object's impedance, eq. (15)
        blend = [got * ai + (1 - got) * bi for ai, bi in zip(a, b, strict=True)]
        x, v, acc, f = blend
        assert f == pytest.approx(m * acc + d * v + k * x + h, rel=1e-9, abs=1e-12)
        n_pos += den > 0
        n_neg += den < 0
    assert n_pos > 50 and n_neg > 50  # both signs of den were exercised


def test_alpha_den_is_eq_18():
    ab = AlphaBlender()
    m, d, k, h = 2e-5, 0.01, 4.0, 0.02
    a = (0.10, 0.5, 120.0, 0.30)
    b = (0.15, -0.8, -60.0, 0.90)
    _step(ab, m, d, k, h, a, b)
    expected = a[3] - b[3] + k * (b[0] - a[0]) + d * (b[1] - a[1]) + m * (b[2] - a[2])
    assert float(ab.rec[0]["den"]) == pytest.approx(expected, rel=1e-12)


def test_alpha_with_a_negative_den_is_the_solution_not_a_fallback():
    """den < 0 with |den| > den_min is a valid weight; "den sufficiently small" means |den|."""
    ab = AlphaBlender(den_min=0.001)
    m, d, k, h = 1e-5, 0.004, 2.0, 0.01
    a = (0.10, 0.2, 50.0, 0.10)  # f_A < f_B: den negative
    b = (0.12, 0.1, -30.0, 0.40)
    got = _step(ab, m, d, k, h, a, b)
    den = float(ab.rec[0]["den"])
    assert den < -0.1
    assert ab.rec[0]["fallback"] == FALLBACK_NONE
    assert got == pytest.approx(_alpha_by_solving(m, d, k, h, a, b)[0], rel=1e-12)


@pytest.mark.parametrize("den_sign", [1.0, -1.0])
def test_alpha_small_den_of_either_sign_falls_back_to_a(den_sign):
    ab = AlphaBlender(den_min=0.001)
    a = (0.1, 0.0, 0.0, 0.3)
    b = (0.1, 0.0, 0.0, 0.3 - den_sign * 0.0009)  # |den| = 0.0009 < den_min
    assert _step(ab, 0.0, 0.0, 2.0, 0.0, a, b) == 1.0
    assert ab.rec[0]["fallback"] == FALLBACK_SMALL_DEN
    assert float(ab.rec[0]["den"]) == pytest.approx(den_sign * 0.0009)
    b = (0.1, 0.0, 0.0, 0.3 - den_sign * 0.0011)  # just above: solved
    assert ab.rec[0]["n_small_den"] == 1
    _step(ab, 0.0, 0.0, 2.0, 0.0, a, b)
    assert ab.rec[0]["fallback"] in (FALLBACK_NONE, FALLBACK_CLAMPED)


def test_alpha_upper_and_lower_clamps():
    ab = AlphaBlender(den_min=0.001, alpha_min=-2.0, alpha_max=3.0)
    m, d, k, h = 1e-5, 0.004, 2.0, 0.0
    a = (0.1, 0.3, 40.0, 0.20)
    b = (0.1, 0.3, 40.0, 0.25)  # den = -0.05
    for target_f, expect_clamp in ((0.55, -2.0), (0.0, 3.0), (0.22, None)):
        h = target_f - (m * 40.0 + d * 0.3 + k * 0.1)  # object C's force at this motion
        want, _ = _alpha_by_solving(m, d, k, h, a, b)
        got = _step(ab, m, d, k, h, a, b)
        if expect_clamp is None:
            assert ab.rec[0]["fallback"] == FALLBACK_NONE
            assert got == pytest.approx(want, rel=1e-12)
        else:
            assert (want < -2.0) if expect_clamp < 0 else (want > 3.0)
            assert got == expect_clamp
            assert ab.rec[0]["fallback"] == FALLBACK_CLAMPED


def test_alpha_warmup_is_a_whatever_the_inputs():
    ab = AlphaBlender()
    assert _step(ab, 1e-5, 0.01, 3.0, 0.05, (0.1, 1, 2, 0.3), (0.2, 1, 2, 0.9), have=False) == 1.0
    assert ab.rec[0]["fallback"] == FALLBACK_WARMUP


# ------------------------------------------------------------------ excitation

FREQS_HZ = [50.0, 60.0, 70.0, 80.0, 90.0, 100.0]  # eq. (9)


def _excitation(rate_hz, scale=0.5, window_s=0.01, enabled=True):
    return ExcitationBuffers(FREQS_HZ, scale, window_s, 1.0 / rate_hz, enabled)


def test_excitation_is_the_window_mean_of_the_dob_times_six_sines():
    rate, scale, window_s = 2000.0, 0.5, 0.01  # N = 20 samples
    ex = _excitation(rate, scale, window_s)
    n = 20
    rng = np.random.default_rng(4)
    dob = 0.2 + 0.05 * rng.standard_normal(137) + np.linspace(0, 0.3, 137)
    for tick, f_dis in enumerate(dob):
        got = excitation_step(ex.rec, ex.ring, ex.omega_rad_s, tick, f_dis)
        window = dob[max(0, tick - n + 1): tick + 1]
        amp = scale * window.sum() / n  # eq. (8): (1/N) sum over the last N; zeros before
        t = tick / rate
        sines = sum(math.sin(2 * math.pi * f * t) for f in FREQS_HZ)
        assert float(ex.rec[0]["amplitude_nm"]) == pytest.approx(amp, rel=1e-12)
        assert got == pytest.approx(amp * sines, rel=1e-9, abs=1e-15)


def test_excitation_spectrum_is_six_lines_50_to_100_hz_with_sine_phase():
    rate = 10000.0
    ex = _excitation(rate, scale=1.0, window_s=0.01)
    ticks = np.arange(10100)
    out = np.array([excitation_step(ex.rec, ex.ring, ex.omega_rad_s, int(k), 0.1) for k in ticks])
    steady = out[100:]  # window full: amplitude 0.1
    assert out[0] == 0.0  # all sines start at zero phase at t = 0
    spec = np.abs(np.fft.rfft(steady)) / 5000  # 1 s after the 10 ms fill: 1 Hz bins
    peaks = sorted(np.argsort(spec)[-6:])
    assert peaks == [50, 60, 70, 80, 90, 100]
    np.testing.assert_allclose(spec[peaks], 0.1, rtol=1e-9)  # each line the window mean
    assert np.max(np.delete(spec, peaks)) < 1e-9
    # phase and frequency, sample by sample: the six sines of eq. (9) at t = tick / rate
    t = ticks / rate
    expected = 0.1 * sum(np.sin(2 * np.pi * f * t) for f in FREQS_HZ)
    np.testing.assert_allclose(steady, expected[100:], rtol=1e-9, atol=1e-13)


def test_excitation_disabled_is_zero_but_still_tracks_the_window():
    ex = _excitation(2000.0, enabled=False)
    outs = [excitation_step(ex.rec, ex.ring, ex.omega_rad_s, k, 0.3) for k in range(50)]
    assert outs == [0.0] * 50
    assert float(ex.rec[0]["sum_nm"]) == pytest.approx(0.3 * 20)


# ------------------------------------------------------------------- estimator


def _analytic_motion(rate_hz, n):
    """x(t) a slow sine plus the 50-100 Hz multisine; v, a exact derivatives."""
    t = np.arange(n) / rate_hz
    comps = [(0.05, 0.0, 0.0), (0.01, 3.0, 0.0)] + [
        (2e-4, f, 0.7 * i) for i, f in enumerate(FREQS_HZ)]
    x = np.zeros(n)
    v = np.zeros(n)
    a = np.zeros(n)
    for amp, f, ph in comps:
        w = 2 * np.pi * f
        x += amp * np.cos(w * t + ph)
        v += -amp * w * np.sin(w * t + ph)
        a += -amp * w * w * np.cos(w * t + ph)
    return x, v, a


M_TRUE, D_TRUE, K_TRUE, H_TRUE = 3e-6, 0.006, 4.0, 0.03


def _run_estimator(n_samples, rate=10000.0):
    x, v, a = _analytic_motion(rate, n_samples)
    f = M_TRUE * a + D_TRUE * v + K_TRUE * x + H_TRUE
    q = LowPass(800.0, 1 / rate)  # the RFOB's Q(s): the estimator accounts for it
    est = ImpedanceEstimator(800.0, 0.1, 1 / rate)
    for xi, fi in zip(x, f, strict=True):
        est.step(xi, q.step(fi))
    return est


@pytest.mark.parametrize("n_samples", [2500 + 337, 4000 + 999])
def test_estimator_mid_window_off_the_recompute_gives_m_d_k_h(n_samples):
    """Stopped 337 and 999 samples after the last exact recompute (N = 1000): the
    running sums carry that many add/remove updates, and M, D, K, H must still hold."""
    est = _run_estimator(n_samples)
    r = est.buf.rec[0]
    assert r["since_refresh"] == n_samples % 1000 and r["since_refresh"] > 0
    assert est.status == STATUS_OK
    # the incremental sums equal a fresh recomputation of the window
    ring = est.buf.ring
    phi, y = ring[:, :4], ring[:, 4]
    np.testing.assert_allclose(np.triu(est.buf.normal), np.triu(phi.T @ phi), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(est.buf.rhs, phi.T @ y, rtol=1e-9, atol=1e-12)
    m, d, k, h = est.estimate
    # measured at 10 kHz (n = 2837 / 4999 / 3000): M +19.1..19.3%, D +2.73..2.76%,
    # K within 2.5e-4 and H within 1.2e-3 relative. The M and D bias is the discrete
    # cascade's derivatives against a continuous trajectory (half a sample of lag at
    # 100 Hz); the bounds are about 2x of those figures.
    assert m == pytest.approx(M_TRUE, rel=0.4)
    assert d == pytest.approx(D_TRUE, rel=0.06)
    assert k == pytest.approx(K_TRUE, rel=6e-4)
    assert h == pytest.approx(H_TRUE, rel=3e-3)


# ----------------------------------------------------------------------- blend


def test_blended_commands_are_eqs_10_and_13_with_each_ticks_alpha():
    """x_C = alpha_A x_A + alpha_B x_B, f_C = alpha_A f_A + alpha_B f_B, alpha_B = 1 - alpha_A,
    tick by tick, from the demonstrations' own arrays and the alpha the tick logged (the
    paper's rule; the robust rule completes these commands, tests/test_adaptation_robust.py)."""
    from _runtime_helpers import RATE, gains, position_demos

    from hil.control.method import Controller, ControlMode
    from hil.experiments.trial import run_direct
    from hil.sim.inprocess import make_gripper

    demo_a, demo_b = position_demos()
    g = gains()
    g = g.model_copy(update={"adaptation": g.adaptation.model_copy(update={"method": "paper"})})
    ctrl = Controller(g, RATE, ControlMode.ADAPTIVE, demo_a=demo_a, demo_b=demo_b)
    log = run_direct(ctrl, make_gripper("sponges", RATE, seed=0)).log
    alpha = log["alpha_a"]
    assert np.ptp(alpha) > 0.1 and np.mean(np.abs(alpha - 1.0) > 0.05) > 0.5  # a real blend
    x_blend = alpha * demo_a.position_rad + (1 - alpha) * demo_b.position_rad
    f_blend = alpha * demo_a.force_nm + (1 - alpha) * demo_b.force_nm
    # where the paper's alpha jumps (its singularity) the command stage's rate limits (configs/safety.toml)
    # hold the commands back: there a command moves by exactly its limit, elsewhere it is eqs. (10), (13)
    from hil.safety.config import LimitsConfig

    lim = LimitsConfig()
    for name, blend, rate in (("x_cmd_rad", x_blend, lim.position_rate_limit_rad_s),
                              ("f_cmd_nm", f_blend, lim.force_rate_limit_nm_s)):
        step = rate / RATE
        cmd = log[name]
        held = np.zeros(len(cmd), bool)
        held[1:] = np.abs(blend[1:] - cmd[:-1]) > step * (1 + 1e-9)
        assert held.mean() < 0.001                        # measured: 4 / 6 of 20000 ticks
        np.testing.assert_allclose(np.abs(np.diff(cmd))[held[1:]], step, rtol=1e-9)
        np.testing.assert_allclose(cmd[~held], blend[~held], rtol=1e-12, atol=1e-15)


def test_excitation_is_what_identifies_the_damping():
    """Pattern 1 of the position experiment (A balloons, B hard springs, C sponges), 2 kHz,
    10 s, with the default scale and with none: D needs the multisine, K does not
    (docs/excitation.md; that study's 10 kHz figures are 126% and 28%)."""
    from hil.control.commands import paper_position_command
    from hil.control.config import load_gains
    from hil.control.method import Controller, ControlMode
    from hil.experiments.trial import run_direct
    from hil.sim.plant import SimulatedGripper, load_plant_config
    from hil.sim.samples import load_samples

    rate = 2000.0
    base, plant, samples = load_gains(), load_plant_config(), load_samples()
    ref = paper_position_command(rate, 10.0)
    demos = [run_direct(Controller(base, rate, ControlMode.POSITION, position_cmd_rad=ref),
                        SimulatedGripper(plant, samples[n], 1 / rate, seed=i + 1)).demonstration("position")
             for i, n in enumerate(("balloons", "hard_springs"))]
    # the damping the RFOB sees: the sample's plus the viscous friction its model lacks
    d_true = (samples["sponges"].damping_nms_per_rad + plant.plant.viscous_friction_nms_per_rad
              - base.observer.rfob_viscous_friction_nms_per_rad)
    errors = {}
    for scale in (0.0, base.excitation.scale):
        gains = base.model_copy(update={"excitation": base.excitation.model_copy(update={"scale": scale})})
        log = run_direct(Controller(gains, rate, ControlMode.ADAPTIVE, demo_a=demos[0], demo_b=demos[1]),
                         SimulatedGripper(plant, samples["sponges"], 1 / rate, seed=7)).log
        settled = (log["t_s"] > 0.5) & (log["t_s"] < 9.5) & (log["est_ok"] > 0)
        kt = log["true_stiffness_nm_per_rad"][settled]
        errors[scale] = (float(np.median(np.abs(log["est_d"][settled] - d_true)) / d_true),
                         float(np.median(np.abs(log["est_k"][settled] - kt) / kt)),
                         float(np.sqrt(np.mean(log["noise_nm"] ** 2))))
    (d_off, k_off, noise_off), (d_on, k_on, noise_on) = errors[0.0], errors[base.excitation.scale]
    # measured: D error 121% without the excitation, 30% with it; K 4.0% / 3.7%;
    # multisine RMS 0 / 4.1 mN m. Bounds about 2x of those.
    assert noise_off == 0.0 and 0.002 < noise_on < 0.008
    assert d_off > 0.6 and d_on < 0.6 and d_on < 0.5 * d_off
    assert k_off < 0.08 and k_on < 0.08
