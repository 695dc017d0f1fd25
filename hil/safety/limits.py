"""The physical limits, checked every tick by one compiled function.

:func:`physical_check` is the one implementation of the force, torque and position
limits. The bench runtime calls it through :class:`hil.runtime.supervisor.Supervisor`
(beside the link and estimator checks, which only a bench has), and the experiment
harness calls it inside its compiled loop, so a trial in ``hil reproduce`` trips exactly
where the same motion would trip at the bench.

State and limits live in one preallocated record (:data:`SAFETY_DTYPE`, built by
:func:`make_safety`); the controller's output record of the tick (``OUT_DTYPE`` of
:mod:`hil.control.method`, a one-element array) carries the commands, the RFOB force and
the velocity. Checks, in :data:`hil.safety.trips.CHECK_ORDER`:

=======================  ========================================================
``nonfinite_command``    the torque command is NaN or infinite
``force_command_limit``  ``|f_cmd_nm|`` of the running motion above its limit
``torque_limit``         ``|tau_ref_nm|`` above the torque limit
``position_limit``       the measured joint angle outside [min, max]
``force_limit``          ``|f_rfob_nm|`` (reaction force) above the force limit, or the
                         force :func:`predict_peak_force` expects above it
=======================  ========================================================

Why a prediction: the RFOB sees the contact force through its low-pass
(``Q = g / (s + g)``, 1.25 ms at the paper's 800 rad/s), and a command computed now acts
one period later, so a force that is rising when the RFOB reads ``f`` is already higher
and keeps rising until the torque is off; a finger still closing after that converts its
kinetic energy into more force. :func:`predict_peak_force` bounds both from what a bench
measures (docs/runtime.md, "The force promise").
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hil.safety.config import LimitsConfig

# Limits copied from LimitsConfig by make_safety (same names).
_LIMIT_FIELDS = (
    "force_limit_nm",
    "force_command_limit_nm",
    "torque_limit_nm",
    "position_min_rad",
    "position_max_rad",
    "force_predict_lag_s",
    "finger_inertia_kgm2",
)

SAFETY_DTYPE = np.dtype(
    [(name, "f8") for name in _LIMIT_FIELDS]
    + [
        # state of the force prediction (reset by reset_safety)
        ("f_prev_nm", "f8"),       # RFOB force of the previous call
        ("t_prev_s", "f8"),        # its tick time (out.t_s); NaN: no previous call
        ("f_rate_nm_s", "f8"),     # RFOB force rate of this call
        ("f_pred_nm", "f8"),       # predicted peak contact force of this call (signed)
        ("f_pred_max_nm", "f8"),   # largest |f_pred_nm| since reset
    ]
)

# Trip codes (hil.safety.trips.Trip), as plain ints for the compiled code.
NONFINITE_COMMAND = 1
FORCE_COMMAND_LIMIT = 2
TORQUE_LIMIT = 3
POSITION_LIMIT = 4
FORCE_LIMIT = 5


def make_safety(limits: LimitsConfig) -> np.ndarray:
    """A one-element :data:`SAFETY_DTYPE` record holding ``limits``, state reset."""
    limits.check()
    rec = np.zeros(1, SAFETY_DTYPE)
    for name in _LIMIT_FIELDS:
        rec[0][name] = getattr(limits, name)
    reset_safety(rec)
    return rec


def reset_safety(safety: np.ndarray) -> None:
    """Forget the prediction's history (before each run)."""
    r = safety[0]
    r["f_prev_nm"] = 0.0
    r["t_prev_s"] = math.nan
    r["f_rate_nm_s"] = 0.0
    r["f_pred_nm"] = 0.0
    r["f_pred_max_nm"] = 0.0


@njit(cache=True)
def predict_peak_force(safety, f_nm, v_rad_s, t_s):
    """The largest contact force this tick's state leads to if the torque goes off now.

    From the RFOB force ``f_nm``, the joint velocity ``v_rad_s`` and the tick time
    ``t_s`` (consecutive calls give the force rate ``f'`` and the period ``T``). Only
    while the finger closes into a rising force (``v f' > 0``, signs taken in the
    direction of ``f``) does the force go on growing:

    1. lag: the RFOB lags the contact force by ``force_predict_lag_s``, and the torque
       acts for two more periods (the actuation delay, then the next check):
       ``f1 = f + f' (lag + 2 T)``;
    2. coasting: a finger at speed ``v`` into a local stiffness ``k = f'/v`` stops where
       the spring has taken its kinetic energy, ``J v^2 / 2 = (f_peak^2 - f1^2) / (2 k)``,
       i.e. ``f_peak = sqrt(f1^2 + J v f')`` (no stiffness estimate needed: ``k v^2 = v f'``).

    Returns the signed prediction (``f_nm`` itself when the force is not growing).
    """
    s = safety[0]
    rate = 0.0
    dt = t_s - s.t_prev_s  # NaN on the first call after a reset
    if dt > 0.0 and math.isfinite(f_nm) and math.isfinite(s.f_prev_nm):
        rate = (f_nm - s.f_prev_nm) / dt
    else:
        dt = 0.0
    s.f_prev_nm = f_nm
    s.t_prev_s = t_s
    s.f_rate_nm_s = rate
    sign = 1.0 if f_nm >= 0.0 else -1.0
    fm = sign * f_nm
    rm = sign * rate
    vm = sign * v_rad_s
    pred = fm
    if rm > 0.0 and vm > 0.0:
        f1 = fm + rm * (s.force_predict_lag_s + 2.0 * dt)
        pred = math.sqrt(f1 * f1 + s.finger_inertia_kgm2 * vm * rm)
    pred = sign * pred
    s.f_pred_nm = pred
    if abs(pred) > s.f_pred_max_nm:
        s.f_pred_max_nm = abs(pred)
    return pred


@njit(cache=True)
def physical_check(safety, out, position_rad, tau_nm):
    """0 if this tick's command may be sent, else the code of the first limit it breaks.

    ``safety``: :data:`SAFETY_DTYPE` record array; ``out``: the controller's output
    record array of this tick; ``position_rad``: the measured joint angle the command was
    computed from; ``tau_nm``: the joint torque command to be sent.
    """
    s = safety[0]
    o = out[0]
    # the prediction's state advances every tick, whatever trips first
    pred = predict_peak_force(safety, o.f_rfob_nm, o.v_rad_s, o.t_s)
    if not math.isfinite(tau_nm):
        return NONFINITE_COMMAND
    if abs(o.f_cmd_nm) > s.force_command_limit_nm:
        return FORCE_COMMAND_LIMIT
    if abs(tau_nm) > s.torque_limit_nm:
        return TORQUE_LIMIT
    if not (s.position_min_rad <= position_rad <= s.position_max_rad):
        return POSITION_LIMIT
    if abs(o.f_rfob_nm) > s.force_limit_nm or abs(pred) > s.force_limit_nm:
        return FORCE_LIMIT
    return 0
