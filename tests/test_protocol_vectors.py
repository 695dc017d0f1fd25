"""Golden vectors: the shipped file is current and every case holds on every codec."""

from __future__ import annotations

import cantools
import pytest

from firmware_protocol import dbc, fastcodec, vectors
from firmware_protocol.can_ids import can_id, message_for_frame
from firmware_protocol.enums import MessageType
from firmware_protocol.errors import FrameError
from firmware_protocol.messages import decode, encode
from firmware_protocol.serial_framing import Deframer, frame, parse_frame

GOLDEN = vectors.load_vectors()


def test_shipped_vectors_are_current():
    assert vectors.vectors_are_current(), "run 'hil protocol vectors' and commit the file"


def test_vectors_cover_every_message_and_every_reject_reason_listed():
    assert {c["message"] for c in GOLDEN["accept"]} == {m.name for m in MessageType}
    assert len(GOLDEN["accept"]) >= 60
    assert {c["reason"] for c in GOLDEN["reject_serial"]} == {
        "crc", "cobs", "unknown_type", "node_id", "length"}


def _value(case_field):
    return case_field["value"]


@pytest.mark.parametrize("case", GOLDEN["accept"], ids=lambda c: c["name"])
def test_accept_case(case):
    mt = MessageType[case["message"]]
    payload = bytes.fromhex(case["payload_hex"])
    node = case["node_id"]
    assert case["type"] == int(mt)
    assert int(case["can_id"], 16) == can_id(mt, node)
    # CAN: id + payload decode to the listed values.
    got_mt, got_node, fields = message_for_frame(int(case["can_id"], 16), payload)
    assert (got_mt, got_node) == (mt, node)
    assert set(fields) == set(case["fields"])
    for key, entry in case["fields"].items():
        value = fields[key]
        expected = entry["value"]
        if isinstance(expected, str):
            assert value.name == expected
        elif isinstance(expected, float):
            assert value == pytest.approx(expected, abs=1e-12)
        else:
            assert int(value) == expected
    # The listed values encode to exactly these bytes.
    assert encode(mt, **fields) == payload
    # Serial: the full frame is exact and parses back.
    wire = bytes.fromhex(case["serial_frame_hex"])
    assert frame(mt, node, payload) == wire
    assert parse_frame(wire[:-1]) == (mt, node, payload)
    # Fast codec, where there is one.
    if mt in fastcodec.DECODERS:
        names = fastcodec.FIELD_NAMES[mt]
        assert fastcodec.ENCODERS[mt](*[fields[n] for n in names]) == payload
        assert fastcodec.DECODERS[mt](payload) == tuple(fields[n] for n in names)


def test_accept_cases_raw_values_match_the_bits():
    # Raw integers are what a C decoder sees before scaling: check two by hand.
    by_name = {c["name"]: c for c in GOLDEN["accept"]}
    cmd = by_name["command_min"]["fields"]
    assert cmd["torque_ref_nm"]["raw"] == -6_553_600
    tel = by_name["telemetry_enabled"]["fields"]
    assert tel["torque_meas_nm"]["raw"] == 12345 and tel["encoder_count"]["raw"] == 6750
    assert tel["status"]["flags"] == ["ENABLED"]


def test_all_accept_cases_through_cantools():
    """Every golden vector, of every node, unknown parameter included, decodes with the
    shipped DBC (by message name: one DBC lists one node's ids, the layout is the same) to
    the vector's values, and encodes back to its bytes."""
    from test_protocol_can import as_dbc_signals

    db = cantools.database.load_file(str(dbc.DBC_PATH))
    for case in GOLDEN["accept"]:
        mt = MessageType[case["message"]]
        payload = bytes.fromhex(case["payload_hex"])
        got = db.decode_message(case["message"], payload, decode_choices=False)
        # enums by their raw number (decode_choices=False), the rest in physical units
        want = as_dbc_signals(mt, {k: e["raw"] if isinstance(e["value"], str) else e["value"]
                                   for k, e in case["fields"].items()})
        assert set(got) == set(want), case["name"]
        for name, value in want.items():
            assert got[name] == pytest.approx(float(value), abs=1e-9), (case["name"], name)
        assert db.encode_message(case["message"], got, scaling=True) == payload, case["name"]
        assert set(decode(mt, payload)) == set(case["fields"])


@pytest.mark.parametrize("case", GOLDEN["reject_serial"], ids=lambda c: c["name"])
def test_reject_serial_case(case):
    wire = bytes.fromhex(case["serial_frame_hex"])
    with pytest.raises(FrameError) as info:
        parse_frame(wire[:-1])
    assert info.value.reason == case["reason"]
    d = Deframer()
    assert d.feed(wire) == []
    assert d.rejected[case["reason"]] == 1


@pytest.mark.parametrize("case", GOLDEN["reject_can"], ids=lambda c: c["name"])
def test_reject_can_case(case):
    with pytest.raises(FrameError) as info:
        message_for_frame(int(case["can_id"], 16), bytes.fromhex(case["payload_hex"]))
    assert info.value.reason == case["reason"]
    if "field" in case:  # a value out of its documented range: the error names the field
        assert info.value.field == case["field"]
        assert f'field "{case["field"]}" of message' in str(info.value)


def test_reject_vectors_cover_every_narrowed_range():
    # one vector at least per message whose decoder checks a documented range
    assert {c["field"] for c in GOLDEN["reject_can"] if "field" in c} == {
        "torque_ref_nm", "control_period_us", "watchdog_timeout_us", "torque_limit_nm"}
