"""Re-convergence of the impedance estimate after contact (issue 14), from a trial's log.

For every true contact (``true_in_contact`` rising edge, ground truth) that lasts at least
``min_contact_s``: the time from the true onset until the estimated K stays within ``tol``
of the true tangent stiffness for the rest of that contact. A contact whose estimate never
settles counts its whole duration (the figure is then a lower bound, flagged ``settled``
False). The first 1 ms of a contact is skipped as a start point only where the true tangent
is undefined (zero penetration).
"""

from __future__ import annotations

import numpy as np


def contacts(log: np.ndarray, rate_hz: float, min_contact_s: float = 0.1) -> list[tuple[int, int]]:
    """(onset, end) tick pairs of the true contacts lasting at least ``min_contact_s``."""
    d = np.diff(np.r_[0, log["true_in_contact"] > 0.5, 0].astype(int))
    return [(a, b) for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True)
            if (b - a) / rate_hz >= min_contact_s]


def reconvergence_s(log: np.ndarray, rate_hz: float, tol: float = 0.10,
                    min_contact_s: float = 0.1) -> list[tuple[float, bool]]:
    """Per true contact: (re-convergence time in s, settled within the contact)."""
    out = []
    for a, b in contacts(log, rate_hz, min_contact_s):
        kt = log["true_stiffness_nm_per_rad"][a:b]
        ke = log["est_k"][a:b]
        bad = ~(np.abs(ke - kt) <= tol * np.abs(kt))
        idx = np.flatnonzero(bad)
        if len(idx) == 0:
            out.append((0.0, True))
        elif idx[-1] == len(kt) - 1:
            out.append(((b - a) / rate_hz, False))
        else:
            out.append(((idx[-1] + 1) / rate_hz, True))
    return out
