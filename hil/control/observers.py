"""Disturbance observer (DOB) and reaction force observer (RFOB), eqs. (2)-(3).

Both are the same structure (Ohnishi's observer)::

    f_hat = Q(s) [tau + J g v - f_model(v)] - J g v,     Q(s) = g / (s + g)

with v the pseudo-differentiated velocity (same cutoff g). The DOB uses the
nominal inertia J_n and no model; the RFOB uses the identified inertia
J_n + dJ and subtracts the identified Coulomb + viscous friction, so what is
left is the reaction force of the object. Its output is the object force
low-passed by Q(s): the estimator accounts for that (see hil.estimation).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hil.estimation.friction import coulomb_nm

OBSERVER_DTYPE = np.dtype(
    [
        ("inertia_kgm2", "f8"),
        ("cutoff_rad_s", "f8"),
        ("a", "f8"),
        ("coulomb_nm", "f8"),
        ("viscous_nms_per_rad", "f8"),
        ("smoothing_rad_s", "f8"),
        ("state", "f8"),
        ("out_nm", "f8"),
        ("coulomb_out_nm", "f8"),  # the Coulomb part of the friction subtracted this period
    ]
)


def make_observer(
    inertia_kgm2: float,
    cutoff_rad_s: float,
    period_s: float,
    coulomb_nm: float = 0.0,
    viscous_nms_per_rad: float = 0.0,
    smoothing_rad_s: float = 0.01,
) -> np.ndarray:
    rec = np.zeros(1, OBSERVER_DTYPE)
    r = rec[0]
    r["inertia_kgm2"] = inertia_kgm2
    r["cutoff_rad_s"] = cutoff_rad_s
    r["a"] = math.exp(-cutoff_rad_s * period_s)
    r["coulomb_nm"] = coulomb_nm
    r["viscous_nms_per_rad"] = viscous_nms_per_rad
    r["smoothing_rad_s"] = smoothing_rad_s
    return rec


@njit(cache=True)
def observer_step(o, tau_applied_nm, velocity_rad_s):
    """Advance one period with the torque applied over it; returns the estimate (Nm)."""
    r = o[0]
    jgv = r.inertia_kgm2 * r.cutoff_rad_s * velocity_rad_s
    r.coulomb_out_nm = coulomb_nm(velocity_rad_s, r.coulomb_nm, r.smoothing_rad_s)
    friction = r.coulomb_out_nm + r.viscous_nms_per_rad * velocity_rad_s
    r.state = r.a * r.state + (1.0 - r.a) * (tau_applied_nm + jgv - friction)
    r.out_nm = r.state - jgv
    return r.out_nm


class Observer:
    """Python handle on one observer record (DOB or RFOB)."""

    def __init__(self, rec: np.ndarray):
        self.rec = rec

    def step(self, tau_applied_nm: float, velocity_rad_s: float) -> float:
        return observer_step(self.rec, tau_applied_nm, velocity_rad_s)

    @property
    def estimate_nm(self) -> float:
        return float(self.rec[0]["out_nm"])
