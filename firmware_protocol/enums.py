"""Enumerations of the wire protocol: message types, states, commands, faults, parameters.

The numeric values are wire values; never renumber a member within a major version.
"""

from __future__ import annotations

from enum import IntEnum, IntFlag


class MessageType(IntEnum):
    """Every message. The value is both the CAN function code (id bits 10..5, lower = higher
    bus priority) and the serial type byte."""

    STATE_CONTROL = 0x01  # host -> device: enable / disable / fault reset / quick stop
    FAULT_REPORT = 0x02  # device -> host: a fault was detected
    COMMAND = 0x03  # host -> device, cyclic: torque reference
    TELEMETRY = 0x04  # device -> host, cyclic: encoder, torque, status, echo, time
    HEARTBEAT = 0x05  # device -> host, periodic: state and active fault
    PARAM_READ = 0x06  # host -> device: read one parameter
    PARAM_WRITE = 0x07  # host -> device: write one parameter
    PARAM_RESPONSE = 0x08  # device -> host: answer to PARAM_READ / PARAM_WRITE
    IDENTITY_REQUEST = 0x09  # host -> device: ask for IDENTITY
    IDENTITY = 0x0A  # device -> host: ids and protocol version (at boot and on request)


class DeviceState(IntEnum):
    """The amplifier's state machine (see docs/protocol.md, "State machine")."""

    DISABLED = 0  # power stage off, no torque; parameters writable
    ENABLED = 1  # power stage on, applying fresh torque commands
    FAULT = 2  # power stage off, latched until FAULT_RESET clears it


class StateCommand(IntEnum):
    """Payload of STATE_CONTROL."""

    DISABLE = 0  # ENABLED -> DISABLED (power stage off, coast)
    ENABLE = 1  # DISABLED -> ENABLED (watchdog armed)
    FAULT_RESET = 2  # FAULT -> DISABLED if the fault condition has cleared
    QUICK_STOP = 3  # any -> torque zero at once, short-brake, then DISABLED; broadcast allowed


class FaultCode(IntEnum):
    """Fault codes carried by FAULT_REPORT and HEARTBEAT."""

    NONE = 0
    WATCHDOG_TIMEOUT = 1
    TORQUE_LIMIT = 2
    POSITION_LIMIT = 3
    ENCODER_FAULT = 4
    OVERCURRENT = 5
    OVERTEMPERATURE = 6
    UNDERVOLTAGE = 7
    PROTOCOL_ERROR = 8
    COMMAND_NOT_ENABLED = 9
    INTERNAL_ERROR = 10


# Meaning of each fault, and what the FAULT_REPORT ``detail`` field holds for it.
FAULT_MEANINGS: dict[FaultCode, str] = {
    FaultCode.NONE: "no fault",
    FaultCode.WATCHDOG_TIMEOUT: (
        "watchdog timeout: no fresh command within watchdog_timeout_us while enabled; "
        "torque removed (detail: microseconds since the last fresh command)"
    ),
    FaultCode.TORQUE_LIMIT: (
        "torque limit exceeded: |torque_ref_nm| above torque_limit_nm; torque removed "
        "(detail: the commanded torque in 1e-6 Nm)"
    ),
    FaultCode.POSITION_LIMIT: (
        "position limit exceeded: encoder position outside "
        "[position_limit_min_counts, position_limit_max_counts]; torque removed "
        "(detail: position in counts)"
    ),
    FaultCode.ENCODER_FAULT: (
        "encoder fault: signal lost or count frozen while torque is applied; torque removed "
        "(detail: milliseconds the count was frozen, or -1 for signal loss)"
    ),
    FaultCode.OVERCURRENT: (
        "overcurrent: phase current above the hardware limit; torque removed "
        "(detail: peak current in mA)"
    ),
    FaultCode.OVERTEMPERATURE: (
        "overtemperature: power stage or winding too hot; torque removed "
        "(detail: temperature in 0.1 degC)"
    ),
    FaultCode.UNDERVOLTAGE: (
        "undervoltage: supply below the minimum; torque removed (detail: supply in mV)"
    ),
    FaultCode.PROTOCOL_ERROR: (
        "protocol error: a malformed frame was received and dropped; state unchanged "
        "(detail: count of malformed frames since boot)"
    ),
    FaultCode.COMMAND_NOT_ENABLED: (
        "command while not enabled: a cyclic COMMAND arrived in DISABLED or FAULT and was "
        "ignored; no torque applied; state unchanged (detail: the device state)"
    ),
    FaultCode.INTERNAL_ERROR: (
        "internal firmware error; torque removed (detail: firmware-specific code)"
    ),
}

# Faults that latch the FAULT state (torque off until FAULT_RESET); the others are warnings
# that are reported but leave the state unchanged.
LATCHING_FAULTS: frozenset[FaultCode] = frozenset(
    {
        FaultCode.WATCHDOG_TIMEOUT,
        FaultCode.TORQUE_LIMIT,
        FaultCode.POSITION_LIMIT,
        FaultCode.ENCODER_FAULT,
        FaultCode.OVERCURRENT,
        FaultCode.OVERTEMPERATURE,
        FaultCode.UNDERVOLTAGE,
        FaultCode.INTERNAL_ERROR,
    }
)


def fault_meaning(code: int) -> str:
    """Readable meaning of a fault code; unknown codes (a newer minor version) say so."""
    try:
        return FAULT_MEANINGS[FaultCode(code)]
    except ValueError:
        return f"unknown fault code {int(code)} (defined by a newer protocol minor version?)"


class StatusBits(IntFlag):
    """Status bits of TELEMETRY (7 bits on the wire) and HEARTBEAT."""

    ENABLED = 0x01  # state is ENABLED
    FAULT = 0x02  # state is FAULT
    STALE_COMMAND = 0x04  # the last command was stale (repeated sequence): previous torque held
    TORQUE_SATURATED = 0x08  # the current loop could not reach the torque reference
    QUICK_STOPPED = 0x10  # a QUICK_STOP happened; cleared by the next ENABLE
    WARNING = 0x20  # a non-latching fault was reported since the last heartbeat


STATUS_BITS_WIDTH = 7  # bit 6 is reserved (sent as 0)


class CommandFlags(IntFlag):
    """Flags of the cyclic COMMAND."""

    TELEMETRY_REQUEST = 0x01  # reply with TELEMETRY now, whatever telemetry_divider says


class ParamId(IntEnum):
    """Parameters readable with PARAM_READ (ids >= 0x10 are read-only identity values)."""

    WATCHDOG_TIMEOUT_US = 0x01
    TORQUE_LIMIT_NM = 0x02
    POSITION_LIMIT_MIN_COUNTS = 0x03
    POSITION_LIMIT_MAX_COUNTS = 0x04
    TELEMETRY_DIVIDER = 0x05
    HEARTBEAT_PERIOD_MS = 0x06
    CONTROL_PERIOD_US = 0x07
    VENDOR_ID = 0x10
    PRODUCT_ID = 0x11
    SERIAL_NUMBER = 0x12
    FIRMWARE_VERSION = 0x13
    PROTOCOL_VERSION = 0x14
    ENCODER_COUNTS_PER_REV = 0x15
    # simulation only (the simulated amplifier; a real one answers UNKNOWN_PARAM)
    SIM_SAMPLE_INDEX = 0x20
    SIM_SAMPLES_CRC32 = 0x21
    SIM_RESET = 0x22
    SIM_CONTACT_GAP_RAD = 0x23
    SIM_MUTE_AFTER_COMMANDS = 0x24


class ParamResult(IntEnum):
    """Result code of PARAM_RESPONSE."""

    OK = 0
    UNKNOWN_PARAM = 1  # the device does not know this id (an older minor version)
    READ_ONLY = 2  # write to an identity value
    OUT_OF_RANGE = 3  # value outside the parameter's range; the old value is kept
    NOT_WHILE_ENABLED = 4  # writes are refused while ENABLED; disable first
