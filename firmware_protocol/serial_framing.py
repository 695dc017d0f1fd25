"""Serial (UART) encoding: the CAN payloads framed for a byte stream.

Frame on the wire::

    COBS( type u8 | node_id u8 | payload (message length) | crc16 u16 LE )  0x00

* ``type`` is the MessageType value (the CAN function code), ``node_id`` as on CAN
  (0 = broadcast, 1..31), ``payload`` byte-identical to the CAN payload.
* ``crc16`` is CRC-16/CCITT-FALSE (polynomial 0x1021, init 0xFFFF, no reflection, no final
  xor; check value 0x29B1 for "123456789") over type, node_id and payload.
* COBS removes every 0x00, so 0x00 only ever ends a frame: after garbage or a dropped byte
  the receiver loses at most the damaged frame and resynchronises on the next 0x00. A
  sender may send a lone 0x00 first to flush a half-received frame at the other end.
"""

from __future__ import annotations

import binascii
from collections import Counter

from firmware_protocol.cobs import cobs_decode, cobs_encode
from firmware_protocol.enums import MessageType
from firmware_protocol.errors import EncodeError, FrameError
from firmware_protocol.messages import MESSAGES

DELIMITER = 0x00
HEADER_BYTES = 2  # type + node id
CRC_BYTES = 2
MAX_PAYLOAD_BYTES = max(m.size for m in MESSAGES.values())
MAX_BODY_BYTES = HEADER_BYTES + MAX_PAYLOAD_BYTES + CRC_BYTES
MAX_ENCODED_BYTES = MAX_BODY_BYTES + 1  # COBS adds one byte per 254 (frames are shorter)
NODE_ID_MAX = 31

_SIZES = {int(m): s.size for m, s in MESSAGES.items()}
_BROADCAST_OK = {int(m) for m, s in MESSAGES.items() if s.broadcast_ok}


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (binascii.crc_hqx is this CRC with init 0xFFFF)."""
    return binascii.crc_hqx(data, 0xFFFF)


def frame_length(payload_len: int) -> int:
    """Bytes on the wire for a payload of ``payload_len`` bytes, delimiter included."""
    body = HEADER_BYTES + payload_len + CRC_BYTES
    return body + (body + 253) // 254 + 1


def frame(msg_type: MessageType, node_id: int, payload: bytes) -> bytes:
    """One complete serial frame, delimiter included."""
    try:
        mt = MessageType(msg_type)
    except ValueError:
        raise EncodeError(f"unknown message type {msg_type!r}") from None
    if not isinstance(node_id, int) or not 0 <= node_id <= NODE_ID_MAX:
        raise EncodeError(f"node id must be an integer 0..{NODE_ID_MAX}, got {node_id!r}")
    if node_id == 0 and int(mt) not in _BROADCAST_OK:
        raise EncodeError(f"message {mt.name} cannot be broadcast (node 0)")
    if len(payload) != _SIZES[int(mt)]:
        raise EncodeError(
            f"message {mt.name} payload must be {_SIZES[int(mt)]} bytes, got {len(payload)}"
        )
    body = bytes((int(mt), node_id)) + bytes(payload)
    body += crc16(body).to_bytes(2, "little")
    return cobs_encode(body) + b"\x00"


def parse_frame(encoded: bytes) -> tuple[MessageType, int, bytes]:
    """Check and unpack one frame (COBS bytes without the 0x00 delimiter).

    FrameError reasons: "cobs", "length" (too short or payload length wrong for the type),
    "crc", "unknown_type", "node_id".
    """
    if len(encoded) > MAX_ENCODED_BYTES:
        raise FrameError(f"frame of {len(encoded)} bytes exceeds {MAX_ENCODED_BYTES}", "length")
    body = cobs_decode(encoded)
    if len(body) < HEADER_BYTES + CRC_BYTES:
        raise FrameError(f"frame body of {len(body)} bytes is too short", "length")
    crc = body[-2] | (body[-1] << 8)
    if binascii.crc_hqx(body[:-2], 0xFFFF) != crc:
        raise FrameError("CRC-16 mismatch", "crc")
    code = body[0]
    size = _SIZES.get(code)
    if size is None:
        raise FrameError(f"type byte 0x{code:02X} names no message", "unknown_type")
    node = body[1]
    if node > NODE_ID_MAX or (node == 0 and code not in _BROADCAST_OK):
        raise FrameError(f"node id {node} not allowed for {MessageType(code).name}", "node_id")
    if len(body) - HEADER_BYTES - CRC_BYTES != size:
        raise FrameError(
            f"{MessageType(code).name} payload must be {size} bytes, "
            f"got {len(body) - HEADER_BYTES - CRC_BYTES}",
            "length",
        )
    return MessageType(code), node, body[HEADER_BYTES:-CRC_BYTES]


class Deframer:
    """Splits a received byte stream into frames; resynchronises after garbage or loss.

    ``feed(data)`` returns the good frames completed by ``data`` as (type, node, payload).
    Every 0x00 ends a segment. A segment that is not a valid frame is counted in
    ``rejected`` under its FrameError reason; then its suffixes are tried, longest first, so
    a good frame that follows garbage without a delimiter in between is still found. Only the
    last MAX_ENCODED_BYTES bytes of a segment are kept: a longer run is counted once as
    "overflow". ``idle_delimiters`` counts empty segments (0x00 0x00), which are flushes.

    Accounting: every 0x00 received ends one segment (``segments``), and
    ``segments == idle_delimiters + frames_ok - resynced + sum(rejected.values())``, where
    ``resynced`` counts the good frames found inside a segment that was also rejected.

    A misaligned suffix passes the CRC-16 with probability 2**-16 at most (and must also
    fit COBS, a known type and its exact length), so a false frame is very unlikely.
    """

    def __init__(self) -> None:
        self.rejected: Counter[str] = Counter()
        self.frames_ok = 0
        self.idle_delimiters = 0
        self.segments = 0
        self.resynced = 0
        self._buf = bytearray()
        self._overflowed = False

    def feed(self, data: bytes) -> list[tuple[MessageType, int, bytes]]:
        out: list[tuple[MessageType, int, bytes]] = []
        if DELIMITER not in data:
            self._append(data)
            return out
        *segments, rest = bytes(data).split(b"\x00")
        self.segments += len(segments)
        for i, seg in enumerate(segments):
            if i == 0:
                self._append(seg)
                seg = bytes(self._buf)
                overflowed = self._overflowed
                self._buf.clear()
                self._overflowed = False
            else:
                overflowed = len(seg) > MAX_ENCODED_BYTES
                if overflowed:
                    self.rejected["overflow"] += 1
                    seg = seg[-MAX_ENCODED_BYTES:]
            if not seg:
                if not overflowed:
                    self.idle_delimiters += 1
                continue
            got = self._segment(seg, whole=not overflowed)
            if got is not None:
                out.append(got)
        self._append(rest)
        return out

    def _append(self, data: bytes) -> None:
        buf = self._buf
        buf += data
        if len(buf) > MAX_ENCODED_BYTES:
            if not self._overflowed:
                self.rejected["overflow"] += 1
                self._overflowed = True
            del buf[:-MAX_ENCODED_BYTES]

    def _segment(self, seg: bytes, whole: bool) -> tuple[MessageType, int, bytes] | None:
        """Parse one segment; ``whole`` is False when its start was cut off (overflow),
        which is already counted, so its failure is not counted again."""
        try:
            got = parse_frame(seg)
        except FrameError as exc:
            if whole:
                self.rejected[exc.reason] += 1
        else:
            self.frames_ok += 1
            if not whole:
                self.resynced += 1
            return got
        # Resynchronise inside the segment: a frame may follow garbage with no delimiter.
        for start in range(1, len(seg) - HEADER_BYTES - CRC_BYTES):
            try:
                got = parse_frame(seg[start:])
            except FrameError:
                continue
            self.frames_ok += 1
            self.resynced += 1
            return got
        return None

    @property
    def pending_bytes(self) -> int:
        """Bytes of an incomplete frame waiting for their delimiter."""
        return len(self._buf)
