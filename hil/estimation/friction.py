"""The joint friction law the RFOB subtracts, and its fit to free-space measurements.

The law (configs/gains.toml [observer]; the simulated plant's, configs/motor.toml, has the
same form)::

    f(v) = Fc tanh(v / w) + B v

Fc the Coulomb friction (N m), w its smoothing width (rad/s), B the viscous friction
(N m s/rad). The RFOB's output is the object's force only as far as this law is the joint's:
its error is a force the estimator fits as the object's (docs/excitation.md, "Where D is
lost"). :func:`fit_friction` finds Fc, B and w from the friction measured at constant
velocities in free space (``hil identify-friction``, hil.jobs.friction).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from hil.errors import UsageError

# the smoothing width's search range (rad/s): below 1e-4 the law is a step no plateau
# can resolve; above 1 it is not Coulomb friction any more
SMOOTHING_MIN_RAD_S = 1e-4
SMOOTHING_MAX_RAD_S = 1.0


@njit(cache=True)
def coulomb_nm(velocity_rad_s, coulomb_friction_nm, smoothing_rad_s):
    """The Coulomb part of the law, Fc tanh(v / w)."""
    return coulomb_friction_nm * math.tanh(velocity_rad_s / smoothing_rad_s)


def friction_nm(velocity_rad_s, coulomb_friction_nm: float, viscous_nms_per_rad: float,
                smoothing_rad_s: float):
    """f(v) of the law, for a number or an array of velocities."""
    v = np.asarray(velocity_rad_s, dtype=float)
    return coulomb_friction_nm * np.tanh(v / smoothing_rad_s) + viscous_nms_per_rad * v


@dataclass(frozen=True)
class FrictionFit:
    """The law fitted to (velocity, friction) points; ``residual_rms_nm`` over the points."""

    coulomb_friction_nm: float
    viscous_nms_per_rad: float
    smoothing_rad_s: float
    residual_rms_nm: float
    points: int


def fit_friction(velocity_rad_s, friction_nm_measured) -> FrictionFit:
    """Least-squares fit of Fc, B >= 0 and w in [1e-4, 1] rad/s to measured points.

    Needs points on both sides of standstill (the Coulomb term is odd), at least two
    speeds per side, and finite values; raises :class:`UsageError` otherwise.
    """
    from scipy.optimize import least_squares

    v = np.asarray(velocity_rad_s, dtype=float).ravel()
    f = np.asarray(friction_nm_measured, dtype=float).ravel()
    if v.shape != f.shape:
        raise UsageError(f"friction fit: {v.size} velocities against {f.size} friction values")
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(f))):
        raise UsageError("friction fit: a velocity or friction value is not finite")
    if np.sum(v > 0) < 2 or np.sum(v < 0) < 2:
        raise UsageError(f"friction fit: needs at least two speeds in each direction, got "
                         f"{int(np.sum(v > 0))} closing and {int(np.sum(v < 0))} opening")
    # a start from the fastest points: their slope is B, their intercept Fc
    fast = np.argsort(np.abs(v))[-4:]
    s = np.sign(v[fast])
    a = np.column_stack([s, v[fast]])
    fc0, b0 = np.linalg.lstsq(a, f[fast], rcond=None)[0]
    fc0 = max(float(fc0), 1e-6)
    b0 = max(float(b0), 0.0)
    w0 = min(max(0.2 * float(np.min(np.abs(v))), SMOOTHING_MIN_RAD_S * 2), SMOOTHING_MAX_RAD_S / 2)

    scale = max(float(np.max(np.abs(f))), 1e-12)   # residuals of order 1: the tolerances are relative

    def residual(p):
        fc, b, log_w = p
        return (friction_nm(v, fc * scale, b * scale, math.exp(log_w)) - f) / scale

    lo = [0.0, 0.0, math.log(SMOOTHING_MIN_RAD_S)]
    hi = [np.inf, np.inf, math.log(SMOOTHING_MAX_RAD_S)]
    sol = least_squares(residual, [fc0 / scale, b0 / scale, math.log(w0)], bounds=(lo, hi), x_scale="jac",
                        ftol=1e-12, xtol=1e-12, gtol=1e-12)
    fc, b, log_w = (float(x) for x in sol.x)
    return FrictionFit(coulomb_friction_nm=fc * scale, viscous_nms_per_rad=b * scale,
                       smoothing_rad_s=math.exp(log_w),
                       residual_rms_nm=float(np.sqrt(np.mean(sol.fun ** 2))) * scale, points=int(v.size))
