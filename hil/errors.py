"""The project's error tree.

::

    HilError
     +-- ConfigError (ValueError)        bad TOML: names file, key and allowed range
     +-- UsageError (ValueError)         bad command-line or API arguments
     +-- DriverError                     transport or amplifier trouble
     |    +-- LinkTimeoutError (TimeoutError)
     |    +-- IncompatibleDeviceError    identity or protocol version refused
     |    +-- AmplifierFaultError        the amplifier reported a fault
     +-- SafetyTripError                 the supervisor stopped a run
     +-- RecordingError                  a demonstration or run file is unusable

Tools print ``error: <message>`` and exit non-zero for any HilError; any other
exception is a bug: one line too, its traceback on request (:func:`exit_status`).
"""

import sys
from collections.abc import Callable


class HilError(Exception):
    """Base of every error this project raises on purpose."""


class ConfigError(HilError, ValueError):
    """A configuration file or value is missing, mistyped or out of range."""


class UsageError(HilError, ValueError):
    """Arguments that cannot work together (unknown names, mismatched files)."""


class DriverError(HilError):
    """Transport or amplifier trouble."""


class LinkTimeoutError(DriverError, TimeoutError):
    """Nothing arrived within the allowed time."""


class IncompatibleDeviceError(DriverError):
    """The device's identity or protocol version is not one this host can drive."""


class AmplifierFaultError(DriverError):
    """The amplifier reported a fault; ``code`` holds the protocol's fault code."""

    def __init__(self, message: str, code: int = 0):
        super().__init__(message)
        self.code = code


class SafetyTripError(HilError):
    """The safety supervisor stopped the run; ``reason`` names the trip."""

    def __init__(self, message: str, reason: str = ""):
        super().__init__(message)
        self.reason = reason


class RecordingError(HilError):
    """A demonstration or run file is truncated, foreign or inconsistent."""


def exit_status(body: Callable[[], int | None], *, debug: bool = False,
                debug_hint: str = "run with --debug") -> int:
    """Run ``body`` and turn what ends it into the project's exit status, one line on stderr:
    its own status (0 for None); 2 for a HilError; 130 on Ctrl-C; 3 for any other exception
    (a bug: ``error: internal error: ...``). With ``debug`` the errors propagate, traceback
    and all. The ``hil`` tool, the studies and the bench scripts all end through it."""
    try:
        return int(body() or 0)
    except HilError as exc:
        if debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: still one line for the user, the traceback on request
        if debug:
            raise
        print(f"error: internal error: {type(exc).__name__}: {exc} (a bug; {debug_hint} "
              "for the traceback)", file=sys.stderr)
        return 3
