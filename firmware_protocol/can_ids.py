"""CAN encoding: 11-bit identifiers ``(function_code << 5) | node_id``.

::

    bit   10 9 8 7 6 5 | 4 3 2 1 0
          function code | node id
          (MessageType) | 0 = broadcast, 1..31 = device

* The function code is the :class:`MessageType` value (1..10 used; 0 and 11..62 reserved;
  63 is never used, so no id falls in 0x7F0..0x7FF, which CAN 2.0A forbids). A lower id
  wins arbitration, so STATE_CONTROL (quick stop) beats everything, then FAULT_REPORT,
  COMMAND and TELEMETRY.
* Node ids 1..31 address one amplifier each; up to 31 motors share a bus (bandwidth
  permitting, see link_budget). Node 0 is broadcast, allowed only for STATE_CONTROL (a
  QUICK_STOP that stops every motor) and IDENTITY_REQUEST (discovery).
* Standard (11-bit) identifiers only; payloads little-endian, DLC = message length.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

from firmware_protocol.enums import MessageType
from firmware_protocol.errors import EncodeError, FrameError
from firmware_protocol.messages import MESSAGES, decode

NODE_ID_BITS = 5
NODE_ID_BROADCAST = 0
NODE_ID_MIN = 1
NODE_ID_MAX = (1 << NODE_ID_BITS) - 1  # 31
FUNCTION_CODE_MAX = 62  # 63 would reach the forbidden ids 0x7F0..0x7FF


def can_id(msg_type: MessageType, node_id: int) -> int:
    """The 11-bit arbitration id of a message to or from ``node_id``."""
    try:
        mt = MessageType(msg_type)
    except ValueError:
        raise EncodeError(f"unknown message type {msg_type!r}") from None
    if not isinstance(node_id, int) or not NODE_ID_BROADCAST <= node_id <= NODE_ID_MAX:
        raise EncodeError(
            f"node id must be an integer {NODE_ID_MIN}..{NODE_ID_MAX} (0 = broadcast), "
            f"got {node_id!r}"
        )
    if node_id == NODE_ID_BROADCAST and not MESSAGES[mt].broadcast_ok:
        raise EncodeError(
            f"message {mt.name} cannot be broadcast (node 0); only STATE_CONTROL and "
            "IDENTITY_REQUEST can"
        )
    return (int(mt) << NODE_ID_BITS) | node_id


_VALID_CODES = {int(m) for m in MessageType}
_BROADCAST_OK = {int(m) for m, s in MESSAGES.items() if s.broadcast_ok}


def parse_can_id(arbitration_id: int) -> tuple[MessageType, int]:
    """(message type, node id) of an 11-bit id; FrameError "unknown_id" otherwise."""
    if not isinstance(arbitration_id, int) or not 0 <= arbitration_id <= 0x7FF:
        raise FrameError(f"CAN id {arbitration_id!r} is not an 11-bit identifier", "unknown_id")
    code = arbitration_id >> NODE_ID_BITS
    node = arbitration_id & NODE_ID_MAX
    if code not in _VALID_CODES:
        raise FrameError(
            f"CAN id 0x{arbitration_id:03X}: function code {code} names no message", "unknown_id"
        )
    if node == NODE_ID_BROADCAST and code not in _BROADCAST_OK:
        raise FrameError(
            f"CAN id 0x{arbitration_id:03X}: {MessageType(code).name} cannot be broadcast",
            "unknown_id",
        )
    return MessageType(code), node


def message_for_frame(arbitration_id: int, data: bytes) -> tuple[MessageType, int, dict[str, Any]]:
    """Decode one CAN frame: (message type, node id, fields). FrameError on any fault."""
    mt, node = parse_can_id(arbitration_id)
    return mt, node, decode(mt, data)


class CanFrameCounter:
    """Decodes received CAN frames and counts rejections by reason (like the serial
    Deframer), so a receiver can report what it dropped."""

    def __init__(self) -> None:
        self.rejected: Counter[str] = Counter()
        self.frames_ok = 0

    def accept(
        self, arbitration_id: int, data: bytes, *, is_extended_id: bool = False
    ) -> tuple[MessageType, int, dict[str, Any]] | None:
        """The decoded frame, or None (counted in ``rejected``) if it is not ours or bad."""
        try:
            if is_extended_id:
                raise FrameError("extended (29-bit) ids are not used", "unknown_id")
            out = message_for_frame(arbitration_id, data)
        except FrameError as exc:
            self.rejected[exc.reason] += 1
            return None
        self.frames_ok += 1
        return out
