"""The C core and the Python amplifier, frame for frame, on one fake clock.

One scripted session (identity, parameters with refusals, a command while disabled,
cyclic commands with a telemetry divider and requests, a stale command, the torque limit,
the watchdog, an injected frozen encoder, a malformed frame, QUICK_STOP) runs against both
implementations on the same simulated plant; every frame either sends is compared, with
its time. The one difference is documented in docs/firmware.md: after a latching fault
the C core sends a HEARTBEAT at once (docs/protocol.md: "within 10 ms of any state
change"), the Python amplifier only at its next period.
"""

from __future__ import annotations

import struct

import can
import pytest

from firmware_protocol import messages
from firmware_protocol.enums import (
    LATCHING_FAULTS,
    DeviceState,
    FaultCode,
    MessageType,
    ParamId,
    StateCommand,
    StatusBits,
)
from firmware_protocol.fastcodec import DECODERS, encode_command
from hil.sim.amp_config import AmplifierConfig
from hil.sim.c_amplifier import amplifier_class
from hil.sim.faults import FaultInjection
from hil.sim.inprocess import InProcessAmplifier, make_gripper

M = MessageType


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def session(firmware: str) -> list[tuple[float, str, str]]:
    clock = FakeClock()
    amp = amplifier_class(firmware)(
        make_gripper("hard_springs", 1000.0, seed=3), AmplifierConfig(
            torque_limit_nm=2.0, position_min_rad=-10.0, position_max_rad=10.0),
        clock=clock, inject=FaultInjection(freeze_encoder_after_s=0.40))
    log: list[tuple[float, str, str]] = []

    def pump(dt_s: float = 0.0) -> None:
        clock.t += dt_s
        amp.poll()
        while amp.outbox:
            t, p, _ = amp.outbox.popleft()
            log.append((round(clock.t - 100.0, 6), t.name, p.hex()))

    def send(t: MessageType, payload: bytes, dt_s: float = 0.0) -> None:
        amp.handle(t, payload)
        pump(dt_s)

    def state(cmd: StateCommand) -> None:
        send(M.STATE_CONTROL, messages.encode(M.STATE_CONTROL, command=int(cmd)))

    seq = 0

    def cyclic(n: int, torque_nm: float, dt_s: float = 0.001) -> None:
        nonlocal seq
        for k in range(n):
            seq += 1
            send(M.COMMAND, encode_command(seq, torque_nm, flags=1 if k % 40 == 7 else 0), dt_s)

    send(M.IDENTITY_REQUEST, b"")
    for pid, value in [(ParamId.TELEMETRY_DIVIDER, 2), (ParamId.TORQUE_LIMIT_NM, 1.5),
                       (ParamId.HEARTBEAT_PERIOD_MS, 50), (0x30, 5), (ParamId.SERIAL_NUMBER, 3)]:
        send(M.PARAM_WRITE, messages.encode(M.PARAM_WRITE, param_id=pid, value=value))
    # values outside their documented ranges (raw bytes: no encoder writes them); the
    # decoders refuse them, the device answers OUT_OF_RANGE (READ_ONLY comes first)
    send(M.PARAM_WRITE, struct.pack("<Bi", ParamId.WATCHDOG_TIMEOUT_US, 99))
    send(M.PARAM_WRITE, struct.pack("<Bi", ParamId.SERIAL_NUMBER, -1))
    send(M.PARAM_READ, messages.encode(M.PARAM_READ, param_id=ParamId.TORQUE_LIMIT_NM))
    send(M.PARAM_READ, messages.encode(M.PARAM_READ, param_id=0x31))
    cyclic(2, 0.01)  # not enabled: ignored, warned once
    state(StateCommand.ENABLE)
    send(M.PARAM_WRITE, messages.encode(M.PARAM_WRITE, param_id=ParamId.TELEMETRY_DIVIDER,
                                        value=1))  # refused while enabled
    cyclic(150, 0.03)
    send(M.COMMAND, encode_command(seq, 0.03, flags=1))  # stale (same seq), with telemetry
    # torque one raw step above +6.5535 N m: dropped as malformed (PROTOCOL_ERROR), no fault
    send(M.COMMAND, struct.pack("<BiBH", (seq + 1) & 0xFF, 6_553_501, 1, 0))
    cyclic(100, -0.02)
    seq += 1
    send(M.COMMAND, encode_command(seq, 1.6), 0.001)  # torque limit
    state(StateCommand.FAULT_RESET)
    state(StateCommand.ENABLE)
    cyclic(10, 0.02)
    # 4 ms without a command: neither trips (the Python amplifier trips WATCHDOG_LEAD_S, 0.5 ms,
    # before the timeout, the C core's hardware timer at it); 8 ms: both have tripped, in one poll
    pump(0.003)
    pump(0.004)
    state(StateCommand.FAULT_RESET)
    state(StateCommand.ENABLE)
    cyclic(200, 0.05)  # the encoder freezes at device time 0.40 s: ENCODER_FAULT 20 ms later
    state(StateCommand.FAULT_RESET)  # refused: the encoder is still frozen
    send(M.COMMAND, bytes([(seq + 1) & 0xFF, 0, 0, 0, 0, 0, 0, 1]))  # reserved bits set: malformed
    state(StateCommand.QUICK_STOP)
    pump(0.02)
    pump(0.2)
    return log


@pytest.fixture(scope="module")
def sessions() -> dict[str, list[tuple[float, str, str]]]:
    return {fw: session(fw) for fw in ("python", "c")}


def _faults(log):
    return [DECODERS[M.FAULT_REPORT](bytes.fromhex(p))[0] for _, t, p in log if t == "FAULT_REPORT"]


def test_the_session_exercises_what_it_names(sessions):
    log = sessions["python"]
    assert _faults(log) == [FaultCode.COMMAND_NOT_ENABLED, FaultCode.PROTOCOL_ERROR,
                            FaultCode.TORQUE_LIMIT,
                            FaultCode.WATCHDOG_TIMEOUT, FaultCode.ENCODER_FAULT,
                            FaultCode.COMMAND_NOT_ENABLED, FaultCode.PROTOCOL_ERROR]
    kinds = {t for _, t, _ in log}
    assert kinds == {"IDENTITY", "PARAM_RESPONSE", "HEARTBEAT", "TELEMETRY", "FAULT_REPORT"}
    stale = [DECODERS[M.TELEMETRY](bytes.fromhex(p))[2] & StatusBits.STALE_COMMAND
             for _, t, p in log if t == "TELEMETRY"]
    assert any(stale)
    assert sum(t == "TELEMETRY" for _, t, _ in log) > 200


def test_out_of_range_writes_are_answered_and_the_old_value_kept(sessions):
    for log in sessions.values():
        replies = [messages.decode(M.PARAM_RESPONSE, bytes.fromhex(p)) for _, t, p in log
                   if t == "PARAM_RESPONSE"]
        by_id = {int(r["param_id"]): r for r in replies}
        assert by_id[ParamId.WATCHDOG_TIMEOUT_US]["result"].name == "OUT_OF_RANGE"
        assert by_id[ParamId.WATCHDOG_TIMEOUT_US]["value"] == 5000  # the default, kept
        serial = [r["result"].name for r in replies if r["param_id"] == ParamId.SERIAL_NUMBER]
        assert serial == ["READ_ONLY", "READ_ONLY"]


def test_c_core_sends_the_same_frames_as_the_python_amplifier(sessions):
    py = [f for f in sessions["python"] if f[1] != "HEARTBEAT"]
    c = [f for f in sessions["c"] if f[1] != "HEARTBEAT"]
    assert len(c) > 200
    assert c == py  # every non-heartbeat frame, byte for byte, at the same instant


def test_heartbeats_differ_only_by_the_one_after_a_fault(sessions):
    for fw, log in sessions.items():
        hb = [(t, DECODERS[M.HEARTBEAT](bytes.fromhex(p))) for t, kind, p in log
              if kind == "HEARTBEAT"]
        assert len(hb) > 10
        latching = [t for t, kind, p in log if kind == "FAULT_REPORT" and
                    DECODERS[M.FAULT_REPORT](bytes.fromhex(p))[0] in LATCHING_FAULTS]
        # a heartbeat showing FAULT within 10 ms of each latching fault
        prompt = [any(0 <= th - tf <= 0.010 and h[0] == DeviceState.FAULT for th, h in hb)
                  for tf in latching]
        if fw == "c":
            assert prompt == [True] * 3
        else:
            assert prompt.count(False) >= 1  # the Python amplifier waits for its period
        end = log[-1][0] - 0.15  # (the session ends with one 200 ms jump of the clock)
        gaps = [b[0] - a[0] for a, b in zip(hb, hb[1:], strict=False) if b[0] < end]
        assert max(gaps) <= 0.050 + 0.004  # the 50 ms period, never longer (+ one pump)


def test_broadcast_quick_stop_stops_the_c_core():
    with InProcessAmplifier(config=AmplifierConfig(watchdog_timeout_s=1.0), firmware="c") as sim:
        with sim.driver() as drv:
            drv.connect()
            drv.enable()
            drv.exchange(0.02)
            assert sim.amp.state == DeviceState.ENABLED
            bus = can.Bus(interface="virtual", channel=sim.channel)
            try:  # another host on the bus stops every motor: id 0x020 (node 0)
                bus.send(can.Message(arbitration_id=0x020, data=bytes([StateCommand.QUICK_STOP]),
                                     is_extended_id=False))
                sim.server.pump()
            finally:
                bus.shutdown()
            assert sim.amp.state == DeviceState.DISABLED and sim.amp.torque_free
            assert sim.amp.status_bits() & StatusBits.QUICK_STOPPED
