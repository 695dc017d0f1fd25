"""Group statistics and the t-test of Figs. 6 and 7.

Test: Welch's unequal-variance t-test, two-sided
(``scipy.stats.ttest_ind(mrs, proposed, equal_var=False)``).

Why Welch: the groups differ in size (8 MRS vs 4 proposed trials per pattern,
32 vs 16 over all patterns) and in spread (MRS errors vary with how far sample
C is from the recorded sample, the proposed method's hardly do), which is the
case where Student's pooled-variance test is biased and Welch's is not. The
paper says only "t-test"; its figures compare two independent groups, so an
unpaired test is the faithful one. Two-sided, so a p-value does not assume the
direction we want to show; the one-sided p (MRS > proposed) is half of it when
the proposed mean is the lower one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

TEST_NAME = "Welch's unequal-variance t-test, two-sided (scipy.stats.ttest_ind, equal_var=False)"


def stars(p: float) -> str:
    """The paper's notation: * p<0.05, ** p<0.01, *** p<0.001, n.s. otherwise."""
    if not math.isfinite(p):
        return "n/a"
    if p < 0.001:
        return "***"
    if p < 0.01:
        return "**"
    if p < 0.05:
        return "*"
    return "n.s."


@dataclass(frozen=True)
class Comparison:
    """MRS vs proposed RMSE for one group of trials (one pattern, or all)."""

    n_mrs: int
    n_proposed: int
    mean_mrs: float
    std_mrs: float           # sample standard deviation (ddof=1)
    mean_proposed: float
    std_proposed: float
    reduction: float         # 1 - mean_proposed / mean_mrs
    t: float
    dof: float               # Welch-Satterthwaite degrees of freedom
    p: float
    stars: str

    def to_dict(self) -> dict:
        return asdict(self)


def _std(x: np.ndarray) -> float:
    return float(np.std(x, ddof=1)) if len(x) > 1 else float("nan")


def compare(mrs: Sequence[float], proposed: Sequence[float]) -> Comparison:
    """Means, spreads, reduction and Welch's t-test of two RMSE groups."""
    a = np.asarray(mrs, dtype=np.float64)
    b = np.asarray(proposed, dtype=np.float64)
    if len(a) == 0 or len(b) == 0:
        raise ValueError("both groups need at least one trial")
    t = dof = p = float("nan")
    if len(a) >= 2 and len(b) >= 2:
        # imported here: scipy.stats takes about half a second to import, and the trial workers
        # forked before the first summary never need it (hil.experiments.reproduce.pool prefetches it)
        from scipy import stats as sps

        res = sps.ttest_ind(a, b, equal_var=False)
        t, p = float(res.statistic), float(res.pvalue)
        dof = float(res.df)
    ma, mb = float(a.mean()), float(b.mean())
    return Comparison(
        n_mrs=len(a), n_proposed=len(b), mean_mrs=ma, std_mrs=_std(a), mean_proposed=mb,
        std_proposed=_std(b), reduction=1.0 - mb / ma if ma > 0 else float("nan"),
        t=t, dof=dof, p=p, stars=stars(p),
    )
