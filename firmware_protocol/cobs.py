"""Consistent Overhead Byte Stuffing (Cheshire & Baker, 1999).

``cobs_encode`` removes every zero byte (at most one byte of overhead per 254, exactly one
for the short frames of this protocol), so a 0x00 can delimit frames on a byte stream.
"""

from __future__ import annotations

from firmware_protocol.errors import FrameError


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data`` (the result contains no zero byte; no delimiter appended)."""
    out = bytearray()
    start = 0
    n = len(data)
    while True:
        # One block: up to 254 non-zero bytes, then an implied zero unless it is full (0xFF)
        # or the last one.
        end = data.find(b"\x00", start, start + 254)
        if end >= 0:
            out.append(end - start + 1)
            out += data[start:end]
            start = end + 1
            continue
        end = min(start + 254, n)
        out.append(end - start + 1)
        out += data[start:end]
        if end == n:
            return bytes(out)
        start = end


def cobs_decode(encoded: bytes) -> bytes:
    """Invert :func:`cobs_encode`; FrameError "cobs" if ``encoded`` cannot be its output."""
    out = bytearray()
    i = 0
    n = len(encoded)
    while i < n:
        code = encoded[i]
        if code == 0:
            raise FrameError("COBS data contains a zero byte", "cobs")
        end = i + code
        if end > n:
            raise FrameError(
                f"COBS code {code} at offset {i} points past the end ({n} bytes)", "cobs"
            )
        block = encoded[i + 1 : end]
        if 0 in block:
            raise FrameError("COBS data contains a zero byte", "cobs")
        out += block
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)
