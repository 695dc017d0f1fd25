"""Message catalog: round trips over every message, exact error texts, enums, state machine,
versioning rule."""

from __future__ import annotations

import construct as c
import pytest
from _protocol_strategies import any_message, wire_value
from hypothesis import given, settings

import firmware_protocol as fp
from firmware_protocol import messages
from firmware_protocol.enums import (
    FAULT_MEANINGS,
    DeviceState,
    FaultCode,
    MessageType,
    ParamId,
    StateCommand,
    StatusBits,
)
from firmware_protocol.errors import EncodeError, FrameError, ProtocolError, VersionError
from firmware_protocol.params import PARAMS
from firmware_protocol.state_machine import TRANSITIONS, next_state
from firmware_protocol.version import check_version


def _field(spec, name, fields):
    if name == "value":
        switch = next(sc.subcon for sc in spec.struct.subcons if isinstance(sc.subcon, c.Switch))
        return switch.cases.get(int(fields["param_id"]), switch.default)
    return next(f for f in spec.fields() if f.field_name == name)


@settings(max_examples=600, deadline=None)
@given(any_message())
def test_round_trip_every_message(msg):
    mt, fields = msg
    spec = messages.MESSAGES[mt]
    payload = messages.encode(mt, **fields)
    assert len(payload) == spec.size == messages.message_size(mt)
    decoded = messages.decode(mt, payload)
    assert set(decoded) == set(fields)
    for name, value in fields.items():
        f = _field(spec, name, fields)
        expected = wire_value(f, value)
        if f.kind == "scaled":
            assert decoded[name] == pytest.approx(value, abs=f.scale / 2 + 1e-12)
            assert decoded[name] == pytest.approx(expected, abs=1e-12)
        else:
            assert decoded[name] == expected
    # Bytes -> values -> bytes is exact.
    assert messages.encode(mt, **decoded) == payload


def test_every_message_type_is_defined_and_fits_classic_can():
    assert set(messages.MESSAGES) == set(MessageType)
    assert all(s.size <= 8 for s in messages.MESSAGES.values())
    assert messages.MESSAGES[MessageType.COMMAND].size == 8
    assert messages.MESSAGES[MessageType.TELEMETRY].size == 8


def test_known_layout_bytes():
    # seq 1, torque 1.5 Nm = 1_500_000 uNm = 0x0016E360 little-endian, flags 0, reserved 0.
    assert messages.encode(MessageType.COMMAND, seq=1, torque_ref_nm=1.5).hex() == (
        "0160e31600000000"
    )
    # encoder 6750 = 0x1A5E; word = (12345 << 15) | (1 << 8) | 1; time 1000 = 0x03E8.
    payload = messages.encode(
        MessageType.TELEMETRY, encoder_count=6750, torque_meas_nm=1.2345,
        status=StatusBits.ENABLED, seq_echo=1, device_time_us=1000,
    )
    word = (12345 << 15) | (1 << 8) | 1
    assert payload == bytes.fromhex("5e1a") + word.to_bytes(4, "little") + bytes.fromhex("e803")


def test_encode_error_texts_exact():
    cases = [
        (dict(seq=1, torque_ref_nm=7.0),
         'Expected field "torque_ref_nm" value less than or equal to 6.5535 Nm in message '
         '"COMMAND", but got 7.0.'),
        (dict(seq=1, torque_ref_nm=-6.6),
         'Expected field "torque_ref_nm" value greater than or equal to -6.5536 Nm in message '
         '"COMMAND", but got -6.6.'),
        (dict(seq=1, torque_ref_nm=float("nan")),
         'Expected field "torque_ref_nm" value to be a finite number in message "COMMAND", '
         "but got nan."),
        (dict(seq=1, torque_ref_nm="1.0"),
         'Expected field "torque_ref_nm" value to be a number in message "COMMAND", '
         "but got '1.0'."),
        (dict(seq=1.5, torque_ref_nm=1.0),
         'Expected field "seq" value to be an integer in message "COMMAND", but got 1.5.'),
        (dict(seq=1, torque_ref_nm=0.0, flags=256),
         'Expected field "flags" value less than or equal to 255 in message "COMMAND", '
         "but got 256."),
        (dict(seq=1), 'Message "COMMAND" is missing field(s): torque_ref_nm.'),
        (dict(seq=1, torque_ref_nm=0.0, torque=2),
         "Message \"COMMAND\" has no field 'torque'; its fields are: seq, torque_ref_nm, flags."),
    ]
    for fields, text in cases:
        with pytest.raises(EncodeError) as info:
            messages.encode(MessageType.COMMAND, **fields)
        assert str(info.value) == text
        assert isinstance(info.value, ValueError) and isinstance(info.value, ProtocolError)


def test_param_value_range_uses_the_parameter_name_and_unit():
    with pytest.raises(EncodeError) as info:
        messages.encode(MessageType.PARAM_WRITE, param_id=ParamId.TORQUE_LIMIT_NM, value=9.0)
    assert str(info.value) == (
        'Expected field "torque_limit_nm" value less than or equal to 6.5535 Nm in message '
        '"PARAM_WRITE", but got 9.0.'
    )
    with pytest.raises(EncodeError, match='"watchdog_timeout_us" value greater than or equal '
                       'to 100 us'):
        messages.encode(MessageType.PARAM_WRITE, param_id="WATCHDOG_TIMEOUT_US", value=5)


def test_strict_enum_refused_both_ways():
    with pytest.raises(EncodeError) as info:
        messages.encode(MessageType.STATE_CONTROL, command=7)
    assert str(info.value) == (
        'Expected field "command" value to be one of DISABLE=0, ENABLE=1, FAULT_RESET=2, '
        'QUICK_STOP=3 in message "STATE_CONTROL", but got 7.'
    )
    with pytest.raises(FrameError) as finfo:
        messages.decode(MessageType.HEARTBEAT, bytes([3]) + bytes(7))
    assert finfo.value.reason == "range"
    assert messages.encode(MessageType.STATE_CONTROL, command="QUICK_STOP") == b"\x03"


def test_lenient_enums_pass_unknown_codes_from_newer_minor_versions():
    payload = bytes([0x42, 2]) + bytes(6)
    d = messages.decode(MessageType.FAULT_REPORT, payload)
    assert d["fault_code"] == 0x42 and not isinstance(d["fault_code"], FaultCode)
    assert fp.fault_meaning(0x42) == (
        "unknown fault code 66 (defined by a newer protocol minor version?)"
    )
    d = messages.decode(MessageType.PARAM_RESPONSE, bytes([0x30, 1]) + (-5).to_bytes(4, "little",
                        signed=True))
    assert d == {"param_id": 0x30, "result": fp.ParamResult.UNKNOWN_PARAM, "value": -5}


def test_decode_rejects_wrong_length_and_reserved_bits():
    with pytest.raises(FrameError) as info:
        messages.decode(MessageType.COMMAND, bytes(7))
    assert info.value.reason == "length"
    assert str(info.value) == 'message "COMMAND" is 8 bytes, got 7'
    with pytest.raises(FrameError) as info:
        messages.decode(MessageType.COMMAND, bytes(6) + b"\x00\x80")
    assert info.value.reason == "reserved"


def test_every_fault_code_has_a_meaning_and_latching_set_is_sane():
    for code in FaultCode:
        assert FAULT_MEANINGS[code] and FAULT_MEANINGS[code][0].islower()
        assert fp.fault_meaning(int(code)) == FAULT_MEANINGS[code]
    needed = {"WATCHDOG_TIMEOUT", "TORQUE_LIMIT", "POSITION_LIMIT", "ENCODER_FAULT",
              "OVERCURRENT", "OVERTEMPERATURE", "PROTOCOL_ERROR", "COMMAND_NOT_ENABLED"}
    assert needed <= {c.name for c in FaultCode}
    assert FaultCode.PROTOCOL_ERROR not in fp.LATCHING_FAULTS
    assert FaultCode.COMMAND_NOT_ENABLED not in fp.LATCHING_FAULTS
    assert FaultCode.WATCHDOG_TIMEOUT in fp.LATCHING_FAULTS


def test_param_table_covers_the_required_parameters_and_defaults_encode():
    names = {p.name for p in PARAMS.values()}
    assert {"watchdog_timeout_us", "torque_limit_nm", "position_limit_min_counts",
            "position_limit_max_counts", "telemetry_divider", "vendor_id", "product_id",
            "serial_number", "firmware_version", "protocol_version"} <= names
    for p in PARAMS.values():
        payload = messages.encode(MessageType.PARAM_WRITE, param_id=p.id, value=p.default)
        assert messages.decode(MessageType.PARAM_WRITE, payload)["value"] == pytest.approx(
            p.default, abs=1e-9)


def test_state_machine_transitions():
    D, E, F = DeviceState.DISABLED, DeviceState.ENABLED, DeviceState.FAULT
    assert next_state(D, StateCommand.ENABLE) == E
    assert next_state(E, StateCommand.DISABLE) == D
    assert next_state(E, StateCommand.QUICK_STOP) == D
    assert next_state(F, StateCommand.FAULT_RESET) == D
    assert next_state(F, StateCommand.ENABLE) == F  # reset first
    assert next_state(F, StateCommand.QUICK_STOP) == F
    assert next_state(D, StateCommand.ENABLE, fault_active=FaultCode.OVERTEMPERATURE) == F
    assert next_state(F, StateCommand.FAULT_RESET, fault_active=FaultCode.ENCODER_FAULT) == F
    for t in TRANSITIONS:
        if t.trigger in StateCommand.__members__:
            assert next_state(t.source, StateCommand[t.trigger]) == t.target
    assert {t.name for t in TRANSITIONS} == {"enable", "disable", "quick_stop", "fault",
                                             "fault_reset"}


def test_versioning_rule():
    check_version(fp.PROTOCOL_VERSION_MAJOR, fp.PROTOCOL_VERSION_MINOR)
    check_version(fp.PROTOCOL_VERSION_MAJOR, fp.PROTOCOL_VERSION_MINOR + 5)  # newer minor: ok
    with pytest.raises(VersionError) as info:
        check_version(fp.PROTOCOL_VERSION_MAJOR + 1, 0)
    assert str(info.value) == (
        "device speaks protocol 2.0, this host speaks 1.0: major versions differ, so message "
        "layouts differ; update the host software"
    )
    with pytest.raises(VersionError, match="update the device firmware"):
        check_version(0, 9)
    with pytest.raises(VersionError, match="unknown protocol feature"):
        check_version(1, 0, required_features=("teleportation",))
    check_version(1, 0, required_features=("cyclic", "params"))


def test_public_api_names():
    for name in ["PROTOCOL_VERSION_MAJOR", "PROTOCOL_VERSION_MINOR", "ProtocolError",
                 "FrameError", "EncodeError", "MessageType", "DeviceState", "StateCommand",
                 "FaultCode", "fault_meaning", "StatusBits", "ParamId"]:
        assert hasattr(fp, name), name
    assert {m.name for m in fp.DeviceState} == {"DISABLED", "ENABLED", "FAULT"}
    assert {m.name for m in fp.StateCommand} == {"ENABLE", "DISABLE", "FAULT_RESET",
                                                 "QUICK_STOP"}
    assert issubclass(fp.FrameError, fp.ProtocolError)
    assert issubclass(fp.EncodeError, ValueError)
    assert issubclass(fp.LinkBudgetError, fp.ProtocolError)
    with pytest.raises(ValueError):
        FrameError("x", "not-a-reason")


def test_decoded_extremes_encode_back_to_their_bytes():
    # 65535 * 1e-4 is 6.5535000000000005 in binary floating point: still accepted.
    top = (65535 << 15).to_bytes(4, "little", signed=True)
    payload = bytes(2) + top + bytes(2)
    d = messages.decode(MessageType.TELEMETRY, payload)
    assert d["torque_meas_nm"] > 6.5535
    assert messages.encode(MessageType.TELEMETRY, **d) == payload
    low = messages.encode(MessageType.COMMAND, seq=0, torque_ref_nm=-6.5536)
    assert messages.encode(MessageType.COMMAND, **messages.decode(MessageType.COMMAND, low)) == low
    # Just past half a step beyond the limit is refused.
    with pytest.raises(EncodeError, match="less than or equal to 6.5535 Nm"):
        messages.encode(MessageType.TELEMETRY, encoder_count=0, torque_meas_nm=6.55356,
                        status=0, seq_echo=0, device_time_us=0)
