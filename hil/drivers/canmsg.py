"""``FrameMessage``: a ``can.Message`` whose deep copy is exact and cheap.

python-can's ``virtual`` bus deep-copies every sent message for each receiver
(so a sender mutating its message cannot change what others received).
``can.Message.__deepcopy__`` copies ``data`` through the generic copy protocol,
about 5 us of the 7 us a virtual send costs. This subclass copies the same
fields directly: ``data`` into a new bytearray, ``channel`` by reference (this
project's channels are strings, immutable). The bus, its queues and the
receiving side stay python-can's own.
"""

from __future__ import annotations

from typing import Any

import can

_Message = can.Message


class FrameMessage(can.Message):
    __slots__ = ()

    def __deepcopy__(self, memo: dict[int, Any] | None) -> can.Message:
        return _Message(
            timestamp=self.timestamp,
            arbitration_id=self.arbitration_id,
            is_extended_id=self.is_extended_id,
            is_remote_frame=self.is_remote_frame,
            is_error_frame=self.is_error_frame,
            channel=self.channel,
            dlc=self.dlc,
            data=bytearray(self.data),
            is_fd=self.is_fd,
            is_rx=self.is_rx,
            bitrate_switch=self.bitrate_switch,
            error_state_indicator=self.error_state_indicator,
        )
