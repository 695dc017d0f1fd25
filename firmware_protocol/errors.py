"""The protocol's own error tree (independent of ``hil``).

::

    ProtocolError
     +-- FrameError              a received frame is malformed; ``.reason`` is a short key
     +-- EncodeError (ValueError) a value cannot be put on the wire (names field, message, limit)
     +-- LinkBudgetError         the link cannot carry the cyclic exchange at the asked rate
     +-- VersionError            the device speaks an incompatible protocol version

Decoders raise only ``FrameError`` for bad input, whatever the bytes; encoders raise
only ``EncodeError`` for bad values.
"""

from __future__ import annotations

# Every reason a FrameError may carry; receivers count rejected frames by these keys.
FRAME_ERROR_REASONS: tuple[str, ...] = (
    "cobs",  # serial: COBS code byte points past the frame or a zero inside it
    "crc",  # serial: CRC-16 mismatch
    "length",  # payload or frame length does not match the message
    "unknown_type",  # serial: type byte names no message
    "unknown_id",  # CAN: arbitration id names no message, or an extended / broadcast misuse
    "node_id",  # node id outside 0..31, or broadcast where it is not allowed
    "range",  # a field holds a value outside its documented range (or no enum member)
    "reserved",  # a reserved field is not zero
    "overflow",  # serial: bytes without a delimiter beyond the longest valid frame
)


class ProtocolError(Exception):
    """Base of every error the wire protocol raises on purpose."""


class FrameError(ProtocolError):
    """A received frame is malformed.

    ``reason`` is one of :data:`FRAME_ERROR_REASONS`, for counting rejections; ``field``
    names the offending field when one is to blame (reasons "range" and "reserved").
    """

    def __init__(self, message: str, reason: str, field: str | None = None):
        if reason not in FRAME_ERROR_REASONS:
            raise ValueError(f"unknown FrameError reason {reason!r}")
        super().__init__(message)
        self.reason = reason
        self.field = field


class EncodeError(ProtocolError, ValueError):
    """A value cannot be encoded: out of range, not a number, unknown name."""


class LinkBudgetError(ProtocolError):
    """The link cannot carry the cyclic exchange at the requested rate."""


class VersionError(ProtocolError):
    """The device's protocol version is one this host must not drive."""
