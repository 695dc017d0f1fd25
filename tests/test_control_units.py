"""Unit tests of the control pieces: filters, observers, estimator, alpha, law."""

import math

import numpy as np
import pytest

from hil.adaptation.alpha import FALLBACK_CLAMPED, FALLBACK_NONE, FALLBACK_SMALL_DEN, FALLBACK_WARMUP, AlphaBlender
from hil.control.filters import LowPass, PseudoDifferentiator
from hil.control.law import force_reference_nm
from hil.control.observers import Observer, make_observer
from hil.estimation.impedance import (
    STATUS_ILL_CONDITIONED,
    STATUS_NONFINITE_INPUT,
    STATUS_OK,
    STATUS_WARMING_UP,
    ImpedanceEstimator,
)


@pytest.mark.parametrize("rate_hz", [1000, 10000])
def test_lowpass_gain_at_cutoff_is_minus_3db(rate_hz):
    period = 1.0 / rate_hz
    f_c = 50.0
    lp = LowPass.from_hz(f_c, period)
    t = np.arange(int(2.0 * rate_hz)) * period
    y = np.array([lp.step(math.sin(2 * math.pi * f_c * tk)) for tk in t])
    amp = np.max(np.abs(y[len(y) // 2 :]))
    assert amp == pytest.approx(1 / math.sqrt(2), rel=0.03)


def test_pseudodifferentiator_tracks_slow_ramp_and_sine():
    period = 1e-4
    d = PseudoDifferentiator(800.0, period)
    out = [d.step(3.0 * k * period) for k in range(2000)]
    assert out[-1] == pytest.approx(3.0, rel=1e-6)
    d = PseudoDifferentiator(800.0, period)
    g = 800.0
    w = 2 * math.pi * 20.0  # a sine: gain 1/sqrt(1+(w/g)^2), lag atan(w/g), as s g/(s+g) says
    ys = np.array([d.step(math.sin(w * k * period)) for k in range(20000)])
    t = np.arange(20000) * period
    expected = w / math.sqrt(1 + (w / g) ** 2) * np.cos(w * t - math.atan(w / g))
    np.testing.assert_allclose(ys[10000:], expected[10000:], atol=0.01 * w)


def test_dob_rejects_a_load_step_under_position_control():
    """Position control (eq. 2) holding x = 0 against a 4 mNm load step: the DOB estimate
    converges to the load and the position returns to the set point."""
    jn, g, period = 1.3589e-5, 800.0, 1e-4
    dob = Observer(make_observer(jn, g, period))
    vel = PseudoDifferentiator(g, period)
    err = PseudoDifferentiator(g, period)
    x = v = 0.0
    load = 0.004
    tau = est = 0.0
    peak_error = 0.0
    for k in range(8000):
        v_meas = vel.step(x)
        est = dob.step(tau, v_meas)
        e = 0.0 - x
        tau = force_reference_nm(1.0, 0.0, jn, 22500.0, 300.0, 1.0, e, err.step(e), 0.0, 0.0, est)
        f_load = load if k >= 1000 else 0.0
        v += (tau - f_load) / jn * period
        x += v * period
        peak_error = max(peak_error, abs(x))
    assert est == pytest.approx(load, rel=0.005)
    assert abs(x) < 1e-5
    assert peak_error > 1e-4  # the step did disturb it: the test is not vacuous


def test_rfob_subtracts_friction_and_inertia_model():
    jn, dj, g, period = 1.0e-5, 2.0e-6, 800.0, 1e-4
    rfob = Observer(
        make_observer(jn + dj, g, period, coulomb_nm=0.003, viscous_nms_per_rad=0.001, smoothing_rad_s=0.01)
    )
    vel = PseudoDifferentiator(g, period)
    x = v = 0.0
    f_obj = 0.02
    tau = 0.05
    est = 0.0
    for _ in range(4000):  # true inertia jn + dj, friction as modelled, object force f_obj
        est = rfob.step(tau, vel.step(x))
        fric = 0.003 * math.tanh(v / 0.01) + 0.001 * v
        v += (tau - f_obj - fric) / (jn + dj) * period
        x += v * period
    assert est == pytest.approx(f_obj, rel=0.02)


def _synthetic_window(m, d, k, h, rate_hz, seconds, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * rate_hz)) / rate_hz
    x = 0.05 + 0.01 * np.sin(2 * np.pi * 3 * t) + sum(
        2e-4 * np.sin(2 * np.pi * f * t + rng.uniform(0, 6)) for f in (50, 60, 70, 80, 90, 100)
    )
    dt = 1 / rate_hz
    v = np.gradient(x, dt)
    a = np.gradient(v, dt)
    f = m * a + d * v + k * x + h
    return x, f


def test_estimator_recovers_linear_impedance_through_rfob_lag():
    """Force seen through the RFOB's Q(s) (first-order lag): K, D, H still recovered."""
    rate = 10000
    m, d, k, h = 2e-6, 0.004, 3.0, 0.05
    x, f = _synthetic_window(m, d, k, h, rate, 0.6)
    q = LowPass(800.0, 1 / rate)
    f_rfob = np.array([q.step(fi) for fi in f])
    est = ImpedanceEstimator(800.0, 0.1, 1 / rate)
    statuses = [est.step(xi, fi) for xi, fi in zip(x, f_rfob, strict=True)]
    assert statuses[500] == STATUS_WARMING_UP
    assert statuses[-1] == STATUS_OK
    m_e, d_e, k_e, h_e = est.estimate
    # measured: M +18.9%, D +2.8%, K -3.7e-4 relative, H +4.3e-5 N m (the discrete
    # derivatives of the filter cascade lag the 50-100 Hz content; np.gradient's x', x''
    # too); bounds about 2x of that
    assert m_e == pytest.approx(m, rel=0.4)
    assert d_e == pytest.approx(d, rel=0.06)
    assert k_e == pytest.approx(k, rel=1e-3)
    assert h_e == pytest.approx(h, abs=1e-4)


def test_estimator_without_excitation_keeps_last_estimate_and_says_so():
    rate = 2000
    est = ImpedanceEstimator(800.0, 0.1, 1 / rate)
    x, f = _synthetic_window(0.0, 0.002, 2.0, 0.0, rate, 0.3)
    for xi, fi in zip(x, f, strict=True):
        est.step(xi, fi)
    good = est.estimate
    assert est.status == STATUS_OK
    assert all(math.isfinite(v) for v in good)
    # constant position: once the window holds no motion, the x column is collinear with
    # the constant H column and the estimate must freeze instead of going wild
    statuses = [est.step(0.05, 0.1) for _ in range(400)]
    assert statuses[-1] == STATUS_ILL_CONDITIONED
    first_bad = statuses.index(STATUS_ILL_CONDITIONED)
    frozen = est.estimate
    for _ in range(100):
        assert est.step(0.05, 0.1) == STATUS_ILL_CONDITIONED
    assert first_bad < 400
    assert est.estimate == frozen
    assert "kept last estimate" in est.status_text


def test_estimator_ignores_nonfinite_samples():
    rate = 2000
    est = ImpedanceEstimator(800.0, 0.1, 1 / rate)
    x, f = _synthetic_window(0.0, 0.002, 2.0, 0.0, rate, 0.3)
    for xi, fi in zip(x, f, strict=True):
        est.step(xi, fi)
    before = est.estimate
    assert est.step(float("nan"), 0.1) == STATUS_NONFINITE_INPUT
    assert est.step(0.05, float("inf")) == STATUS_NONFINITE_INPUT
    assert est.estimate == before
    assert est.buf.rec[0]["n_rejected"] == 2
    assert all(math.isfinite(v) for v in est.estimate)


def test_estimator_running_sums_do_not_drift_over_long_runs():
    """After many window refreshes the incremental sums equal a fresh recomputation."""
    rate = 10000
    est = ImpedanceEstimator(800.0, 0.1, 1 / rate)
    x, f = _synthetic_window(1e-6, 0.003, 4.0, 0.02, rate, 3.0)
    for xi, fi in zip(x, f, strict=True):
        est.step(xi, fi)
    ring = est.buf.ring
    phi, y = ring[:, :4], ring[:, 4]
    np.testing.assert_allclose(np.triu(est.buf.normal), np.triu(phi.T @ phi), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(est.buf.rhs, phi.T @ y, rtol=1e-9, atol=1e-12)


def test_alpha_matches_closed_form_and_fallbacks():
    ab = AlphaBlender(den_min=0.001)
    # warm-up: alpha_A = 1
    assert ab.step(False, 0, 0, 2.0, 0, 0.1, 0, 0, 0.2, 0.1, 0, 0, 0.5) == 1.0
    assert ab.rec[0]["fallback"] == FALLBACK_WARMUP
    # position demonstrations x_A = x_B = 0.1: alpha = (k_C x - f_B)/(f_A - f_B) (eq. 21)
    k_a, k_b, k_c, x = 1.0, 5.0, 2.0, 0.1
    alpha = ab.step(True, 0.0, 0.0, k_c, 0.0, x, 0, 0, k_a * x, x, 0, 0, k_b * x)
    assert alpha == pytest.approx((k_c - k_b) / (k_a - k_b))
    assert ab.rec[0]["fallback"] == FALLBACK_NONE
    blended_force = alpha * k_a * x + (1 - alpha) * k_b * x
    assert blended_force == pytest.approx(k_c * x)
    # identical demonstrations: den = 0 -> alpha_A = 1
    assert ab.step(True, 0, 0, k_c, 0, x, 0, 0, 0.3, x, 0, 0, 0.3) == 1.0
    assert ab.rec[0]["fallback"] == FALLBACK_SMALL_DEN
    # a far extrapolation is clamped
    assert ab.step(True, 0, 0, 1000.0, 0, x, 0, 0, 0.1, x, 0, 0, 0.1 + 0.002) == -10.0
    assert ab.rec[0]["fallback"] == FALLBACK_CLAMPED


def test_law_weights_give_eqs_2_3_and_5():
    jn, kp, kv, kf = 1.3589e-5, 22500.0, 300.0, 1.0
    e, ed, fc, ff, fd = 0.01, 0.2, 0.5, 0.3, 0.05
    pos = force_reference_nm(1.0, 0.0, jn, kp, kv, kf, e, ed, fc, ff, fd)
    frc = force_reference_nm(0.0, 1.0, jn, kp, kv, kf, e, ed, fc, ff, fd)
    hyb = force_reference_nm(0.5, 0.5, jn, kp, kv, kf, e, ed, fc, ff, fd)
    assert pos == pytest.approx(jn * (kp * e + kv * ed) + fd)
    assert frc == pytest.approx(kf * (fc - ff) + fd)
    assert hyb == pytest.approx(jn * (kp * e + kv * ed) / 2 + kf * (fc - ff) / 2 + fd)
