"""Wire protocol between host and amplifier. Knows nothing of control.

* :mod:`firmware_protocol.messages` - construct definitions (the single source of truth),
  generic ``encode`` / ``decode`` (slow path);
* :mod:`firmware_protocol.fastcodec` - struct codecs generated from them (hot path);
* :mod:`firmware_protocol.can_ids` - 11-bit CAN ids with a node id;
* :mod:`firmware_protocol.serial_framing` - COBS + CRC-16 framing for a UART;
* :mod:`firmware_protocol.link_budget` - exact frame times and loop-rate limits;
* :mod:`firmware_protocol.dbc`, :mod:`firmware_protocol.vectors` - generated DBC and golden
  vectors; docs/protocol.md describes it all.
"""

from firmware_protocol.enums import (
    FAULT_MEANINGS,
    LATCHING_FAULTS,
    CommandFlags,
    DeviceState,
    FaultCode,
    MessageType,
    ParamId,
    ParamResult,
    StateCommand,
    StatusBits,
    fault_meaning,
)
from firmware_protocol.errors import (
    FRAME_ERROR_REASONS,
    EncodeError,
    FrameError,
    LinkBudgetError,
    ProtocolError,
    VersionError,
)
from firmware_protocol.version import (
    PROTOCOL_VERSION_MAJOR,
    PROTOCOL_VERSION_MINOR,
    check_version,
)

__all__ = [
    "FAULT_MEANINGS",
    "FRAME_ERROR_REASONS",
    "LATCHING_FAULTS",
    "PROTOCOL_VERSION_MAJOR",
    "PROTOCOL_VERSION_MINOR",
    "CommandFlags",
    "DeviceState",
    "EncodeError",
    "FaultCode",
    "FrameError",
    "LinkBudgetError",
    "MessageType",
    "ParamId",
    "ParamResult",
    "ProtocolError",
    "StateCommand",
    "StatusBits",
    "VersionError",
    "check_version",
    "fault_meaning",
]
