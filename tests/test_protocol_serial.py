"""COBS (published vectors), CRC-16, serial framing and the deframer's resynchronisation."""

from __future__ import annotations

import random

import pytest
from crccheck.crc import Crc16CcittFalse
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_protocol import fastcodec
from firmware_protocol.cobs import cobs_decode, cobs_encode
from firmware_protocol.enums import MessageType
from firmware_protocol.errors import EncodeError, FrameError
from firmware_protocol.messages import MESSAGES, encode
from firmware_protocol.serial_framing import (
    MAX_ENCODED_BYTES,
    Deframer,
    crc16,
    frame,
    frame_length,
    parse_frame,
)

# The examples of the COBS article on Wikipedia (from Cheshire & Baker's paper).
COBS_VECTORS = [
    ("00", "0101"),
    ("0000", "010101"),
    ("001100", "01021101"),
    ("11220033", "0311220233"),
    ("11223344", "0511223344"),
    ("11000000", "0211010101"),
    (bytes(range(1, 255)).hex(), "ff" + bytes(range(1, 255)).hex()),
    (bytes(range(0, 255)).hex(), "01ff" + bytes(range(1, 255)).hex()),
    (bytes(range(1, 256)).hex(), "ff" + bytes(range(1, 255)).hex() + "02ff"),
    (bytes(range(2, 256)).hex() + "00", "ff" + bytes(range(2, 256)).hex() + "0101"),
    (bytes(range(3, 256)).hex() + "0001", "fe" + bytes(range(3, 256)).hex() + "0201"),
]


@pytest.mark.parametrize(("raw", "encoded"), COBS_VECTORS)
def test_cobs_published_vectors(raw, encoded):
    assert cobs_encode(bytes.fromhex(raw)).hex() == encoded
    assert cobs_decode(bytes.fromhex(encoded)).hex() == raw


@settings(max_examples=800, deadline=None)
@given(st.binary(max_size=700))
def test_cobs_round_trip_and_no_zero(data):
    enc = cobs_encode(data)
    assert 0 not in enc
    assert len(enc) <= len(data) + 1 + len(data) // 254
    assert cobs_decode(enc) == data


@pytest.mark.parametrize("bad", ["0300", "05112233", "00", "021100"])
def test_cobs_decode_rejects(bad):
    with pytest.raises(FrameError) as info:
        cobs_decode(bytes.fromhex(bad))
    assert info.value.reason == "cobs"


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=64))
def test_crc16_is_ccitt_false(data):
    assert crc16(b"123456789") == 0x29B1  # catalogue check value
    assert crc16(data) == Crc16CcittFalse.calc(data)


def _frames(n, seed=1):
    rng = random.Random(seed)
    out = []
    for i in range(n):
        payload = fastcodec.encode_telemetry(rng.randrange(65536), rng.uniform(-6, 6),
                                             rng.randrange(128), i, rng.randrange(65536))
        out.append((MessageType.TELEMETRY, 1 + i % 31, payload))
    return out


def test_frame_layout_and_round_trip():
    payload = encode(MessageType.COMMAND, seq=1, torque_ref_nm=1.5)
    f = frame(MessageType.COMMAND, 1, payload)
    assert f[-1] == 0 and 0 not in f[:-1]
    body = cobs_decode(f[:-1])
    assert body[:2] == bytes([0x03, 0x01]) and body[2:-2] == payload
    assert int.from_bytes(body[-2:], "little") == crc16(body[:-2])
    assert parse_frame(f[:-1]) == (MessageType.COMMAND, 1, payload)
    for mt, spec in MESSAGES.items():
        assert frame_length(spec.size) == len(
            frame(mt, 1, encode(mt, **_zero_fields(mt))))
    assert frame_length(8) == 14 and MAX_ENCODED_BYTES == 13


def _zero_fields(mt):
    fields = {f.field_name: (f.valid and min(f.valid)) if f.kind == "enum" else 0
              for f in MESSAGES[mt].fields()}
    if MESSAGES[mt].has_param_value:
        fields["param_id"] = 1
        fields["value"] = 1000
    return fields


def test_frame_refuses_bad_arguments():
    with pytest.raises(EncodeError, match="payload must be 8 bytes, got 7"):
        frame(MessageType.COMMAND, 1, bytes(7))
    with pytest.raises(EncodeError, match="node id must be an integer 0..31"):
        frame(MessageType.COMMAND, 32, bytes(8))
    with pytest.raises(EncodeError, match="cannot be broadcast"):
        frame(MessageType.COMMAND, 0, bytes(8))


def test_deframer_clean_stream_any_chunking():
    frames = _frames(200)
    stream = b"".join(frame(*f) for f in frames)
    rng = random.Random(2)
    for _ in range(5):
        d = Deframer()
        got = []
        i = 0
        while i < len(stream):
            n = rng.randint(1, 40)
            got += d.feed(stream[i:i + n])
            i += n
        assert got == frames
        assert d.frames_ok == 200 and sum(d.rejected.values()) == 0 and d.pending_bytes == 0


def test_deframer_resync_after_garbage_without_delimiter():
    frames = _frames(3)
    wire = [frame(*f) for f in frames]
    d = Deframer()
    got = d.feed(b"\x13\x37garbage-with-no-zero" + wire[0] + wire[1])
    assert got == frames[:2]
    got = d.feed(bytes([0x55] * 500) + wire[2])  # longer than any frame: overflow
    assert got == frames[2:]
    assert d.rejected["overflow"] == 2 and d.frames_ok == 3


def test_deframer_after_dropped_byte_loses_only_that_frame():
    frames = _frames(50, seed=3)
    wire = [frame(*f) for f in frames]
    rng = random.Random(4)
    for victim in range(len(wire)):
        w = list(wire)
        cut = rng.randrange(len(w[victim]) - 1)  # keep the delimiter
        w[victim] = w[victim][:cut] + w[victim][cut + 1:]
        d = Deframer()
        got = d.feed(b"".join(w))
        assert got == frames[:victim] + frames[victim + 1:]
        assert sum(d.rejected.values()) == 1
        assert d.frames_ok == len(frames) - 1


def test_deframer_after_dropped_delimiter_loses_at_most_two_frames():
    frames = _frames(10, seed=5)
    wire = [frame(*f) for f in frames]
    wire[4] = wire[4][:-1]  # the 0x00 is lost: frames 4 and 5 run together
    d = Deframer()
    got = d.feed(b"".join(wire))
    # The merged segment is too long: counted as overflow, and frame 5 is recovered from its
    # tail, so only frame 4 is lost.
    assert got == frames[:4] + frames[5:]
    assert d.rejected["overflow"] == 1


def test_deframer_counts_each_reason():
    good = frame(MessageType.COMMAND, 1, encode(MessageType.COMMAND, seq=1, torque_ref_nm=0.0))
    bad_crc = good[:3] + bytes([good[3] ^ 0x40 or 1]) + good[4:]
    d = Deframer()
    assert d.feed(b"\x00\x00" + bad_crc + b"\x01\x00" + good) == [
        (MessageType.COMMAND, 1, encode(MessageType.COMMAND, seq=1, torque_ref_nm=0.0))
    ]
    assert d.idle_delimiters == 2
    assert d.rejected == {"crc": 1, "length": 1}


@pytest.mark.timeout(15)
def test_frames_over_a_real_pseudo_terminal_with_garbage():
    import os

    import serial

    master, slave = os.openpty()
    port = serial.Serial(os.ttyname(slave), baudrate=3_000_000, timeout=0.2)  # sets raw mode
    try:
        frames = _frames(300, seed=9)
        wire = bytearray()
        for i, f in enumerate(frames):
            if i % 50 == 25:
                wire += b"\r\n\x11\x13\xff\x7f garbage \x03"  # control chars a tty could eat
            wire += frame(*f)
        d = Deframer()
        got = []
        sent = 0
        while sent < len(wire) or len(got) < len(frames):
            if sent < len(wire):
                sent += os.write(master, bytes(wire[sent:sent + 256]))
            chunk = port.read(max(1, port.in_waiting))
            if not chunk and sent >= len(wire):
                break
            got += d.feed(chunk)
        assert got == frames
        # Each garbage run (no 0x00) merges with the next frame: counted once, frame kept.
        assert d.frames_ok == 300 and d.rejected == {"overflow": 6} and d.resynced == 6
    finally:
        port.close()
        os.close(master)
        os.close(slave)
