"""The device state machine, as data: the firmware implements it, the simulated amplifier
runs it, and docs/protocol.md draws it.

States: DISABLED, ENABLED, FAULT. Named transitions:

=============  ================  ==========  =========================================
transition     from              to          trigger
=============  ================  ==========  =========================================
enable         DISABLED          ENABLED     STATE_CONTROL ENABLE (watchdog armed)
disable        ENABLED           DISABLED    STATE_CONTROL DISABLE (power stage off)
quick_stop     ENABLED/DISABLED  DISABLED    STATE_CONTROL QUICK_STOP (zero torque, brake)
fault          any               FAULT       a latching fault is detected
fault_reset    FAULT             DISABLED    STATE_CONTROL FAULT_RESET, condition cleared
=============  ================  ==========  =========================================

Every other (state, command) pair leaves the state unchanged (ENABLE in FAULT is refused:
reset first; QUICK_STOP in FAULT keeps FAULT, torque is already off).
"""

from __future__ import annotations

from typing import NamedTuple

from firmware_protocol.enums import DeviceState, FaultCode, StateCommand


class Transition(NamedTuple):
    name: str
    source: DeviceState
    target: DeviceState
    trigger: str


TRANSITIONS: tuple[Transition, ...] = (
    Transition("enable", DeviceState.DISABLED, DeviceState.ENABLED, "ENABLE"),
    Transition("disable", DeviceState.ENABLED, DeviceState.DISABLED, "DISABLE"),
    Transition("quick_stop", DeviceState.ENABLED, DeviceState.DISABLED, "QUICK_STOP"),
    Transition("quick_stop", DeviceState.DISABLED, DeviceState.DISABLED, "QUICK_STOP"),
    Transition("fault", DeviceState.DISABLED, DeviceState.FAULT, "latching fault"),
    Transition("fault", DeviceState.ENABLED, DeviceState.FAULT, "latching fault"),
    Transition("fault_reset", DeviceState.FAULT, DeviceState.DISABLED, "FAULT_RESET, cleared"),
)

_BY_COMMAND: dict[tuple[DeviceState, StateCommand], DeviceState] = {
    (DeviceState.DISABLED, StateCommand.ENABLE): DeviceState.ENABLED,
    (DeviceState.ENABLED, StateCommand.DISABLE): DeviceState.DISABLED,
    (DeviceState.ENABLED, StateCommand.QUICK_STOP): DeviceState.DISABLED,
    (DeviceState.FAULT, StateCommand.FAULT_RESET): DeviceState.DISABLED,
}


def next_state(
    state: DeviceState, command: StateCommand, *, fault_active: FaultCode = FaultCode.NONE
) -> DeviceState:
    """State after a STATE_CONTROL command.

    ``fault_active``: a latching fault condition still present. ENABLE with one enters FAULT
    (the device reports it); FAULT_RESET with one stays in FAULT.
    """
    state = DeviceState(state)
    command = StateCommand(command)
    if fault_active != FaultCode.NONE:
        if (state, command) in (
            (DeviceState.DISABLED, StateCommand.ENABLE),
            (DeviceState.FAULT, StateCommand.FAULT_RESET),
        ):
            return DeviceState.FAULT
    return _BY_COMMAND.get((state, command), state)


def torque_allowed(state: DeviceState) -> bool:
    """Only ENABLED applies torque."""
    return state == DeviceState.ENABLED
