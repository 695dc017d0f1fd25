"""Welch's t-test and the summary statistics, checked against the formulas by hand."""

from __future__ import annotations

import math

import pytest
from scipy import stats as sps

from hil.experiments.stats import compare, stars


def test_welch_matches_the_formula():
    mrs = [0.12, 0.47, 0.19, 0.38, 0.34, 0.14, 0.38, 0.17]
    prop = [0.008, 0.0095, 0.0144, 0.0163]
    c = compare(mrs, prop)
    n1, n2 = len(mrs), len(prop)
    m1, m2 = sum(mrs) / n1, sum(prop) / n2
    v1 = sum((x - m1) ** 2 for x in mrs) / (n1 - 1)
    v2 = sum((x - m2) ** 2 for x in prop) / (n2 - 1)
    se2 = v1 / n1 + v2 / n2
    t = (m1 - m2) / math.sqrt(se2)
    dof = se2**2 / ((v1 / n1) ** 2 / (n1 - 1) + (v2 / n2) ** 2 / (n2 - 1))
    p = 2 * sps.t.sf(abs(t), dof)
    assert c.n_mrs == 8 and c.n_proposed == 4
    assert c.mean_mrs == pytest.approx(m1, rel=1e-12)
    assert c.std_mrs == pytest.approx(math.sqrt(v1), rel=1e-12)
    assert c.t == pytest.approx(t, rel=1e-10)
    assert c.dof == pytest.approx(dof, rel=1e-10)
    assert c.p == pytest.approx(p, rel=1e-8)
    assert c.reduction == pytest.approx(1 - m2 / m1, rel=1e-12)
    # Student's pooled test would give another p on these unequal groups: Welch is what we use
    assert abs(sps.ttest_ind(mrs, prop).pvalue - c.p) > 1e-4
    assert 0.0008 < c.p < 0.0009 and c.stars == "***"


def test_stars_thresholds():
    assert [stars(p) for p in (0.0009, 0.001, 0.0099, 0.01, 0.049, 0.05, 0.3, float("nan"))] == [
        "***", "**", "**", "*", "*", "n.s.", "n.s.", "n/a"]


def test_single_trial_groups_have_no_test():
    c = compare([0.2], [0.1, 0.12])
    assert math.isnan(c.p) and c.stars == "n/a" and c.reduction == pytest.approx(0.45)
    with pytest.raises(ValueError):
        compare([], [0.1])
