"""Fuzzing: >= 100 000 random and mutated frames (CAN and serial) raise nothing but the
protocol's own errors, every rejection is counted by reason, and the serial deframer
finds the next good frame after any garbage."""

from __future__ import annotations

import random

import pytest
from _fuzz_frames import TYPES, mutate, random_message, random_value
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_protocol import fastcodec
from firmware_protocol.can_ids import CanFrameCounter, can_id
from firmware_protocol.enums import MessageType
from firmware_protocol.errors import FRAME_ERROR_REASONS, FrameError
from firmware_protocol.messages import MESSAGES, decode, encode
from firmware_protocol.serial_framing import Deframer, frame

N_CAN = 60_000
N_SERIAL = 45_000
# one generator for this file, test_protocol_fuzz_links.py and bench/bench_fuzz.py
_random_value, _random_message, _mutate = random_value, random_message, mutate


@pytest.mark.timeout(120)
def test_fuzz_volume_is_at_least_100k_frames():
    assert N_CAN + N_SERIAL >= 100_000


@pytest.mark.timeout(120)
def test_can_fuzz_only_protocol_errors_and_counts_add_up():
    rng = random.Random(20261212)
    counter = CanFrameCounter()
    fast_calls = fast_errors = 0
    for i in range(N_CAN):
        r = i % 3
        if r == 0:  # pure random id and data
            arb = rng.randrange(0x800)
            data = bytes(rng.randrange(256) for _ in range(rng.randint(0, 8)))
        else:
            mt, node, payload = _random_message(rng)
            arb = can_id(mt, node)
            data = _mutate(rng, payload) if r == 1 else payload
            if r == 1 and rng.random() < 0.2:
                arb ^= 1 << rng.randrange(11)
        got = counter.accept(arb, data)  # raises anything but FrameError -> test fails
        mt_guess = MessageType(arb >> 5) if (arb >> 5) in fastcodec.DECODERS else None
        if mt_guess is not None:
            fast_calls += 1
            try:
                fast = fastcodec.DECODERS[mt_guess](data)
            except FrameError:
                fast_errors += 1
            else:
                slow = decode(mt_guess, data)
                assert fast == tuple(slow[n] for n in fastcodec.FIELD_NAMES[mt_guess])
        if r == 2:
            assert got is not None, (hex(arb), data.hex())
    assert counter.frames_ok + sum(counter.rejected.values()) == N_CAN
    assert set(counter.rejected) <= set(FRAME_ERROR_REASONS)
    assert {"unknown_id", "length", "range", "reserved"} <= set(counter.rejected)
    assert counter.frames_ok >= N_CAN // 3
    assert fast_calls > 10_000 and 0 < fast_errors < fast_calls


@pytest.mark.timeout(120)
def test_serial_fuzz_resync_and_accounting():
    rng = random.Random(77)
    stream = bytearray()
    intact: list[tuple[MessageType, int, bytes]] = []
    corrupted = 0
    for _ in range(N_SERIAL):
        r = rng.random()
        mt, node, payload = _random_message(rng)
        wire = frame(mt, node, payload)
        if r < 0.55:
            intact.append((mt, node, payload))
            stream += wire
        elif r < 0.85:
            body = _mutate(rng, wire[:-1])
            stream += body + b"\x00"
            if body.endswith(wire[:-1]):
                # Bytes inserted or appended before an intact frame are garbage before it:
                # the frame must be found.
                intact.append((mt, node, payload))
            else:
                corrupted += 1
        else:
            corrupted += 1
            garbage = bytes(rng.randrange(256) for _ in range(rng.randint(1, 40)))
            stream += garbage  # no delimiter: the next frame must still be found
    stream += b"\x00"  # flush
    d = Deframer()
    got: list[tuple[MessageType, int, bytes]] = []
    i = 0
    while i < len(stream):
        n = rng.randint(1, 64)
        got += d.feed(bytes(stream[i:i + n]))
        i += n
    # Every intact frame arrives, in order, whatever garbage came before it.
    it = iter(got)
    missing = [f for f in intact if not any(g == f for g in it)]
    assert missing == []
    # Corrupted frames are rejected; CRC-16 lets through a corrupted frame about 2**-16 of
    # the time at most.
    false_accepts = len(got) - len(intact)
    assert 0 <= false_accepts <= max(1, corrupted // 2000)
    assert d.segments == stream.count(0)
    assert d.segments == d.idle_delimiters + d.frames_ok - d.resynced + sum(d.rejected.values())
    assert set(d.rejected) <= set(FRAME_ERROR_REASONS)
    assert {"crc", "cobs", "length", "overflow"} <= set(d.rejected)
    # Exactly one rejection per damaged segment (a segment that is not a whole intact frame),
    # less the rare damaged segment the CRC let through.
    good_bodies = {frame(*f)[:-1] for f in intact}
    damaged = sum(1 for seg in bytes(stream).split(b"\x00")[:-1]
                  if seg and seg not in good_bodies)
    assert damaged - false_accepts <= sum(d.rejected.values()) <= damaged
    assert damaged > corrupted // 2


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=300), st.integers(0, 9), st.integers(1, 31))
def test_deframer_finds_the_next_good_frame_after_any_garbage(garbage, kind, node):
    mt = TYPES[kind]
    node = node if not MESSAGES[mt].broadcast_ok or node % 2 else 0
    fields_rng = random.Random(kind * 1000 + node)
    spec = MESSAGES[mt]
    fields = {f.field_name: _random_value(fields_rng, f) for f in spec.fields()}
    if spec.has_param_value:
        fields["value"] = 1
        fields["param_id"] = 5
    payload = encode(mt, **fields)
    d = Deframer()
    got = d.feed(garbage + frame(mt, node, payload))
    assert got and got[-1] == (mt, node, payload)
    assert d.segments == d.idle_delimiters + d.frames_ok - d.resynced + sum(d.rejected.values())


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(TYPES), st.binary(max_size=12))
def test_decode_any_bytes_raises_only_frame_error(mt, data):
    try:
        decode(mt, data)
    except FrameError as exc:
        assert exc.reason in FRAME_ERROR_REASONS
