"""The generated struct codec is byte-identical to the construct definitions."""

from __future__ import annotations

import pytest
from _protocol_strategies import message_fields
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_protocol import fastcodec, messages
from firmware_protocol.enums import MessageType, StatusBits
from firmware_protocol.errors import EncodeError, FrameError

FAST_TYPES = sorted(fastcodec.ENCODERS)


def test_fast_codec_covers_every_fixed_layout_message():
    assert set(FAST_TYPES) == {
        mt for mt, s in messages.MESSAGES.items() if not s.has_param_value
    }
    assert MessageType.COMMAND in FAST_TYPES and MessageType.TELEMETRY in FAST_TYPES


@st.composite
def fast_message(draw):
    mt = draw(st.sampled_from(FAST_TYPES))
    return mt, draw(message_fields(mt))


@settings(max_examples=1500, deadline=None)
@given(fast_message())
def test_encode_byte_identical_to_construct(msg):
    mt, fields = msg
    args = [fields[n] for n in fastcodec.FIELD_NAMES[mt]]
    fast = fastcodec.ENCODERS[mt](*args)
    assert fast == messages.encode(mt, **fields)
    # Decoding gives the construct path's values exactly (floats bit for bit).
    slow = messages.decode(mt, fast)
    assert fastcodec.DECODERS[mt](fast) == tuple(slow[n] for n in fastcodec.FIELD_NAMES[mt])


@settings(max_examples=1500, deadline=None)
@given(st.sampled_from(FAST_TYPES), st.binary(min_size=0, max_size=10))
def test_decode_of_arbitrary_bytes_agrees_with_construct(mt, data):
    try:
        slow = messages.decode(mt, data)
    except FrameError as exc:
        with pytest.raises(FrameError) as info:
            fastcodec.DECODERS[mt](data)
        assert info.value.reason == exc.reason
        return
    fast = fastcodec.DECODERS[mt](data)
    assert fast == tuple(slow[n] for n in fastcodec.FIELD_NAMES[mt])


@settings(max_examples=500, deadline=None)
@given(
    st.sampled_from(FAST_TYPES),
    st.data(),
)
def test_bad_values_raise_the_same_encode_error(mt, data):
    fields = data.draw(message_fields(mt))
    names = fastcodec.FIELD_NAMES[mt]
    if not names:
        return
    name = data.draw(st.sampled_from(names))
    fields[name] = data.draw(st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(-(1 << 70), 1 << 70),
        st.text(max_size=3),
        st.none(),
    ))
    try:
        expected = messages.encode(mt, **fields)
    except EncodeError as exc:
        with pytest.raises(EncodeError) as info:
            fastcodec.ENCODERS[mt](*[fields[n] for n in names])
        assert str(info.value) == str(exc)
    else:
        assert fastcodec.ENCODERS[mt](*[fields[n] for n in names]) == expected


def test_cyclic_api_signatures_and_values():
    p = fastcodec.encode_command(1, 1.5)
    assert p.hex() == "0160e31600000000" and len(p) == 8
    assert fastcodec.decode_command(p) == (1, 1.5, 0)
    assert fastcodec.decode_command(fastcodec.encode_command(300, -0.25, flags=1)) == (
        44, -0.25, 1)
    t = fastcodec.encode_telemetry(6750 + 65536, 1.2345, int(StatusBits.ENABLED), 257, 70000)
    enc, torque, status, seq, time_us = fastcodec.decode_telemetry(t)
    assert (enc, status, seq, time_us) == (6750, 1, 1, 70000 - 65536)
    assert torque == pytest.approx(1.2345, abs=1e-12)
    assert fastcodec.ENCODER_COUNT_MODULUS == 65536
    assert fastcodec.SEQ_MODULUS == 256
    assert fastcodec.DEVICE_TIME_MODULUS_US == 65536


def test_cyclic_encode_errors_exact():
    with pytest.raises(EncodeError) as info:
        fastcodec.encode_command(1, 6.6)
    assert str(info.value) == (
        'Expected field "torque_ref_nm" value less than or equal to 6.5535 Nm in message '
        '"COMMAND", but got 6.6.'
    )
    with pytest.raises(EncodeError) as info:
        fastcodec.encode_telemetry(0, 0.0, 128, 0, 0)
    assert str(info.value) == (
        'Expected field "status" value less than or equal to 127 in message "TELEMETRY", '
        "but got 128."
    )
    with pytest.raises(EncodeError, match="finite number"):
        fastcodec.encode_command(1, float("inf"))


def test_decode_errors():
    with pytest.raises(FrameError) as info:
        fastcodec.decode_telemetry(bytes(7))
    assert info.value.reason == "length"
    assert str(info.value) == 'message "TELEMETRY" is 8 bytes, got 7'
    with pytest.raises(FrameError) as info:
        fastcodec.decode_command(bytes(7) + b"\x01")
    assert info.value.reason == "reserved"
    with pytest.raises(FrameError) as info:
        fastcodec.DECODERS[MessageType.HEARTBEAT](bytes([9]) + bytes(7))
    assert info.value.reason == "range"


def test_generated_code_uses_struct_only():
    for src in fastcodec.SOURCES.values():
        assert "construct" not in src and "build(" not in src and "parse(" not in src
    # The command encoder's fast path is one struct pack (no per-field packing); its bytes
    # equal the construct layout's (test_cyclic_api_signatures_and_values, the vectors).
    src = fastcodec.SOURCES[MessageType.COMMAND]
    assert src.count("_pack(") == 1 and "return _pack(" in src
    assert len(fastcodec.encode_command(1, 0.5)) == messages.MESSAGES[MessageType.COMMAND].size == 8


@settings(max_examples=2000, deadline=None)
@given(st.sampled_from([256, 65536, 1 << 24]), st.integers(-(1 << 30), 1 << 30),
       st.data())
def test_unwrap_delta_recovers_true_difference(modulus, start, data):
    delta = data.draw(st.integers(-(modulus // 2), modulus // 2 - 1))
    old_raw = start % modulus
    new_raw = (start + delta) % modulus
    assert fastcodec.unwrap_delta(new_raw, old_raw, modulus) == delta


def test_unwrap_accumulates_an_encoder_through_many_wraps():
    true_count = 0
    unwrapped = 0
    last = 0
    for step in [30000, 30000, 30000, -32000, -32000, -32000, -32000, 12345] * 10:
        true_count += step
        raw = fastcodec.decode_telemetry(
            fastcodec.encode_telemetry(true_count, 0.0, 0, 0, 0))[0]
        unwrapped += fastcodec.unwrap_delta(raw, last, fastcodec.ENCODER_COUNT_MODULUS)
        last = raw
    assert unwrapped == true_count


def _synthetic_spec():
    """A layout unlike any real message (signed middle bit field, reserved bits inside a
    word, scaled 16-bit field) to show the generator is generic."""
    import construct as c

    from firmware_protocol.fields import (
        BitWord,
        IntField,
        ModularField,
        ReservedField,
        ScaledField,
    )
    from firmware_protocol.messages import _f, _message

    return _message(
        MessageType.IDENTITY, "host->device", "synthetic", "test only",
        _f(ScaledField(c.Int16sl, "a_nm", scale=0.001, unit="Nm", raw_lo=-30000,
                       raw_hi=30000)),
        "_word0" / BitWord(  # bits 31-24 b, 23-14 c_rad, 13-12 reserved, 11-0 d
            _f(ModularField(c.BitsInteger(8), "b")),
            _f(ScaledField(c.BitsInteger(10, signed=True), "c_rad", scale=0.01, unit="rad")),
            _f(ReservedField(c.BitsInteger(2), "reserved")),
            _f(IntField(c.BitsInteger(12, signed=True), "d", lo=-1000, hi=1000)),
        ),
        _f(IntField(c.Int16ul, "e")),
    )


def test_generator_is_generic_over_layouts():
    from _protocol_strategies import field_values

    from firmware_protocol import messages as m

    spec = _synthetic_spec()
    enc, dec, src = fastcodec._Gen(spec).build()
    assert spec.size == 8 and "_unpack(payload)" in src
    names = [f.field_name for f in spec.fields()]
    assert names == ["a_nm", "b", "c_rad", "d", "e"]

    @settings(max_examples=800, deadline=None)
    @given(st.fixed_dictionaries({f.field_name: field_values(f) for f in spec.fields()}))
    def check(fields):
        obj = m._nest(spec, fields)
        slow = spec.struct.build(obj)
        assert enc(*[fields[n] for n in names]) == slow
        parsed = spec.struct.parse(slow)
        flat = {k: v for k, v in parsed.items() if k != "_io" and not k.startswith("_word")}
        flat.update({k: v for k, v in parsed["_word0"].items()
                     if k not in ("_io", "reserved")})
        assert dec(slow) == tuple(flat[n] for n in names)

    check()
    # Reserved bits inside the word are checked by the fast decoder too.
    good = enc(0.0, 0, 0.0, 0, 0)
    bad = bytearray(good)
    bad[3] |= 0x10  # word bit 12: reserved
    with pytest.raises(FrameError):
        dec(bytes(bad))
