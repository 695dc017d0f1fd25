"""The message catalog: construct definitions, the single source of truth of the wire format.

Every payload is little-endian and at most 8 bytes (classic CAN). The fast codec
(:mod:`firmware_protocol.fastcodec`), the DBC (:mod:`firmware_protocol.dbc`), the golden
vectors and docs/protocol.md are all derived from :data:`MESSAGES`.

``encode(msg_type, **fields)`` and ``decode(msg_type, payload)`` are the slow, general path
(construct, 3-11 us a frame): use them for everything but the cyclic hot path.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import construct as c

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
from firmware_protocol.errors import EncodeError, FrameError
from firmware_protocol.fields import (
    BitWord,
    EnumField,
    Field,
    FlagsField,
    IntField,
    ModularField,
    ReservedField,
    ScaledField,
)
from firmware_protocol.params import PARAMS

HOST_TO_DEVICE = "host->device"
DEVICE_TO_HOST = "device->host"

# Scalings (see docs/decisions/001-protocol-encoding.md for why these).
TORQUE_REF_SCALE_NM = 1e-6  # COMMAND torque_ref_nm: int32 in micro-newton-metres
TORQUE_MEAS_SCALE_NM = 1e-4  # TELEMETRY torque_meas_nm: 17-bit signed in 0.1 mNm
TORQUE_RAW_LIMIT_MEAS = 1 << 16  # 17-bit signed: -65536 .. 65535
# The command accepts exactly the range telemetry can report: -6.5536 .. +6.5535 Nm.
TORQUE_REF_RAW_MIN = -6_553_600
TORQUE_REF_RAW_MAX = 6_553_500
# The cyclic exchange's period at the default 1 kHz (configs/links rate_hz); the DBC's
# GenMsgCycleTime is in whole milliseconds, so faster rates cannot be written there.
DEFAULT_CYCLE_TIME_MS = 1


def _f(field: Field) -> c.Renamed:
    """Name a field adapter in its Struct, with its doc string."""
    return c.Renamed(field, newname=field.field_name, newdocs=field.doc)


def _param_key(ctx: Any) -> int:
    try:
        pid = ctx.param_id
        if isinstance(pid, str):
            return int(ParamId[pid])
        return int(pid)
    except (KeyError, TypeError, ValueError, AttributeError):
        return -1


def _param_value() -> c.Renamed:
    """``value``: an int32 whose scale and range depend on ``param_id``."""
    cases: dict[int, Field] = {}
    for pid, p in PARAMS.items():
        lo, hi = p.raw_range()
        if p.scale is None:
            cases[int(pid)] = IntField(c.Int32sl, p.name, lo=lo, hi=hi, unit=p.unit, doc=p.doc)
        else:
            cases[int(pid)] = ScaledField(
                c.Int32sl, p.name, scale=p.scale, unit=p.unit, raw_lo=lo, raw_hi=hi, doc=p.doc
            )
    default = IntField(c.Int32sl, "value_raw", doc="value of a parameter this version lacks")
    return c.Renamed(
        c.Switch(_param_key, cases, default=default),
        newname="value",
        newdocs="parameter value; unit, scale and range per param_id (PARAMS table)",
    )


@dataclass(frozen=True)
class MessageSpec:
    """One message: its construct Struct plus what the docs and the DBC need."""

    type: MessageType
    direction: str
    struct: c.Struct
    size: int
    doc: str
    timing: str
    broadcast_ok: bool = False
    # period of a cyclic message at its default rate (the DBC's GenMsgCycleTime); None: on
    # demand. COMMAND/TELEMETRY run at the link's rate_hz (1 kHz by default, 1-10 kHz).
    cycle_time_ms: int | None = None

    @property
    def name(self) -> str:
        return self.type.name

    def leaves(self) -> Iterator[tuple[Field, int]]:
        """Every leaf field with its LSB bit position in the payload (Intel numbering), in
        wire order; for a parameter Switch, every case (they share the bits)."""
        offset = 0
        for sc in self.struct.subcons:
            inner = sc.subcon
            if isinstance(inner, BitWord):
                for field, pos in reversed(inner.leaves()):
                    yield field, offset * 8 + pos
                offset += inner.nbytes
            elif isinstance(inner, c.Switch):
                for field in list(inner.cases.values()) + [inner.default]:
                    yield field, offset * 8
                offset += 4
            else:
                yield inner, offset * 8
                offset += inner.bits // 8

    def fields(self) -> list[Field]:
        """Leaf fields a caller passes or gets back (no reserved, no Switch cases), wire order
        except that a BitWord's fields come MSB first (their definition order)."""
        out: list[Field] = []
        for sc in self.struct.subcons:
            inner = sc.subcon
            if isinstance(inner, BitWord):
                out.extend(f.subcon for f in inner.fields if f.subcon.kind != "reserved")
            elif isinstance(inner, c.Switch):
                continue
            elif inner.kind != "reserved":
                out.append(inner)
        return out

    def field_names(self) -> list[str]:
        names = [f.field_name for f in self.fields()]
        if self.has_param_value:
            names.append("value")
        return names

    @property
    def has_param_value(self) -> bool:
        return any(isinstance(sc.subcon, c.Switch) for sc in self.struct.subcons)


def _message(
    mt: MessageType,
    direction: str,
    doc: str,
    timing: str,
    *subcons: c.Renamed,
    broadcast_ok: bool = False,
    cycle_time_ms: int | None = None,
) -> MessageSpec:
    st = c.Struct(*subcons)
    size = st.sizeof() if not any(isinstance(s.subcon, c.Switch) for s in subcons) else None
    if size is None:
        size = sum(
            4 if isinstance(s.subcon, c.Switch) else s.subcon.sizeof() for s in subcons
        )
    if size > 8:
        raise TypeError(f"{mt.name} is {size} bytes; classic CAN carries 8")
    spec = MessageSpec(mt, direction, st, size, doc, timing, broadcast_ok, cycle_time_ms)
    for field, _ in spec.leaves():
        field.message_name = mt.name
    return spec


_MESSAGE_LIST = [
    _message(
        MessageType.STATE_CONTROL, HOST_TO_DEVICE,
        "Change the device state (see the state machine).",
        "On demand. The device answers with a HEARTBEAT within 10 ms showing the new state. "
        "QUICK_STOP may be sent to node 0 (broadcast): every device on the bus stops.",
        _f(EnumField(c.Int8ul, "command", StateCommand, doc="requested transition")),
        broadcast_ok=True,
    ),
    _message(
        MessageType.FAULT_REPORT, DEVICE_TO_HOST,
        "A fault was detected (latching faults enter FAULT; warnings leave the state).",
        "Sent once when the fault is detected; the active fault stays in every HEARTBEAT.",
        _f(EnumField(c.Int8ul, "fault_code", FaultCode, strict=False, doc="what happened")),
        _f(EnumField(c.Int8ul, "state", DeviceState, doc="device state after the fault")),
        _f(ModularField(c.Int16ul, "device_time_us", unit="us",
                        doc="device clock at detection, same clock as TELEMETRY")),
        _f(IntField(c.Int32sl, "detail", doc="fault-specific value (see the fault table)")),
    ),
    _message(
        MessageType.COMMAND, HOST_TO_DEVICE,
        "Cyclic torque reference (motor shaft side).",
        "Once per control period (1-10 kHz). The device applies a fresh command at once; a "
        "stale one (sequence not ahead of the last) is ignored and the previous torque held "
        "until watchdog_timeout_us passes without a fresh command (then WATCHDOG_TIMEOUT).",
        _f(ModularField(c.Int8ul, "seq", doc="command sequence, +1 per command, wraps at 256")),
        _f(ScaledField(c.Int32sl, "torque_ref_nm", scale=TORQUE_REF_SCALE_NM, unit="Nm",
                       raw_lo=TORQUE_REF_RAW_MIN, raw_hi=TORQUE_REF_RAW_MAX,
                       doc="motor-side torque reference")),
        _f(FlagsField(c.Int8ul, "flags", CommandFlags, doc="CommandFlags")),
        _f(ReservedField(c.Int16ul)),
        cycle_time_ms=DEFAULT_CYCLE_TIME_MS,
    ),
    _message(
        MessageType.TELEMETRY, DEVICE_TO_HOST,
        "Cyclic measurement, sampled when the command that triggers it arrives.",
        "After every telemetry_divider-th fresh COMMAND (and on TELEMETRY_REQUEST), sent "
        "within 50 us of the command's reception.",
        _f(ModularField(c.Int16ul, "encoder_count", unit="counts",
                        doc="motor encoder count modulo 65536 (6750 counts per motor rev)")),
        "_word0" / BitWord(
            _f(ScaledField(c.BitsInteger(17, signed=True), "torque_meas_nm",
                           scale=TORQUE_MEAS_SCALE_NM, unit="Nm",
                           doc="measured motor-side torque (current times torque constant)")),
            _f(FlagsField(c.BitsInteger(7), "status", StatusBits, doc="StatusBits")),
            _f(ModularField(c.BitsInteger(8), "seq_echo",
                            doc="seq of the last fresh COMMAND applied at the sample instant")),
        ),
        _f(ModularField(c.Int16ul, "device_time_us", unit="us",
                        doc="device clock at the sample instant, modulo 65536 us")),
        cycle_time_ms=DEFAULT_CYCLE_TIME_MS,
    ),
    _message(
        MessageType.HEARTBEAT, DEVICE_TO_HOST,
        "Liveness, state and active fault.",
        "Every heartbeat_period_ms (default 100 ms) in every state, and within 10 ms of a "
        "state change. The host declares the device lost after 3 periods without one.",
        _f(EnumField(c.Int8ul, "state", DeviceState, doc="device state")),
        _f(EnumField(c.Int8ul, "fault_code", FaultCode, strict=False,
                     doc="active (latched) fault, or the last warning; NONE if none")),
        _f(FlagsField(c.Int8ul, "status", StatusBits, doc="StatusBits")),
        _f(IntField(c.Int8ul, "rx_error_count",
                    doc="malformed frames received since boot, saturating at 255")),
        _f(ModularField(c.Int32ul, "uptime_ms", unit="ms", doc="time since boot, wraps")),
        cycle_time_ms=int(PARAMS[ParamId.HEARTBEAT_PERIOD_MS].default),
    ),
    _message(
        MessageType.PARAM_READ, HOST_TO_DEVICE,
        "Read one parameter.",
        "On demand; the device answers with PARAM_RESPONSE within 10 ms.",
        _f(EnumField(c.Int8ul, "param_id", ParamId, strict=False, doc="parameter to read")),
    ),
    _message(
        MessageType.PARAM_WRITE, HOST_TO_DEVICE,
        "Write one parameter (only while DISABLED).",
        "On demand; the device answers with PARAM_RESPONSE within 10 ms.",
        _f(EnumField(c.Int8ul, "param_id", ParamId, strict=False, doc="parameter to write")),
        _param_value(),
    ),
    _message(
        MessageType.PARAM_RESPONSE, DEVICE_TO_HOST,
        "Answer to PARAM_READ or PARAM_WRITE: the parameter's value after the request.",
        "Within 10 ms of the request.",
        _f(EnumField(c.Int8ul, "param_id", ParamId, strict=False, doc="parameter")),
        _f(EnumField(c.Int8ul, "result", ParamResult, strict=False, doc="ParamResult")),
        _param_value(),
    ),
    _message(
        MessageType.IDENTITY_REQUEST, HOST_TO_DEVICE,
        "Ask for IDENTITY (node 0: every device answers; bus discovery).",
        "On demand; the device answers within 10 ms.",
        broadcast_ok=True,
    ),
    _message(
        MessageType.IDENTITY, DEVICE_TO_HOST,
        "Who the device is and which protocol version it speaks.",
        "Once at boot and in answer to IDENTITY_REQUEST. The host checks the version before "
        "anything else (see Versioning).",
        _f(IntField(c.Int8ul, "protocol_major", doc="protocol major version")),
        _f(IntField(c.Int8ul, "protocol_minor", doc="protocol minor version")),
        _f(IntField(c.Int16ul, "vendor_id", doc="vendor id")),
        _f(IntField(c.Int16ul, "product_id", doc="product id")),
        _f(IntField(c.Int8ul, "firmware_major", doc="firmware major version")),
        _f(IntField(c.Int8ul, "firmware_minor", doc="firmware minor version")),
    ),
]

MESSAGES: dict[MessageType, MessageSpec] = {m.type: m for m in _MESSAGE_LIST}


def spec_for(msg_type: Any) -> MessageSpec:
    try:
        return MESSAGES[MessageType(msg_type)]
    except (ValueError, KeyError):
        raise EncodeError(f"unknown message type {msg_type!r}") from None


def _nest(spec: MessageSpec, fields: dict[str, Any]) -> dict[str, Any]:
    """Caller's flat field dict -> the nested dict construct builds; checks names."""
    known = set(spec.field_names())
    unknown = set(fields) - known
    if unknown:
        raise EncodeError(
            f'Message "{spec.name}" has no field {", ".join(sorted(map(repr, unknown)))}; '
            f'its fields are: {", ".join(spec.field_names()) or "(none)"}.'
        )
    out: dict[str, Any] = {}
    missing = []

    def take(field: Field) -> Any:
        if field.field_name in fields:
            return fields[field.field_name]
        if field.default is None:
            missing.append(field.field_name)
        return field.default

    for sc in spec.struct.subcons:
        inner = sc.subcon
        if isinstance(inner, BitWord):
            out[sc.name] = {f.name: take(f.subcon) for f in inner.fields}
        elif isinstance(inner, c.Switch):
            if "value" not in fields:
                missing.append("value")
            out["value"] = fields.get("value")
        else:
            out[sc.name] = take(inner)
    if missing:
        raise EncodeError(f'Message "{spec.name}" is missing field(s): {", ".join(missing)}.')
    return out


def encode(msg_type: MessageType, **fields: Any) -> bytes:
    """Encode one message payload from its field values (physical units).

    Raises EncodeError naming the field, the message and the limit for a bad value.
    """
    spec = spec_for(msg_type)
    obj = _nest(spec, fields)
    try:
        return spec.struct.build(obj)
    except EncodeError:
        raise
    except (c.ConstructError, TypeError, ValueError, OverflowError) as exc:
        raise EncodeError(f'cannot encode message "{spec.name}": {exc}') from exc


def decode(msg_type: MessageType, payload: bytes) -> dict[str, Any]:
    """Decode one payload into ``{field: value}`` (physical units, enums as IntEnum members
    where known). Raises FrameError ("length", "range", "reserved") for bad bytes."""
    try:
        spec = MESSAGES[MessageType(msg_type)]
    except ValueError:
        raise FrameError(f"unknown message type {msg_type!r}", "unknown_type") from None
    if len(payload) != spec.size:
        raise FrameError(
            f'message "{spec.name}" is {spec.size} bytes, got {len(payload)}', "length"
        )
    try:
        parsed = spec.struct.parse(bytes(payload))
    except FrameError:
        raise
    except c.ConstructError as exc:  # not reachable with the length checked; kept as a net
        raise FrameError(f'cannot decode message "{spec.name}": {exc}', "length") from exc
    out: dict[str, Any] = {}
    for key, value in parsed.items():
        if key == "_io":
            continue
        if key.startswith("_word"):
            out.update((k, v) for k, v in value.items() if k != "_io" and k != "reserved")
        elif key != "reserved":
            out[key] = value
    return out


def message_size(msg_type: MessageType) -> int:
    """Payload length in bytes (also the CAN DLC)."""
    return MESSAGES[MessageType(msg_type)].size
