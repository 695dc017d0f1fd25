"""CAN ids, frame decoding with python-can messages, and the cantools DBC."""

from __future__ import annotations

import can
import cantools
import pytest
from _protocol_strategies import any_message
from hypothesis import given, settings

from firmware_protocol import dbc
from firmware_protocol.can_ids import (
    NODE_ID_MAX,
    CanFrameCounter,
    can_id,
    message_for_frame,
    parse_can_id,
)
from firmware_protocol.enums import MessageType
from firmware_protocol.errors import EncodeError, FrameError
from firmware_protocol.messages import MESSAGES, decode, encode
from firmware_protocol.params import param_spec


def test_id_scheme():
    assert can_id(MessageType.COMMAND, 1) == 0x061
    assert can_id(MessageType.TELEMETRY, 1) == 0x081
    assert can_id(MessageType.STATE_CONTROL, 0) == 0x020
    assert can_id(MessageType.IDENTITY, 31) == 0x15F
    ids = {can_id(mt, n) for mt in MessageType for n in range(1, NODE_ID_MAX + 1)}
    assert len(ids) == len(MessageType) * 31  # no collisions
    assert max(ids) < 0x7F0  # CAN 2.0A forbids 0x7F0..0x7FF
    # Priority: quick stop beats faults beats the cyclic pair beats everything else.
    order = sorted(MessageType, key=lambda mt: can_id(mt, 31))
    assert order[:4] == [MessageType.STATE_CONTROL, MessageType.FAULT_REPORT,
                         MessageType.COMMAND, MessageType.TELEMETRY]
    for mt in MessageType:
        for node in range(1, 32):
            assert parse_can_id(can_id(mt, node)) == (mt, node)


def test_id_errors():
    with pytest.raises(EncodeError, match="node id must be an integer 1..31"):
        can_id(MessageType.COMMAND, 32)
    with pytest.raises(EncodeError, match="COMMAND cannot be broadcast"):
        can_id(MessageType.COMMAND, 0)
    for bad in (0x7E1, 0x001, 0x800, -1, 0x080):
        with pytest.raises(FrameError) as info:
            parse_can_id(bad)
        assert info.value.reason == "unknown_id"


def test_message_for_python_can_message():
    payload = encode(MessageType.COMMAND, seq=9, torque_ref_nm=-0.5)
    msg = can.Message(arbitration_id=can_id(MessageType.COMMAND, 3), data=payload,
                      is_extended_id=False)
    mt, node, fields = message_for_frame(msg.arbitration_id, msg.data)
    assert (mt, node) == (MessageType.COMMAND, 3)
    assert fields["seq"] == 9 and fields["torque_ref_nm"] == pytest.approx(-0.5)
    with pytest.raises(FrameError) as info:
        message_for_frame(msg.arbitration_id, bytes(msg.data[:7]))
    assert info.value.reason == "length"


def test_frame_counter_counts_by_reason():
    counter = CanFrameCounter()
    good = encode(MessageType.COMMAND, seq=1, torque_ref_nm=0.0)
    assert counter.accept(can_id(MessageType.COMMAND, 1), good) is not None
    assert counter.accept(0x7E5, good) is None
    assert counter.accept(can_id(MessageType.COMMAND, 1), good[:4]) is None
    assert counter.accept(can_id(MessageType.COMMAND, 1), good, is_extended_id=True) is None
    assert counter.frames_ok == 1
    assert counter.rejected == {"unknown_id": 2, "length": 1}


def test_shipped_dbc_is_current():
    assert dbc.dbc_is_current(), "run 'hil protocol dbc' and commit the DBC"


_DB = cantools.database.load_file(str(dbc.DBC_PATH))  # strict: overlapping signals refused


def as_dbc_signals(mt: MessageType, ours: dict) -> dict:
    """Our decoded fields as the DBC names them: each flags field as one signal per bit,
    the parameter value under the parameter's name (or value_raw for an unknown id)."""
    out = dict(ours)
    for f in MESSAGES[mt].fields():
        if f.kind == "flags":
            v = int(out.pop(f.field_name))
            names = {m.value.bit_length() - 1: m.name.lower() for m in f.flags}
            for bit in range(f.bits):
                out[f"{f.field_name}_{names.get(bit, f'bit{bit}')}"] = (v >> bit) & 1
    if MESSAGES[mt].has_param_value:
        spec = param_spec(out["param_id"])
        out[spec.name if spec is not None else "value_raw"] = out.pop("value")
    return out


@settings(max_examples=600, deadline=None)
@given(any_message())
def test_cantools_decodes_our_frames_to_the_same_values(msg):
    mt, fields = msg
    frame_id = can_id(mt, dbc.DEFAULT_NODE_ID)
    payload = encode(mt, **fields)
    ours = as_dbc_signals(mt, decode(mt, payload))
    theirs = _DB.decode_message(frame_id, payload, decode_choices=False)
    assert set(theirs) == set(ours)
    for key, value in ours.items():
        assert theirs[key] == pytest.approx(float(value), abs=1e-9), key
    # And cantools encodes those values back to our exact bytes.
    assert _DB.encode_message(frame_id, theirs, scaling=True) == payload


def test_dbc_cycle_times_status_bits_and_default_multiplexer():
    tel = _DB.get_message_by_name("TELEMETRY")
    hb = _DB.get_message_by_name("HEARTBEAT")
    assert _DB.get_message_by_name("COMMAND").cycle_time == 1 and tel.cycle_time == 1
    assert hb.cycle_time == 100  # heartbeat_period_ms default
    assert _DB.get_message_by_name("STATE_CONTROL").cycle_time is None
    bits = {s.name: s.start for s in tel.signals if s.length == 1}
    assert bits["status_enabled"] == 24 and bits["status_fault"] == 25
    assert bits["status_warning"] == 29 and bits["status_bit6"] == 30
    # a parameter id this version does not define (48) decodes as value_raw
    payload = encode(MessageType.PARAM_RESPONSE, param_id=48, result=1, value=-7)
    got = _DB.decode_message(can_id(MessageType.PARAM_RESPONSE, 1), payload, decode_choices=False)
    assert got == {"param_id": 48, "result": 1, "value_raw": -7}


def test_dbc_for_another_node(tmp_path):
    path = dbc.write_dbc(tmp_path / "n5.dbc", node_id=5)
    db = cantools.database.load_file(str(path))
    assert db.get_message_by_name("COMMAND").frame_id == can_id(MessageType.COMMAND, 5)
    assert dbc.dbc_is_current(path, node_id=5) and not dbc.dbc_is_current(path, node_id=1)
    sig = db.get_message_by_name("COMMAND").get_signal_by_name("torque_ref_nm")
    assert (sig.scale, sig.minimum, sig.maximum, sig.unit) == (1e-6, -6.5536, 6.5535, "Nm")


@pytest.mark.timeout(10)
def test_cyclic_exchange_over_python_can_virtual_bus():
    from firmware_protocol import fastcodec

    host = can.Bus(interface="virtual", channel="protocol-test", receive_own_messages=False)
    amp = can.Bus(interface="virtual", channel="protocol-test", receive_own_messages=False)
    try:
        counter = CanFrameCounter()
        for seq in range(1, 40):
            host.send(can.Message(arbitration_id=can_id(MessageType.COMMAND, 2),
                                  data=fastcodec.encode_command(seq, seq * 0.01),
                                  is_extended_id=False))
            rx = amp.recv(timeout=1.0)
            mt, node, fields = counter.accept(rx.arbitration_id, rx.data)
            assert (mt, node, fields["seq"]) == (MessageType.COMMAND, 2, seq)
            amp.send(can.Message(arbitration_id=can_id(MessageType.TELEMETRY, 2),
                                 data=fastcodec.encode_telemetry(seq * 100, fields[
                                     "torque_ref_nm"], 1, fields["seq"], seq * 1000),
                                 is_extended_id=False))
            rx = host.recv(timeout=1.0)
            enc, torque, status, echo, t_us = fastcodec.decode_telemetry(rx.data)
            assert (enc, status, echo, t_us) == (seq * 100, 1, seq, seq * 1000)
            assert torque == pytest.approx(seq * 0.01, abs=5e-5)
        # A frame for an unknown function code is counted, not raised.
        host.send(can.Message(arbitration_id=0x7C2, data=bytes(8), is_extended_id=False))
        rx = amp.recv(timeout=1.0)
        assert counter.accept(rx.arbitration_id, rx.data) is None
        assert counter.frames_ok == 39 and counter.rejected == {"unknown_id": 1}
    finally:
        host.shutdown()
        amp.shutdown()
