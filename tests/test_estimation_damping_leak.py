"""The cause of the damping leak into K (docs/excitation.md), as measured by
hil.experiments.estimator_study (the paper's window, estimator.method = "paper"): with the
sample's damping the K estimate 0.2 s after contact is far off, without it K is right;
where the motion is small, feeding the exact finger angle instead of the encoder's removes
most of the error (regression dilution by quantization noise)."""

from __future__ import annotations

import pytest

from hil.experiments.estimator_study import errors
from hil.sim.samples import Sample

# Rows drawn by hil.experiments.randomized.draw_rows(3, 7) before its ranges changed (issue
# 10's 0.5-15 N m/rad position rows): written out so the study stays the one documented.
_DRAWN = {
    ("position", 0.59): dict(label="row 0 position sample 1", stiffness_at_ref_nm_per_rad=0.5898,
                             hardening_per_rad=2.6422, damping_nms_per_rad=0.02565, position_number=1),
    ("position", 0.89): dict(label="row 0 position sample 2", stiffness_at_ref_nm_per_rad=0.8919,
                             hardening_per_rad=2.4971, damping_nms_per_rad=0.04825, position_number=2),
    ("force", 2.99): dict(label="row 0 force sample 4", stiffness_at_ref_nm_per_rad=2.9896,
                          hardening_per_rad=1.6056, damping_nms_per_rad=0.03402, force_number=4),
}


def _sample(experiment: str, k: float) -> Sample:
    return Sample(kind="spring", reference_force_nm=0.2, **_DRAWN[(experiment, k)])


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_damping_leaks_into_k_and_quantization_dilutes_d():
    soft = _sample("position", 0.59)       # k 0.59 N m/rad, b 2.64 /rad, d 0.0256 N m s/rad
    k_err, _ = errors(soft, "position", 0.001, True, method="paper")
    k_err_undamped, _ = errors(soft.model_copy(update={"damping_nms_per_rad": 0.0}), "position", 0.001, True,
                               method="paper")
    assert k_err > 0.15                    # measured +26%
    assert abs(k_err_undamped) < 0.02      # measured +0.1%
    stiff = _sample("force", 2.99)         # k 2.99, b 1.61, d 0.034
    k_q, d_q = errors(stiff, "force", 0.001, True, method="paper")
    k_x, d_x = errors(stiff, "force", 0.001, False, method="paper")
    assert k_q > 0.04 and d_q < -0.8       # measured +7.5% and -112%
    assert abs(k_x) < 0.02 and abs(d_x) < 0.1   # measured +1.0% and -2%


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_excitation_band_separates_damping_at_scale_0_01(monkeypatch):
    """The contact estimator with M and D from the high-passed excitation band
    (estimator.separate_md) at 10x the default excitation: on the two soft damped position
    samples the K leak is gone and D is found (measured, estimator_study --estimator contact
    --separate-md --set encoder_step_rad=0: K -0.2% / -1.9%, D -3% / -6%). Measured with the
    window's regressors on the encoder reading (encoder_step_rad = 0): with the edge-timed position
    the band's K on the softest is +9.4% (D -6%), docs/excitation.md."""
    from hil.experiments import estimator_study

    monkeypatch.setitem(estimator_study.ESTIMATOR_SETTINGS, "separate_md", True)
    monkeypatch.setitem(estimator_study.ESTIMATOR_SETTINGS, "encoder_step_rad", 0.0)
    for k_ref in (0.59, 0.89):
        s = _sample("position", k_ref)     # d 0.0256 and 0.0483 N m s/rad
        k_err, d_err = errors(s, "position", 0.01, True, method="contact")
        assert abs(k_err) < 0.05
        assert abs(d_err) < 0.15
