"""Command rate limits: how fast the position and force commands may change.

A step in a command is what drives the finger into the object faster than any check can
react (a force step to 11.9 N m reached 18 N m on erasers at 490 rad/s): the force loop
of eq. (3) is an undamped integrator on a stiff object, so its overshoot grows with the
command's rate (measured, no trip: 0.003 N m over a 1.98 N m ramp at 5 N m/s, 0.08 N m
at 20 N m/s, 0.35 N m at 100 N m/s, worst sample of Table 2). :func:`limit_command_rates` slews each
command towards its target by at most ``rate x period`` per tick.

Its limits and state live in the controller's own record (:data:`RATE_FIELDS`, part of
``CTRL_DTYPE`` in :mod:`hil.control.method`), so the limiter runs inside the compiled
tick of both the bench runtime and the experiment harness without another argument.
:func:`set_command_rate_limits` writes a :class:`~hil.safety.config.LimitsConfig`'s rates
there. The first tick after a reset starts the position command from the measured
position and the force command from zero: a run that begins away from its first command
ramps to it instead of jumping.

The defaults (20 rad/s, 100 N m/s, ``configs/safety.toml``) leave the paper's commands,
the grasp cycles (hil.control.commands: up to 9.3 rad/s opening and closing) and the
replays untouched: eq. (19) moves at most 1.32 rad/s, eq. (20) 0.75 N m/s, and the
recorded responses MRS replays change at most 3.1 rad/s and 84 N m/s (position control on
wood blocks, 1-10 kHz, encoder and RFOB noise included). A tighter force rate lets a force
step settle without a trip (10 N m/s: steps to 11.88 N m complete on erasers and wood
blocks, the softer samples reach the position limit first); the default leaves the rest
of a fast step to the predicted-force trip
(:func:`hil.safety.limits.predict_peak_force`), which holds the force promise either way
(docs/runtime.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hil.safety.config import LimitsConfig

RATE_FIELDS = [
    ("x_rate_max_rad_s", "f8"),
    ("f_rate_max_nm_s", "f8"),
    ("x_cmd_prev_rad", "f8"),
    ("f_cmd_prev_nm", "f8"),
    ("cmd_primed", "i8"),
]


def set_command_rate_limits(ctrl: np.ndarray, limits: LimitsConfig) -> None:
    """Write the rate limits of ``limits`` into a controller record (``Controller.ctrl``)."""
    r = ctrl[0]
    r["x_rate_max_rad_s"] = limits.position_rate_limit_rad_s
    r["f_rate_max_nm_s"] = limits.force_rate_limit_nm_s


def reset_command_rate_limits(ctrl: np.ndarray) -> None:
    ctrl[0]["cmd_primed"] = 0


@njit(cache=True)
def _slew(prev, target, step):
    d = target - prev
    if d > step:
        return prev + step
    if d < -step:
        return prev - step
    return target


@njit(cache=True)
def limit_command_rates(c, x_meas_rad, x_cmd_rad, f_cmd_nm):
    """This tick's (position, force) commands, slewed at the rate limits of ``c``."""
    r = c[0]
    if r.cmd_primed == 0:
        r.cmd_primed = 1
        r.x_cmd_prev_rad = x_meas_rad
        r.f_cmd_prev_nm = 0.0
    x = _slew(r.x_cmd_prev_rad, x_cmd_rad, r.x_rate_max_rad_s * r.period_s)
    f = _slew(r.f_cmd_prev_nm, f_cmd_nm, r.f_rate_max_nm_s * r.period_s)
    r.x_cmd_prev_rad = x
    r.f_cmd_prev_nm = f
    return x, f
