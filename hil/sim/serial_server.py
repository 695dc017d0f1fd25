"""The simulated amplifier's serial port: the protocol's serial framing on a pseudo-terminal.

The host opens the printed pty path with pyserial (``SerialTransport``), exactly
as it would open the amplifier's USB-UART at ``/dev/ttyUSB0``. Frames are those
of :mod:`firmware_protocol.serial_framing`; frames for other nodes and frames the
deframer rejects (CRC, length) are counted and ignored, as the firmware does.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from firmware_protocol.enums import MessageType, StateCommand
from firmware_protocol.serial_framing import Deframer, frame
from hil.sim.ports import DevicePort, Frame, PtyPair


class SerialServer(DevicePort):
    """Serve the serial framing on the master side of a pty; ``path`` is the host's end."""

    def __init__(self, node_id: int = 1, *, deframer: Any = None,
                 framer: Callable[[MessageType, int, bytes], bytes] | None = None) -> None:
        """``deframer`` / ``framer``: another implementation of the framing (the C core's,
        firmware_protocol.clib, under ``--firmware c``)."""
        self.node_id = node_id
        self.pty = PtyPair()
        self.path = self.pty.path
        self.description = f"serial amplifier on {self.path}"
        self.deframer = deframer if deframer is not None else Deframer()
        self._frame = framer or frame
        self.accept_broadcast = False
        self.foreign = 0

    def fds(self) -> list[int]:
        return [self.pty.master_fd]

    def read_frames(self, max_frames: int = 0) -> list[Frame]:
        data = self.pty.read()
        if not data:
            return []
        out: list[Frame] = []
        for t, node, payload in self.deframer.feed(data):
            if node == self.node_id or (node == 0 and self.accept_broadcast):
                out.append((t, payload))
            elif node == 0 and (t is MessageType.IDENTITY_REQUEST or (
                    t is MessageType.STATE_CONTROL
                    and payload[:1] == bytes([int(StateCommand.QUICK_STOP)]))):
                out.append((t, payload))  # broadcast (docs/protocol.md)
            else:
                self.foreign += 1
        return out

    def write_frame(self, msg_type: MessageType, payload: bytes) -> None:
        self.pty.write(self._frame(msg_type, self.node_id, payload))

    def write_corrupt(self, msg_type: MessageType, payload: bytes) -> None:
        # one flipped bit in the middle of the frame: the host's CRC check must reject it
        data = bytearray(self._frame(msg_type, self.node_id, payload))
        data[len(data) // 2] ^= 0x10
        self.pty.write(bytes(data))

    @property
    def rejected(self) -> int:
        return sum(self.deframer.rejected.values())

    def close(self) -> None:
        self.pty.close()
