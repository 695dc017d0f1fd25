"""Golden test vectors: hex frames with their decoded meaning, for a C implementation.

``firmware_protocol/vectors/golden.json`` is generated from the definitions by
``hil protocol vectors`` (``--check`` fails if it is stale). Each accepted case gives the
message, node, CAN id, payload, full serial frame and every field's value, unit and raw
integer; each rejected case gives bytes a receiver must refuse and the FrameError reason.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import construct as c

from firmware_protocol.can_ids import can_id
from firmware_protocol.enums import (
    CommandFlags,
    DeviceState,
    FaultCode,
    MessageType,
    ParamId,
    ParamResult,
    StateCommand,
    StatusBits,
)
from firmware_protocol.fields import Field
from firmware_protocol.messages import (
    MESSAGES,
    TORQUE_REF_RAW_MAX,
    TORQUE_REF_RAW_MIN,
    decode,
    encode,
)
from firmware_protocol.params import PARAMS
from firmware_protocol.serial_framing import crc16, frame
from firmware_protocol.version import PROTOCOL_VERSION_MAJOR, PROTOCOL_VERSION_MINOR

VECTORS_PATH = Path(__file__).parent / "vectors" / "golden.json"

MT = MessageType
S = StatusBits

# (case name, message type, node id, fields)
ACCEPT_CASES: list[tuple[str, MessageType, int, dict[str, Any]]] = [
    *[(f"state_control_{cmd.name.lower()}", MT.STATE_CONTROL, 1, {"command": cmd})
      for cmd in StateCommand],
    ("state_control_quick_stop_broadcast", MT.STATE_CONTROL, 0,
     {"command": StateCommand.QUICK_STOP}),
    ("command_zero", MT.COMMAND, 1, {"seq": 0, "torque_ref_nm": 0.0, "flags": 0}),
    ("command_positive", MT.COMMAND, 1, {"seq": 1, "torque_ref_nm": 1.5, "flags": 0}),
    ("command_negative", MT.COMMAND, 1, {"seq": 2, "torque_ref_nm": -2.0, "flags": 0}),
    ("command_smallest_step", MT.COMMAND, 1, {"seq": 3, "torque_ref_nm": 1e-6, "flags": 0}),
    ("command_max", MT.COMMAND, 1, {"seq": 4, "torque_ref_nm": 6.5535, "flags": 0}),
    ("command_min", MT.COMMAND, 1, {"seq": 5, "torque_ref_nm": -6.5536, "flags": 0}),
    ("command_seq_255_telemetry_request", MT.COMMAND, 1,
     {"seq": 255, "torque_ref_nm": 0.123456, "flags": CommandFlags.TELEMETRY_REQUEST}),
    ("command_node_31", MT.COMMAND, 31, {"seq": 7, "torque_ref_nm": -0.5, "flags": 0}),
    ("telemetry_zero", MT.TELEMETRY, 1,
     {"encoder_count": 0, "torque_meas_nm": 0.0, "status": 0, "seq_echo": 0,
      "device_time_us": 0}),
    ("telemetry_enabled", MT.TELEMETRY, 1,
     {"encoder_count": 6750, "torque_meas_nm": 1.2345, "status": S.ENABLED, "seq_echo": 1,
      "device_time_us": 1000}),
    ("telemetry_negative_torque", MT.TELEMETRY, 1,
     {"encoder_count": 65535, "torque_meas_nm": -0.0001, "status": S.ENABLED | S.STALE_COMMAND,
      "seq_echo": 200, "device_time_us": 65535}),
    ("telemetry_max_torque", MT.TELEMETRY, 1,
     {"encoder_count": 32768, "torque_meas_nm": 6.5535,
      "status": S.ENABLED | S.TORQUE_SATURATED, "seq_echo": 255, "device_time_us": 12345}),
    ("telemetry_min_torque_fault", MT.TELEMETRY, 2,
     {"encoder_count": 12345, "torque_meas_nm": -6.5536,
      "status": S.FAULT | S.QUICK_STOPPED | S.WARNING, "seq_echo": 128,
      "device_time_us": 54321}),
    *[(f"heartbeat_{st.name.lower()}", MT.HEARTBEAT, 1,
       {"state": st, "fault_code": FaultCode.NONE if st != DeviceState.FAULT
        else FaultCode.WATCHDOG_TIMEOUT,
        "status": {DeviceState.DISABLED: 0, DeviceState.ENABLED: S.ENABLED,
                   DeviceState.FAULT: S.FAULT}[st],
        "rx_error_count": 3, "uptime_ms": 123456789}) for st in DeviceState],
    *[(f"fault_report_{code.name.lower()}", MT.FAULT_REPORT, 1,
       {"fault_code": code, "state": DeviceState.FAULT if code not in (
           FaultCode.PROTOCOL_ERROR, FaultCode.COMMAND_NOT_ENABLED, FaultCode.NONE)
        else DeviceState.DISABLED, "device_time_us": 4242, "detail": detail})
      for code, detail in [
          (FaultCode.WATCHDOG_TIMEOUT, 5012), (FaultCode.TORQUE_LIMIT, -2_500_000),
          (FaultCode.POSITION_LIMIT, 20251), (FaultCode.ENCODER_FAULT, -1),
          (FaultCode.OVERCURRENT, 12000), (FaultCode.OVERTEMPERATURE, 905),
          (FaultCode.UNDERVOLTAGE, 9500), (FaultCode.PROTOCOL_ERROR, 17),
          (FaultCode.COMMAND_NOT_ENABLED, 0), (FaultCode.INTERNAL_ERROR, 0x1234)]],
    *[(f"param_read_{pid.name.lower()}", MT.PARAM_READ, 1, {"param_id": pid}) for pid in ParamId],
    *[(f"param_write_{p.name}", MT.PARAM_WRITE, 1, {"param_id": p.id, "value": p.default})
      for p in PARAMS.values() if not p.read_only],
    *[(f"param_response_{p.name}", MT.PARAM_RESPONSE, 1,
       {"param_id": p.id, "result": ParamResult.OK, "value": p.default})
      for p in PARAMS.values()],
    ("param_response_read_only", MT.PARAM_RESPONSE, 1,
     {"param_id": ParamId.SERIAL_NUMBER, "result": ParamResult.READ_ONLY, "value": 1}),
    ("param_response_out_of_range", MT.PARAM_RESPONSE, 1,
     {"param_id": ParamId.TORQUE_LIMIT_NM, "result": ParamResult.OUT_OF_RANGE, "value": 1.0}),
    ("param_response_unknown_param", MT.PARAM_RESPONSE, 1,
     {"param_id": 0x30, "result": ParamResult.UNKNOWN_PARAM, "value": 0}),
    ("identity_request", MT.IDENTITY_REQUEST, 1, {}),
    ("identity_request_broadcast", MT.IDENTITY_REQUEST, 0, {}),
    ("identity", MT.IDENTITY, 1,
     {"protocol_major": PROTOCOL_VERSION_MAJOR, "protocol_minor": PROTOCOL_VERSION_MINOR,
      "vendor_id": 0x4D54, "product_id": 0x4018, "firmware_major": 1, "firmware_minor": 2}),
]


def _leaf_raws(spec_type: MessageType, payload: bytes) -> dict[str, int]:
    """Raw integer of every (non-reserved) field, read straight from the bits."""
    spec = MESSAGES[spec_type]
    word = int.from_bytes(payload, "little")
    raws: dict[str, int] = {}
    switch = next((sc.subcon for sc in spec.struct.subcons if isinstance(sc.subcon, c.Switch)),
                  None)
    for field, start in spec.leaves():
        raw = (word >> start) & ((1 << field.bits) - 1)
        if field.signed and raw >= 1 << (field.bits - 1):
            raw -= 1 << field.bits
        if switch is not None and (field in switch.cases.values() or field is switch.default):
            pid = raws.get("param_id")
            if switch.cases.get(pid, switch.default) is not field:
                continue
            raws["value"] = raw
        elif field.kind != "reserved":
            raws[field.field_name] = raw
    return raws


def _field_of(spec_type: MessageType, name: str, fields: dict[str, Any]) -> Field:
    spec = MESSAGES[spec_type]
    if name == "value":
        switch = next(sc.subcon for sc in spec.struct.subcons if isinstance(sc.subcon, c.Switch))
        return switch.cases.get(int(fields["param_id"]), switch.default)
    return next(f for f in spec.fields() if f.field_name == name)


def _json_value(value: Any) -> Any:
    if hasattr(value, "name") and not isinstance(value, StatusBits | CommandFlags):
        return value.name
    if isinstance(value, float):
        return round(value, 12)
    return int(value)


def _raw_payload(fmt: str, *raws: int) -> bytes:
    """Bytes no encoder would write (a raw value outside its field's range)."""
    return struct.pack(fmt, *raws)


def build_vectors() -> dict[str, Any]:
    accept = []
    for name, mt, node, fields in ACCEPT_CASES:
        payload = encode(mt, **fields)
        decoded = decode(mt, payload)
        raws = _leaf_raws(mt, payload)
        out_fields = {}
        for key, value in decoded.items():
            f = _field_of(mt, key, decoded)
            entry: dict[str, Any] = {"value": _json_value(value), "raw": raws[key]}
            if f.unit:
                entry["unit"] = f.unit
            if key == "value":
                entry["param"] = f.field_name
            if f.kind == "flags":
                entry["flags"] = [m.name for m in f.flags if int(value) & int(m)]
            out_fields[key] = entry
        accept.append(
            {
                "name": name,
                "message": mt.name,
                "type": int(mt),
                "node_id": node,
                "can_id": f"0x{can_id(mt, node):03X}",
                "payload_hex": payload.hex(),
                "serial_frame_hex": frame(mt, node, payload).hex(),
                "fields": out_fields,
            }
        )
    good = frame(MT.COMMAND, 1, encode(MT.COMMAND, seq=1, torque_ref_nm=1.5))
    body_bad_type = bytes((0x3E, 1)) + bytes(8)
    body_bad_type += crc16(body_bad_type).to_bytes(2, "little")
    body_bad_node = bytes((int(MT.COMMAND), 40)) + encode(MT.COMMAND, seq=1, torque_ref_nm=0.0)
    body_bad_node += crc16(body_bad_node).to_bytes(2, "little")
    body_short = bytes((int(MT.COMMAND), 1)) + bytes(7)
    body_short += crc16(body_short).to_bytes(2, "little")
    from firmware_protocol.cobs import cobs_encode

    reject_serial = [
        ("serial_crc_flipped_bit", bytes(good[:5]) + bytes([good[5] ^ 0x01]) + good[6:], "crc"),
        ("serial_dropped_data_byte", good[:4] + good[5:], "crc"),
        ("serial_truncated_frame", good[:5] + b"\x00", "cobs"),
        ("serial_unknown_type", cobs_encode(body_bad_type) + b"\x00", "unknown_type"),
        ("serial_node_out_of_range", cobs_encode(body_bad_node) + b"\x00", "node_id"),
        ("serial_payload_too_short", cobs_encode(body_short) + b"\x00", "length"),
    ]
    reject_can = [
        ("can_unknown_function_code", 0x7C1, bytes(8), "unknown_id"),
        ("can_telemetry_broadcast", can_id(MT.TELEMETRY, 1) & ~0x1F, bytes(8), "unknown_id"),
        ("can_command_dlc_7", can_id(MT.COMMAND, 1), bytes(7), "length"),
        ("can_command_reserved_nonzero", can_id(MT.COMMAND, 1), bytes(7) + b"\x01", "reserved"),
        ("can_heartbeat_bad_state", can_id(MT.HEARTBEAT, 1), bytes([3]) + bytes(7), "range"),
        ("can_state_control_bad_command", can_id(MT.STATE_CONTROL, 1), bytes([9]), "range"),
        # scaled and parameter values one raw step outside their documented ranges
        ("can_command_torque_above_range", can_id(MT.COMMAND, 1),
         _raw_payload("<BiBH", 1, TORQUE_REF_RAW_MAX + 1, 0, 0), "range", "torque_ref_nm"),
        ("can_command_torque_below_range", can_id(MT.COMMAND, 1),
         _raw_payload("<BiBH", 1, TORQUE_REF_RAW_MIN - 1, 0, 0), "range", "torque_ref_nm"),
        ("can_param_write_period_below_range", can_id(MT.PARAM_WRITE, 1),
         _raw_payload("<Bi", int(ParamId.CONTROL_PERIOD_US), 49), "range", "control_period_us"),
        ("can_param_response_watchdog_above_range", can_id(MT.PARAM_RESPONSE, 1),
         _raw_payload("<BBi", int(ParamId.WATCHDOG_TIMEOUT_US), 0, 1_000_001), "range",
         "watchdog_timeout_us"),
        ("can_param_response_torque_limit_negative", can_id(MT.PARAM_RESPONSE, 1),
         _raw_payload("<BBi", int(ParamId.TORQUE_LIMIT_NM), 0, -1), "range", "torque_limit_nm"),
    ]
    return {
        "protocol_version": f"{PROTOCOL_VERSION_MAJOR}.{PROTOCOL_VERSION_MINOR}",
        "generated_by": "hil protocol vectors (firmware_protocol/vectors.py); do not edit",
        "notes": [
            "payloads are little-endian; CAN DLC = payload length; 11-bit ids",
            "serial_frame_hex = COBS(type, node_id, payload, crc16 LE) followed by 00",
            "crc16 is CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, xorout 0",
            "value = raw * scale for scaled fields; encoders round(value / scale) half to even",
        ],
        "accept": accept,
        "reject_serial": [
            {"name": n, "serial_frame_hex": b.hex(), "reason": r} for n, b, r in reject_serial
        ],
        "reject_can": [
            {"name": n, "can_id": f"0x{i:03X}", "payload_hex": d.hex(), "reason": r,
             **({"field": more[0]} if more else {})}
            for n, i, d, r, *more in reject_can
        ],
    }


def vectors_text() -> str:
    return json.dumps(build_vectors(), indent=1) + "\n"


def write_vectors(path: Path = VECTORS_PATH) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(vectors_text().encode("utf-8"))
    return path


def vectors_are_current(path: Path = VECTORS_PATH) -> bool:
    return path.exists() and path.read_bytes() == vectors_text().encode("utf-8")


def load_vectors(path: Path = VECTORS_PATH) -> dict[str, Any]:
    return json.loads(path.read_text(encoding="utf-8"))
