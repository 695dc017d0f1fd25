"""A simulated SLCAN (Lawicel ASCII) USB-CAN adapter on a pseudo-terminal.

The host opens the printed pty path with python-can's own ``slcan`` interface,
exactly as it would open ``/dev/ttyACM0`` of a CANable. What python-can sends
(can/interfaces/slcan.py) and what this adapter answers:

==========================  ===============================================
host sends                  adapter answers
==========================  ===============================================
``C\\r`` close channel        ``\\r``
``S0\\r`` .. ``S8\\r`` bitrate  ``\\r`` (``\\a`` while the channel is open)
``\\r`` (empty FD-rate code)  ``\\r``
``O\\r`` / ``L\\r`` open        ``\\r`` (``\\a`` if already open; ``L``: listen only)
``Z0\\r`` / ``Z1\\r``          ``\\r`` while closed (``\\a`` while open); Z1: frames to
                            the host end in a 4-hex-digit millisecond stamp
``V\\r`` version              ``V1013\\r``
``N\\r`` serial number        ``NSIM1\\r``
``F\\r`` status flags         ``Fxx\\r`` while open (bit 7: bus error, a bitrate
                            mismatch); ``\\a`` while closed
``tIIIL<hex>\\r`` frame       nothing (python-can does not read a reply); ``\\a``
                            while closed or listen-only, or malformed
``TIIIIIIIIL..`` / ``r``/``R``  29-bit and RTR frames: accepted, never taken for
                            the protocol's 11-bit data frames
==========================  ===============================================

Frames to the host are ``tIIIL<hex>\\r`` (``T`` for 29-bit ids). A frame sent
while the channel is closed is refused with ``\\a``. If the host selects a
bitrate different from the simulated bus's, the adapter behaves as a real one
on a mismatched bus: no frame gets through in either direction and the status
flags report bus errors.
"""

from __future__ import annotations

import time

from firmware_protocol.enums import MessageType
from hil.sim.ports import CanIdMap, DevicePort, Frame, PtyPair, TcpStream

BITRATE_CODES = {
    "S0": 10_000,
    "S1": 20_000,
    "S2": 50_000,
    "S3": 100_000,
    "S4": 125_000,
    "S5": 250_000,
    "S6": 500_000,
    "S7": 750_000,
    "S8": 1_000_000,
    "S9": 83_300,
}

OK = b"\r"
ERROR = b"\a"


class SlcanServer(DevicePort):
    """Serve SLCAN on the master side of a pty; ``path`` is what the host opens."""

    def __init__(self, node_id: int = 1, bus_bitrate: int = 1_000_000, tcp: bool = False) -> None:
        # a pty by default (a USB adapter's /dev/ttyACM0); tcp: socket://127.0.0.1:PORT
        self.pty: PtyPair | TcpStream = TcpStream() if tcp else PtyPair()
        self.path = self.pty.path
        self.description = f"slcan adapter on {self.path}"
        self.bus_bitrate = bus_bitrate
        self.host_bitrate: int | None = None
        self.is_open = False
        self.listen_only = False
        self.timestamps = False  # Z1
        self.ids = CanIdMap(node_id)
        self._buf = bytearray()
        self.refused = 0  # frames or commands answered with BEL
        self.bus_errors = 0  # frames lost to a bitrate mismatch

    # -- DevicePort

    def fds(self) -> list[int]:
        return self.pty.fds()

    @property
    def bus_ok(self) -> bool:
        return self.is_open and (self.host_bitrate is None or self.host_bitrate == self.bus_bitrate)

    def read_frames(self, max_frames: int = 0) -> list[Frame]:
        data = self.pty.read()
        if not data:
            return []
        buf = self._buf
        buf += data
        out: list[Frame] = []
        replies = bytearray()
        while True:
            end = buf.find(b"\r")
            if end < 0:
                break
            line = bytes(buf[:end])
            del buf[: end + 1]
            frame = self._line(line, replies)
            if frame is not None:
                out.append(frame)
        if len(buf) > 256:  # no terminator in sight: line noise
            buf.clear()
            replies += ERROR
        if replies:
            self.pty.write(bytes(replies))
        return out

    def _line(self, line: bytes, replies: bytearray) -> Frame | None:
        if not line:
            replies += OK
            return None
        c = line[:1]
        if c in b"tTrR":
            ext = c in b"TR"
            remote = c in b"rR"
            n = 8 if ext else 3
            try:
                if len(line) < 2 + n:
                    raise ValueError("short")
                arb = int(line[1 : 1 + n], 16)
                dlc = int(line[1 + n : 2 + n])
                data = b"" if remote else bytes.fromhex(line[2 + n : 2 + n + 2 * dlc].decode())
            except ValueError:
                self.refused += 1
                replies += ERROR
                return None
            if (not remote and len(data) != dlc) or dlc > 8 or arb > (0x1FFFFFFF if ext
                                                                     else 0x7FF):
                self.refused += 1
                replies += ERROR
                return None
            if not self.is_open or self.listen_only:
                # closed, or opened with L (listen only): the adapter transmits nothing
                self.refused += 1
                replies += ERROR
                return None
            if not self.bus_ok:
                self.bus_errors += 1
                return None
            t = self.ids.lookup(arb, data, extended=ext, remote=remote)
            return (t, data) if t is not None else None
        cmd = line.decode(errors="replace")
        if cmd == "C":
            self.is_open = False
            replies += OK
        elif cmd in ("O", "L"):
            if self.is_open:   # Lawicel: open only from closed
                self.refused += 1
                replies += ERROR
            else:
                self.is_open = True
                self.listen_only = cmd == "L"
                replies += OK
        elif cmd in BITRATE_CODES:
            if self.is_open:
                self.refused += 1
                replies += ERROR
            else:
                self.host_bitrate = BITRATE_CODES[cmd]
                replies += OK
        elif cmd in ("Z0", "Z1"):
            if self.is_open:   # Lawicel: the timestamp setting changes only while closed
                self.refused += 1
                replies += ERROR
            else:
                self.timestamps = cmd == "Z1"
                replies += OK
        elif cmd[:1] == "s" or cmd in ("Y2", "Y5") or cmd[:1] in "Mm":
            replies += OK
        elif cmd == "V":
            replies += b"V1013\r"
        elif cmd == "v":
            replies += b"vSIM\r"
        elif cmd == "N":
            replies += b"NSIM1\r"
        elif cmd == "F":
            if not self.is_open:   # Lawicel: status flags only while open
                self.refused += 1
                replies += ERROR
            else:
                # bit 7: bus error (a mismatched bitrate); bit 3 would be a data overrun
                flags = 0x80 if not self.bus_ok else 0x00
                replies += f"F{flags:02X}\r".encode()
        else:
            self.refused += 1
            replies += ERROR
        return None

    def write_frame(self, msg_type: MessageType, payload: bytes) -> None:
        if not self.bus_ok:
            if self.is_open:
                self.bus_errors += 1
            return
        arb = self.ids.tx[msg_type]
        if arb > 0x7FF:
            line = b"T%08X%d%s" % (arb, len(payload), payload.hex().upper().encode())
        else:
            line = b"t%03X%d%s" % (arb, len(payload), payload.hex().upper().encode())
        if self.timestamps:   # Z1: milliseconds 0..59999, 4 hex digits
            line += b"%04X" % (int(time.monotonic() * 1000) % 60000)
        self.pty.write(line + b"\r")

    def close(self) -> None:
        self.pty.close()
