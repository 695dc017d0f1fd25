"""The contact method's curvature prior (docs/control.md item 9): it weighs as a fixed number of
samples (``quad_ridge_fade_s``) once the window is longer, not as the whole window; and where
the D error of the estimator study's samples comes from (hil.experiments.identifiability,
docs/excitation.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.control.config import load_gains, with_estimator
from hil.errors import UsageError
from hil.estimation.impedance import ImpedanceEstimator
from hil.experiments.estimator_study import study_samples
from hil.experiments.identifiability import SOURCES, decompose

RATE_HZ = 10_000.0
G_RAD_S = 800.0


def _hardening_closing_k_error(**settings) -> float:
    """A finger closing at 2 rad/s, slowing, onto f = s (e^(b p) - 1), b = 4 /rad, the RFOB
    force the true force through Q(s): the contact estimator's K error against the tangent
    0.2 s after contact."""
    n = int(0.25 * RATE_HZ)
    t = np.arange(n) / RATE_HZ
    p = 0.2 * (1.0 - np.exp(-(t - 0.03) / 0.1))              # 0.17 rad in 0.2 s, from t = 30 ms
    s_nm, b = 0.3, 4.0
    f_true = np.where(p > 0, s_nm * np.expm1(b * np.maximum(p, 0.0)), 0.0)
    a = math.exp(-G_RAD_S / RATE_HZ)
    es = load_gains().estimator.model_copy(update={"method": "contact", **settings})
    est = ImpedanceEstimator(G_RAD_S, es.contact_window_s, 1 / RATE_HZ, 1e-9, "contact", **es.contact_settings())
    ff = 0.0
    for i in range(n):
        ff = a * ff + (1 - a) * f_true[i]
        est.step(p[i], ff)
    tangent = s_nm * b * math.exp(b * p[-1])
    return est.estimate[2] / tangent - 1.0


def test_the_faded_prior_lets_the_window_find_the_tangent_of_a_hardening_closing():
    faded = _hardening_closing_k_error()                          # quad_ridge_fade_s = 0.01 s
    full = _hardening_closing_k_error(quad_ridge_fade_s=0.0)      # the prior weighs as the window
    assert abs(faded) < 0.04 and full < -0.08, (faded, full)      # measured -2.8% and -10.8%
    # (with next to no prior, quad_ridge_rad = 1e-4: -1.0%)
    # a very long fade is the unfaded prior: at k samples its weight is n / (n + k)
    assert _hardening_closing_k_error(quad_ridge_fade_s=100.0) == pytest.approx(full, rel=0.01)


def test_the_fade_setting_is_in_ticks_in_the_record():
    es = load_gains().estimator.model_copy(update={"method": "contact", "quad_ridge_fade_s": 0.01})
    est = ImpedanceEstimator(G_RAD_S, 0.15, 1 / RATE_HZ, 1e-9, "contact", **es.contact_settings())
    assert est.buf.rec[0]["quad_fade"] == pytest.approx(100.0)


@pytest.fixture(scope="module")
def study():
    return {(e, round(s.stiffness_at_ref_nm_per_rad, 2)): (e, s) for e, s in study_samples()}


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_refit_is_the_online_estimate_and_the_prior_not_the_motion_loses_d(study):
    """On a position sample (3.35 N m/rad, b 1.82, d 0.0049) with the plant's true force and angle
    the window finds D within a few percent without the curvature prior, and not with it."""
    e, s = study[("position", 3.35)]
    r = decompose(s, e)
    for q in ("k_error", "d_error"):
        assert r["estimator, prior"][q] == pytest.approx(r["online"][q], abs=1e-9)
    assert abs(r["true both, no prior"]["k_error"]) < 0.01       # measured -0.2%
    assert abs(r["true both, no prior"]["d_error"]) < 0.10       # measured +2%
    assert r["true both, prior"]["d_error"] < -1.0               # measured -155%
    # each source's refit is its own (a refit that reused another's prior weight would not differ)
    assert len({round(r[f"{n}, prior"]["d_error"], 6) for n in SOURCES}) == len(SOURCES)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_k_within_5_percent_on_11_of_the_12_study_samples_and_the_miss_is_the_soft_damped_one(study):
    """The issue-10 study (estimator_study --estimator contact, default column): K within 5% of
    the true tangent 0.2 s after contact on every sample but the soft, heavily damped force
    sample (0.90 N m/rad, d 0.038: +7.9%, the RFOB force's and the encoder's error: with both
    true +1.8%). Without the fade the strongly hardening position sample misses too (-6.4%)."""
    misses = {}
    for key, (e, s) in study.items():
        k_err = decompose(s, e)["online"]["k_error"]
        if abs(k_err) >= 0.05:
            misses[key] = k_err
    assert set(misses) == {("force", 0.9)}, misses
    e, s = study[("position", 1.74)]
    assert abs(decompose(s, e, settings={"quad_ridge_fade_s": 0.0})["online"]["k_error"]) > 0.055


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_soft_damped_miss_needs_both_the_force_and_the_velocity(study):
    """The K miss of the soft, heavily damped force sample (0.90 N m/rad, d 0.038; +7.9%): what
    the encoder costs it is all in the velocity regressor (x'_f alone from the plant's angle gives
    the K of the true position to 0.1 point), and neither the true force nor the true velocity
    alone brings it within 5%; both do (docs/excitation.md, "Other draws")."""
    e, s = study[("force", 0.9)]
    r = decompose(s, e)
    k = {n: r[f"{n}, prior"]["k_error"] for n in SOURCES}
    assert k["true velocity"] == pytest.approx(k["true position"], abs=0.001)   # measured +5.6 / +5.6%
    assert k["estimator"] > 0.05 and k["true force"] > 0.05 and k["true velocity"] > 0.05  # +7.9, +6.7, +5.6%
    assert abs(k["true both"]) < 0.03                                            # measured +1.8%


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_one_further_q_stage_brings_the_soft_damped_sample_within_5_percent(study):
    """estimator.regressor_stages = 1 (not the default): the same Q(s) once more on the force and
    the regressors. The soft damped force sample's K goes from +7.9% to within 5% (measured +1.5%),
    its D within 25% (-3%); the refit of its window still equals the online estimate."""
    e, s = study[("force", 0.9)]
    r = decompose(s, e, settings={"regressor_stages": 1})
    assert abs(r["online"]["k_error"]) < 0.05 and abs(r["online"]["d_error"]) < 0.25, r["online"]
    for q in ("k_error", "d_error"):
        assert r["estimator, prior"][q] == pytest.approx(r["online"][q], abs=1e-9)
    assert load_gains().estimator.regressor_stages == 0   # the shipped estimator is unchanged


def test_regressor_stages_outside_0_to_2_is_refused_in_one_line():
    with pytest.raises(UsageError, match=r"regressor_stages: Input should be less than or equal to 2, got 3"):
        with_estimator(load_gains(), "contact", regressor_stages=3)
