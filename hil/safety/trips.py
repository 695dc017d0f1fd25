"""Why a run stopped: one code per reason, shared by the bench runtime and the harness.

The codes fit the recording's ``stop_code`` channel; 0 means running / completed.
"""

from __future__ import annotations

import enum


class Trip(enum.IntEnum):
    """Why a run stopped; 0 = running / completed normally."""

    NONE = 0
    NONFINITE_COMMAND = 1
    FORCE_COMMAND_LIMIT = 2
    TORQUE_LIMIT = 3
    POSITION_LIMIT = 4
    FORCE_LIMIT = 5
    AMPLIFIER_DISABLED = 6
    TELEMETRY_TIMEOUT = 7
    STALE_SEQUENCE = 8
    ESTIMATOR_NONFINITE = 9
    ESTIMATOR_UNHEALTHY = 10
    OVERRUN = 11
    LINK_LOST = 12
    AMPLIFIER_FAULT = 13
    EXCEPTION = 14
    INTERRUPTED = 15
    # A runtime stop, not a check: the recorder process died, stalled or could not write
    # (numbered apart from the checks so that new checks do not renumber it).
    RECORDER_LOST = 20

    @property
    def reason(self) -> str:
        return "completed" if self is Trip.NONE else self.name.lower()


# The order in which one tick's checks are tried; the first failing one is reported.
CHECK_ORDER = (
    Trip.NONFINITE_COMMAND, Trip.FORCE_COMMAND_LIMIT, Trip.TORQUE_LIMIT, Trip.POSITION_LIMIT,
    Trip.FORCE_LIMIT, Trip.AMPLIFIER_DISABLED, Trip.TELEMETRY_TIMEOUT, Trip.STALE_SEQUENCE,
    Trip.ESTIMATOR_NONFINITE, Trip.ESTIMATOR_UNHEALTHY,
)
