"""The physical limits, checked every tick by one compiled function.

:func:`physical_check` is the one implementation of the force, torque and position
limits. The bench runtime calls it through :class:`hil.runtime.supervisor.Supervisor`
(beside the link and estimator checks, which only a bench has), and the experiment
harness calls it inside its compiled loop, so a trial in ``hil reproduce`` trips exactly
where the same motion would trip at the bench.

State and limits live in one preallocated record (:data:`SAFETY_DTYPE`, built by
:func:`make_safety`); the controller's output record of the tick (``OUT_DTYPE`` of
:mod:`hil.control.method`, a one-element array) carries the commands and the RFOB force.
Checks, in :data:`hil.safety.trips.CHECK_ORDER`:

=======================  ========================================================
``nonfinite_command``    the torque command is NaN or infinite
``force_command_limit``  ``|f_cmd_nm|`` of the running motion above its limit
``torque_limit``         ``|tau_ref_nm|`` above the torque limit
``position_limit``       the measured joint angle outside [min, max]
``force_limit``          ``|f_rfob_nm|`` (reaction force) above the force limit
=======================  ========================================================
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hil.safety.config import LimitsConfig

SAFETY_DTYPE = np.dtype(
    [
        ("force_limit_nm", "f8"),
        ("force_command_limit_nm", "f8"),
        ("torque_limit_nm", "f8"),
        ("position_min_rad", "f8"),
        ("position_max_rad", "f8"),
    ]
)

# Trip codes (hil.safety.trips.Trip), as plain ints for the compiled code.
NONFINITE_COMMAND = 1
FORCE_COMMAND_LIMIT = 2
TORQUE_LIMIT = 3
POSITION_LIMIT = 4
FORCE_LIMIT = 5


def make_safety(limits: LimitsConfig) -> np.ndarray:
    """A one-element :data:`SAFETY_DTYPE` record holding ``limits``."""
    limits.check()
    rec = np.zeros(1, SAFETY_DTYPE)
    for name in SAFETY_DTYPE.names:
        rec[0][name] = getattr(limits, name)
    return rec


@njit(cache=True)
def physical_check(safety, out, position_rad, tau_nm):
    """0 if this tick's command may be sent, else the code of the first limit it breaks.

    ``safety``: :data:`SAFETY_DTYPE` record array; ``out``: the controller's output
    record array of this tick; ``position_rad``: the measured joint angle the command was
    computed from; ``tau_nm``: the joint torque command to be sent.
    """
    s = safety[0]
    o = out[0]
    if not math.isfinite(tau_nm):
        return NONFINITE_COMMAND
    if abs(o.f_cmd_nm) > s.force_command_limit_nm:
        return FORCE_COMMAND_LIMIT
    if abs(tau_nm) > s.torque_limit_nm:
        return TORQUE_LIMIT
    if not (s.position_min_rad <= position_rad <= s.position_max_rad):
        return POSITION_LIMIT
    if abs(o.f_rfob_nm) > s.force_limit_nm:
        return FORCE_LIMIT
    return 0
