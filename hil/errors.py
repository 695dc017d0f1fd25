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
exception is a bug and keeps its traceback.
"""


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
