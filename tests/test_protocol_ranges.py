"""Decoders check documented ranges (issue 11): a received raw value outside the range the
encoder accepts is refused with FrameError "range" naming the message, the field, the value
and the range, by the construct path, the fast codec and the C codec alike; every raw value
inside the range decodes and encodes back to its own bytes.

The narrowed fields are read from the construct definitions (every field whose documented
raw range is narrower than its raw width, and every parameter of PARAM_WRITE /
PARAM_RESPONSE), so a new one is covered without editing this file.
"""

from __future__ import annotations

import ctypes
import struct

import construct as c
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_protocol import clib, fastcodec, messages
from firmware_protocol.enums import MessageType, ParamResult
from firmware_protocol.errors import FrameError
from firmware_protocol.fields import format_limit
from firmware_protocol.params import PARAMS

# COMMAND is the one fixed-layout message with a narrowed field (torque_ref_nm): seq, raw
# torque, flags, reserved.
_COMMAND = struct.Struct("<BiBH")
_PARAM = {MessageType.PARAM_WRITE: struct.Struct("<Bi"),
          MessageType.PARAM_RESPONSE: struct.Struct("<BBi")}
_NARROWED_PARAMS = [p for p in PARAMS.values() if p.raw_range() != (-(1 << 31), (1 << 31) - 1)]


def _narrowed_fixed_fields():
    out = []
    for spec in messages.MESSAGES.values():
        if spec.has_param_value:
            continue
        out += [(spec.type, f) for f in spec.fields() if f.kind in ("int", "scaled") and f.narrowed]
    return out


def test_the_narrowed_fields_are_the_documented_ones():
    assert [(mt.name, f.field_name) for mt, f in _narrowed_fixed_fields()] == [
        ("COMMAND", "torque_ref_nm")]
    assert len(_NARROWED_PARAMS) == 16  # all but the two position limits (full int32)


def _out_of_range(lo: int, hi: int) -> st.SearchStrategy[int]:
    below = [st.integers(-(1 << 31), lo - 1)] if lo > -(1 << 31) else []
    above = [st.integers(hi + 1, (1 << 31) - 1)] if hi < (1 << 31) - 1 else []
    return st.one_of(*below, *above)


def _c_decode(mt: MessageType, payload: bytes) -> str:
    raws = (ctypes.c_int64 * 8)()
    return clib.reason_name(clib.load().hgp_decode_raw(int(mt), payload, len(payload), raws))


def _expect_range(mt: MessageType, payload: bytes, field: str, unit: str, lo: str, hi: str):
    with pytest.raises(FrameError) as info:
        messages.decode(mt, payload)
    err = info.value
    assert err.reason == "range" and err.field == field
    assert str(err).startswith(f'field "{field}" of message "{mt.name}" holds ')
    suffix = f" {unit}" if unit else ""
    assert str(err).endswith(f", outside its range {lo} .. {hi}{suffix}")
    if mt in fastcodec.DECODERS:  # the hot path refuses it with the same text
        with pytest.raises(FrameError) as fast:
            fastcodec.DECODERS[mt](payload)
        assert (fast.value.reason, fast.value.field, str(fast.value)) == (
            "range", field, str(err))
    assert _c_decode(mt, payload) == "range"
    return err


@settings(max_examples=300, deadline=None)
@given(raw=_out_of_range(messages.TORQUE_REF_RAW_MIN, messages.TORQUE_REF_RAW_MAX),
       seq=st.integers(0, 255))
def test_command_torque_out_of_range_is_refused_naming_the_field(raw, seq):
    payload = _COMMAND.pack(seq, raw, 0, 0)
    err = _expect_range(MessageType.COMMAND, payload, "torque_ref_nm", "Nm", "-6.5536", "6.5535")
    assert f"(raw {raw})" in str(err)


@settings(max_examples=300, deadline=None)
@given(raw=st.integers(messages.TORQUE_REF_RAW_MIN, messages.TORQUE_REF_RAW_MAX),
       seq=st.integers(0, 255), flags=st.integers(0, 255))
def test_command_torque_in_range_round_trips_on_every_codec(raw, seq, flags):
    payload = _COMMAND.pack(seq, raw, flags, 0)
    got = fastcodec.decode_command(payload)
    assert got == (seq, raw * messages.TORQUE_REF_SCALE_NM, flags)
    assert messages.decode(MessageType.COMMAND, payload)["torque_ref_nm"] == got[1]
    assert fastcodec.encode_command(*got) == payload
    assert _c_decode(MessageType.COMMAND, payload) == "ok"


def _param_payload(mt: MessageType, pid: int, raw: int) -> bytes:
    if mt == MessageType.PARAM_WRITE:
        return _PARAM[mt].pack(pid, raw)
    return _PARAM[mt].pack(pid, int(ParamResult.OK), raw)


@settings(max_examples=400, deadline=None)
@given(mt=st.sampled_from(list(_PARAM)), p=st.sampled_from(_NARROWED_PARAMS), data=st.data())
def test_param_value_out_of_range_is_refused_naming_the_parameter(mt, p, data):
    lo, hi = p.raw_range()
    raw = data.draw(_out_of_range(lo, hi))
    payload = _param_payload(mt, int(p.id), raw)
    err = _expect_range(mt, payload, p.name, p.unit, format_limit(p.lo), format_limit(p.hi))
    assert (f"(raw {raw})" in str(err)) == (p.scale is not None)


@settings(max_examples=400, deadline=None)
@given(mt=st.sampled_from(list(_PARAM)), p=st.sampled_from(list(PARAMS.values())),
       data=st.data())
def test_param_value_in_range_round_trips(mt, p, data):
    lo, hi = p.raw_range()
    raw = data.draw(st.integers(lo, hi))
    payload = _param_payload(mt, int(p.id), raw)
    d = messages.decode(mt, payload)
    assert d["value"] == (raw if p.scale is None else raw * p.scale)
    assert messages.encode(mt, **d) == payload
    assert _c_decode(mt, payload) == "ok"


def test_unknown_parameter_ids_still_carry_any_value():
    # an id this version lacks (a newer minor's parameter) decodes to its raw int32
    payload = _param_payload(MessageType.PARAM_RESPONSE, 0x7F, -(1 << 31))
    assert messages.decode(MessageType.PARAM_RESPONSE, payload)["value"] == -(1 << 31)
    assert _c_decode(MessageType.PARAM_RESPONSE, payload) == "ok"


def test_every_narrowed_field_is_checked_by_construct_at_its_exact_limits():
    # one raw step each side of each limit: in accepted, out refused (no off-by-one)
    for mt, f in _narrowed_fixed_fields():
        assert isinstance(f.subcon, c.FormatField)
        for raw, ok in ((f.raw_min, True), (f.raw_max, True), (f.raw_min - 1, False),
                        (f.raw_max + 1, False)):
            payload = _COMMAND.pack(1, raw, 0, 0)
            if ok:
                messages.decode(mt, payload)
            else:
                with pytest.raises(FrameError, match="range"):
                    messages.decode(mt, payload)
