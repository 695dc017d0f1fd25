"""Amplifier faults as typed exceptions.

::

    AmplifierFaultError (hil.errors)         .code, .detail, .node_id
     +-- WatchdogFaultError                  the amplifier saw no fresh command in time
     +-- TorqueLimitFaultError               a command exceeded the torque limit
     +-- PositionLimitFaultError             the encoder left the position window
     +-- EncoderFaultError                   encoder signal lost or frozen under torque
     +-- PowerStageFaultError                overcurrent, overtemperature, undervoltage
     +-- InternalFaultError                  firmware internal error, or an unknown code

Every message reads ``amplifier node N faulted: <meaning> (detail D)``, where the
meaning is :func:`firmware_protocol.fault_meaning` of the code.
"""

from __future__ import annotations

from firmware_protocol.enums import FaultCode, fault_meaning
from hil.errors import AmplifierFaultError


class WatchdogFaultError(AmplifierFaultError):
    pass


class TorqueLimitFaultError(AmplifierFaultError):
    pass


class PositionLimitFaultError(AmplifierFaultError):
    pass


class EncoderFaultError(AmplifierFaultError):
    pass


class PowerStageFaultError(AmplifierFaultError):
    pass


class InternalFaultError(AmplifierFaultError):
    pass


_BY_CODE: dict[int, type[AmplifierFaultError]] = {
    FaultCode.WATCHDOG_TIMEOUT: WatchdogFaultError,
    FaultCode.TORQUE_LIMIT: TorqueLimitFaultError,
    FaultCode.POSITION_LIMIT: PositionLimitFaultError,
    FaultCode.ENCODER_FAULT: EncoderFaultError,
    FaultCode.OVERCURRENT: PowerStageFaultError,
    FaultCode.OVERTEMPERATURE: PowerStageFaultError,
    FaultCode.UNDERVOLTAGE: PowerStageFaultError,
    FaultCode.INTERNAL_ERROR: InternalFaultError,
}


def fault_error(code: int, detail: int | None, node_id: int) -> AmplifierFaultError:
    """The typed exception for a fault report (or a FAULT status with its code)."""
    cls = _BY_CODE.get(int(code), InternalFaultError)
    text = f"amplifier node {node_id} faulted: {fault_meaning(code)}"
    if detail is not None:
        text += f" (detail {detail})"
    err = cls(text, code=int(code))
    err.detail = detail  # type: ignore[attr-defined]
    err.node_id = node_id  # type: ignore[attr-defined]
    return err
