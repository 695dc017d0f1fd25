"""The simulated amplifier's protocol logic, frame by frame, on a fake clock.

The plant is the real simulated gripper; only time is injected, so the watchdog,
heartbeat and real-time stepping are asserted exactly, with no wall-clock noise.
"""

from __future__ import annotations

import math

import pytest

from firmware_protocol import messages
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
from firmware_protocol.fastcodec import DECODERS, decode_telemetry, encode_command
from hil.errors import ConfigError, UsageError
from hil.sim.amp_config import AmplifierConfig, default_watchdog_s, load_amplifier_config
from hil.sim.amplifier import JOINT_RAD_PER_COUNT, WATCHDOG_LEAD_S, SimulatedAmplifier
from hil.sim.c_amplifier import FIRMWARES, amplifier_class
from hil.sim.faults import FaultInjection
from hil.sim.inprocess import make_gripper

M = MessageType


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t

    def advance(self, dt_s: float) -> None:
        self.t += dt_s


_firmware = ["python"]


@pytest.fixture(params=FIRMWARES, autouse=True)
def firmware(request):
    """Every test here runs against the Python amplifier and the C core (--firmware c)."""
    _firmware[0] = request.param
    yield request.param
    _firmware[0] = "python"


def make_amp(rate_hz: float = 1000.0, time_mode: str = "lockstep", inject: FaultInjection | None = None,
             **cfg: object) -> tuple[SimulatedAmplifier, FakeClock]:
    clock = FakeClock()
    config = AmplifierConfig(rate_hz=rate_hz, **cfg)  # type: ignore[arg-type]
    amp = amplifier_class(_firmware[0])(make_gripper("hard_springs", rate_hz, seed=3), config,
                                        time_mode=time_mode, inject=inject, clock=clock)
    return amp, clock


def out(amp: SimulatedAmplifier) -> list[tuple[MessageType, bytes]]:
    frames = [(t, p) for t, p, _bad in amp.outbox]
    amp.outbox.clear()
    return frames


def of_type(frames: list, t: MessageType) -> list[bytes]:
    return [p for mt, p in frames if mt is t]


def state_cmd(amp: SimulatedAmplifier, cmd: StateCommand) -> tuple:
    amp.handle(M.STATE_CONTROL, messages.encode(M.STATE_CONTROL, command=int(cmd)))
    hb = of_type(out(amp), M.HEARTBEAT)
    assert len(hb) == 1, "a state command is answered by exactly one heartbeat"
    return DECODERS[M.HEARTBEAT](hb[0])


def command(amp: SimulatedAmplifier, seq: int, torque_nm: float, flags: int = 0) -> list:
    amp.handle(M.COMMAND, encode_command(seq, torque_nm, flags))
    return out(amp)


def fault_reports(frames: list) -> list[tuple]:
    return [DECODERS[M.FAULT_REPORT](p) for p in of_type(frames, M.FAULT_REPORT)]


# ---------------------------------------------------------------- config


def test_default_watchdog_is_three_periods_or_5_ms_whichever_longer():
    assert default_watchdog_s(1e-3) == pytest.approx(5e-3)  # 1 kHz: 3 ms < 5 ms
    assert default_watchdog_s(1e-4) == pytest.approx(5e-3)  # 10 kHz
    assert default_watchdog_s(1 / 500) == pytest.approx(6e-3)  # 500 Hz: 3 periods = 6 ms
    amp, _ = make_amp(rate_hz=250.0)
    assert amp.watchdog_s == pytest.approx(12e-3)
    assert amp.params[ParamId.WATCHDOG_TIMEOUT_US] == 12000


def test_amplifier_config_file_and_errors(tmp_path):
    cfg = load_amplifier_config()
    assert cfg.effective_watchdog_s() == pytest.approx(max(3 / cfg.rate_hz, 5e-3))
    bad = tmp_path / "amp.toml"
    bad.write_text("torque_limit_nm = -1.0\n")
    with pytest.raises(ConfigError) as e:
        load_amplifier_config(bad)
    assert str(e.value) == f"{bad}: key 'torque_limit_nm': must be > 0 and <= 6.5535, got -1.0"
    bad.write_text("position_min_rad = 1.0\nposition_max_rad = 0.5\n")
    with pytest.raises(ConfigError, match="key 'position_min_rad': must be < position_max_rad"):
        load_amplifier_config(bad)


# --------------------------------------------------------- state machine


def test_state_machine_transitions_and_heartbeats():
    amp, _ = make_amp()
    hb = state_cmd(amp, StateCommand.ENABLE)
    assert hb[0] == DeviceState.ENABLED and hb[2] & StatusBits.ENABLED
    hb = state_cmd(amp, StateCommand.DISABLE)
    assert hb[0] == DeviceState.DISABLED and hb[2] == 0
    state_cmd(amp, StateCommand.ENABLE)
    hb = state_cmd(amp, StateCommand.QUICK_STOP)
    assert hb[0] == DeviceState.DISABLED and hb[2] & StatusBits.QUICK_STOPPED
    assert amp.torque_free


def test_enable_is_refused_in_fault_until_reset():
    amp, clock = make_amp(torque_limit_nm=1.0)
    state_cmd(amp, StateCommand.ENABLE)
    frames = command(amp, 1, 2.0)  # above the 1 Nm limit
    assert fault_reports(frames)[0][:2] == (FaultCode.TORQUE_LIMIT, DeviceState.FAULT)
    hb = state_cmd(amp, StateCommand.ENABLE)
    assert hb[0] == DeviceState.FAULT and hb[1] == FaultCode.TORQUE_LIMIT
    hb = state_cmd(amp, StateCommand.FAULT_RESET)
    assert hb[0] == DeviceState.DISABLED and hb[1] == FaultCode.NONE
    hb = state_cmd(amp, StateCommand.ENABLE)
    assert hb[0] == DeviceState.ENABLED


def test_torque_limit_fault_detail_is_the_command_in_micro_nm():
    amp, _ = make_amp(torque_limit_nm=0.5)
    state_cmd(amp, StateCommand.ENABLE)
    command(amp, 1, 0.5)  # at the limit: accepted
    assert amp.state == DeviceState.ENABLED and amp.torque_cmd_nm == pytest.approx(0.5)
    reports = fault_reports(command(amp, 2, -0.500001))
    # detected on arrival, at device time 1 ms (one step done)
    assert reports == [(FaultCode.TORQUE_LIMIT, DeviceState.FAULT, 1000, -500001)]
    assert amp.torque_free and amp.torque_cmd_nm == 0.0


# ----------------------------------------------------- cyclic exchange


def test_lockstep_one_step_per_fresh_command_and_stale_is_ignored():
    amp, _ = make_amp()
    state_cmd(amp, StateCommand.ENABLE)
    tel = decode_telemetry(of_type(command(amp, 1, 0.05), M.TELEMETRY)[0])
    assert amp.steps == 1 and tel[3] == 1 and tel[4] == 1000  # seq_echo, device time in us
    # the same sequence again: not applied, no step, no telemetry unless requested
    assert of_type(command(amp, 1, 0.3), M.TELEMETRY) == []
    assert amp.steps == 1 and amp.torque_cmd_nm == pytest.approx(0.05)
    tel = decode_telemetry(of_type(command(amp, 1, 0.3, CommandFlags.TELEMETRY_REQUEST),
                                   M.TELEMETRY)[0])
    assert amp.steps == 1 and tel[2] & StatusBits.STALE_COMMAND and tel[3] == 1
    # behind by one (a late duplicate) is stale too; ahead (with wrap) is fresh
    command(amp, 0, 0.0)
    assert amp.steps == 1
    for seq in range(2, 300):
        command(amp, seq % 256, 0.0)
    assert amp.steps == 299 and amp.last_seq == 299 % 256


def test_applied_torque_moves_the_plant_and_telemetry_reports_it():
    amp, _ = make_amp()
    state_cmd(amp, StateCommand.ENABLE)
    tels = [decode_telemetry(of_type(command(amp, k, 0.02), M.TELEMETRY)[0]) for k in range(1, 51)]
    # one period of actuation delay: the first telemetry still shows zero torque
    assert tels[0][1] == 0.0
    assert tels[-1][1] == pytest.approx(0.02, abs=1e-4)
    # 0.02 Nm motor = 0.06 Nm joint on 1.5e-5 kg m^2, into a stiff sample: it moved forward
    assert tels[-1][0] > 0
    assert amp.plant.truth.position_rad == pytest.approx(tels[-1][0] * JOINT_RAD_PER_COUNT,
                                                         abs=JOINT_RAD_PER_COUNT)


def test_command_while_disabled_is_ignored_and_warned_once():
    amp, _ = make_amp()
    frames = command(amp, 1, 0.2, CommandFlags.TELEMETRY_REQUEST)
    assert fault_reports(frames) == [(FaultCode.COMMAND_NOT_ENABLED, DeviceState.DISABLED, 0,
                                      int(DeviceState.DISABLED))]
    tel = decode_telemetry(of_type(frames, M.TELEMETRY)[0])
    assert tel[3] == 0 and amp.steps == 0 and amp.torque_free  # not applied, no step
    assert fault_reports(command(amp, 2, 0.2)) == []  # once per stay in DISABLED
    assert amp.state == DeviceState.DISABLED


def test_realtime_mode_steps_on_the_clock_and_samples_at_arrival():
    amp, clock = make_amp(time_mode="realtime", watchdog_timeout_s=1.0)
    state_cmd(amp, StateCommand.ENABLE)
    command(amp, 1, 0.01)
    assert amp.steps == 0  # commands do not step in real time
    clock.advance(10.5e-3)
    amp.poll()
    assert amp.steps == 10
    tel = decode_telemetry(of_type(command(amp, 2, 0.01), M.TELEMETRY)[0])
    assert amp.steps == 10 and tel[4] == 10_000 and tel[3] == 2
    # after a 0.2 s stall of the simulator the plant catches up the periods it missed
    clock.advance(0.2)
    amp.poll()
    assert amp.realtime_overruns == 0 and amp.steps == 210
    # a 1 s stall is caught up for at most 0.5 s, the rest skipped and counted
    clock.advance(1.0)
    amp.poll()
    assert amp.realtime_overruns == 1 and amp.steps == 210 + 500


# -------------------------------------------------------------- watchdog


@pytest.mark.parametrize("rate_hz", [1000.0, 250.0, 10_000.0])
def test_watchdog_takes_torque_off_after_its_timeout(rate_hz):
    amp, clock = make_amp(rate_hz=rate_hz)
    limit_s = max(3 / rate_hz, 5e-3)
    state_cmd(amp, StateCommand.ENABLE)
    command(amp, 1, 0.05)
    early_s = limit_s * 0.98 - WATCHDOG_LEAD_S  # before the (early) trip point
    clock.advance(early_s)
    amp.poll()
    assert amp.state == DeviceState.ENABLED and not amp.torque_free
    clock.advance(limit_s * 1.02 - early_s)
    amp.poll()
    assert amp.state == DeviceState.FAULT and amp.torque_free
    (report,) = fault_reports(out(amp))
    assert report[0] == FaultCode.WATCHDOG_TIMEOUT
    assert report[3] == round(limit_s * 1.02 * 1e6)  # detail: microseconds since the command


def test_watchdog_is_armed_at_enable_and_fed_only_by_fresh_commands():
    amp, clock = make_amp()
    state_cmd(amp, StateCommand.ENABLE)
    clock.advance(3e-3)
    command(amp, 0, 0.0)  # stale (seq 0 = last_seq at boot): does not feed the watchdog
    clock.advance(2.1e-3)
    amp.poll()
    assert amp.state == DeviceState.FAULT and amp.fault_code == FaultCode.WATCHDOG_TIMEOUT


def test_heartbeat_period_follows_the_parameter():
    amp, clock = make_amp(heartbeat_hz=20.0)
    state_cmd(amp, StateCommand.DISABLE)  # the host has spoken: heartbeats start
    beats = 0
    for _ in range(200):  # 200 ms
        clock.advance(1e-3)
        amp.poll()
        beats += len(of_type(out(amp), M.HEARTBEAT))
    assert beats == 4  # every 50 ms


# ------------------------------------------------------------ parameters


def param(amp: SimulatedAmplifier, kind: MessageType, pid: ParamId, value: float | None = None):
    fields = {"param_id": int(pid)} if value is None else {"param_id": int(pid), "value": value}
    amp.handle(kind, messages.encode(kind, **fields))
    (p,) = of_type(out(amp), M.PARAM_RESPONSE)
    d = messages.decode(M.PARAM_RESPONSE, p)
    return d["result"], d["value"]


def test_parameters_read_write_and_refusals():
    amp, _ = make_amp()
    assert param(amp, M.PARAM_READ, ParamId.WATCHDOG_TIMEOUT_US) == (ParamResult.OK, 5000)
    assert param(amp, M.PARAM_WRITE, ParamId.WATCHDOG_TIMEOUT_US, 20000) == (ParamResult.OK, 20000)
    assert amp.watchdog_s == pytest.approx(0.02)
    assert param(amp, M.PARAM_WRITE, ParamId.ENCODER_COUNTS_PER_REV, 1000) == (
        ParamResult.READ_ONLY, 6750)
    res, value = param(amp, M.PARAM_READ, ParamId.POSITION_LIMIT_MAX_COUNTS)
    assert res == ParamResult.OK and value == math.ceil(2.0 / JOINT_RAD_PER_COUNT)
    state_cmd(amp, StateCommand.ENABLE)
    assert param(amp, M.PARAM_WRITE, ParamId.TORQUE_LIMIT_NM, 0.1)[0] == (
        ParamResult.NOT_WHILE_ENABLED)
    assert amp.torque_limit_nm == 5.5
    amp.handle(M.PARAM_READ, bytes([0x7E]))
    d = messages.decode(M.PARAM_RESPONSE, of_type(out(amp), M.PARAM_RESPONSE)[0])
    assert d["result"] == ParamResult.UNKNOWN_PARAM


def test_position_limit_faults_when_the_encoder_leaves_the_window():
    amp, _ = make_amp()
    param(amp, M.PARAM_WRITE, ParamId.POSITION_LIMIT_MAX_COUNTS, 30)
    state_cmd(amp, StateCommand.ENABLE)
    reports = []
    for k in range(1, 400):
        reports += fault_reports(command(amp, k % 256, 0.05))
        if amp.state == DeviceState.FAULT:
            break
    assert reports and reports[0][0] == FaultCode.POSITION_LIMIT
    assert reports[0][3] == amp.count > 30  # detail: the count that left the window
    assert amp.torque_free
    # the fault clears only once the encoder is back inside the window
    hb = state_cmd(amp, StateCommand.FAULT_RESET)
    assert hb[0] == DeviceState.FAULT


def test_malformed_frames_are_counted_and_warned():
    amp, _ = make_amp()
    amp.handle(M.COMMAND, b"\x01\x02")  # 2 bytes, COMMAND has 8
    amp.handle(M.TELEMETRY, bytes(8))  # a device->host message sent to the device
    reports = fault_reports(out(amp))
    assert [r[0] for r in reports] == [FaultCode.PROTOCOL_ERROR] * 2
    assert [r[3] for r in reports] == [1, 2] and amp.rx_errors == 2


# -------------------------------------------------------- fault injection


def test_inject_parse_and_errors():
    inj = FaultInjection.parse("drop=0.01, delay_ms=2,seed=7,fault_code=6")
    assert (inj.drop, inj.delay_ms, inj.seed, inj.fault_code) == (0.01, 2.0, 7, 6)
    assert FaultInjection.parse("").active is False
    with pytest.raises(UsageError) as e:
        FaultInjection.parse("dorp=0.1")
    assert str(e.value).startswith("--inject: unknown key 'dorp' (known: corrupt, delay_ms, drop,")
    with pytest.raises(UsageError, match=r"^--inject drop: must be a probability in \[0, 1\], got 2$"):
        FaultInjection.parse("drop=2")
    with pytest.raises(UsageError, match="^--inject delay_ms: 'x' is not a number$"):
        FaultInjection.parse("delay_ms=x")


def test_inject_drop_duplicate_corrupt_delay():
    amp, clock = make_amp(inject=FaultInjection(drop=1.0))
    state_cmd_frames = amp.handle(M.IDENTITY_REQUEST, b"")
    assert state_cmd_frames is None and list(amp.outbox) == []
    amp, clock = make_amp(inject=FaultInjection(duplicate=1.0))
    amp.handle(M.IDENTITY_REQUEST, b"")
    assert [t for t, _, _ in amp.outbox] == [M.IDENTITY, M.IDENTITY]
    amp, clock = make_amp(inject=FaultInjection(corrupt=1.0))
    amp.handle(M.IDENTITY_REQUEST, b"")
    assert [bad for _, _, bad in amp.outbox] == [True]
    amp, clock = make_amp(inject=FaultInjection(delay_ms=2.0))
    amp.handle(M.IDENTITY_REQUEST, b"")
    clock.advance(1.9e-3)
    amp.poll()
    assert not of_type(out(amp), M.IDENTITY)
    clock.advance(0.2e-3)
    amp.poll()
    assert len(of_type(out(amp), M.IDENTITY)) == 1


def test_inject_drop_rate_is_seeded_and_close_to_its_probability():
    amp, _ = make_amp(inject=FaultInjection(drop=0.1, seed=5))
    for _ in range(2000):
        amp.handle(M.IDENTITY_REQUEST, b"")
    n = len(amp.outbox)
    again, _ = make_amp(inject=FaultInjection(drop=0.1, seed=5))
    for _ in range(2000):
        again.handle(M.IDENTITY_REQUEST, b"")
    assert len(again.outbox) == n  # same seed, same losses
    assert 2000 * 0.87 < n < 2000 * 0.93


def test_inject_mute_freeze_and_fault():
    amp, _ = make_amp(inject=FaultInjection(mute_after_s=0.005))
    state_cmd(amp, StateCommand.ENABLE)
    answered = [bool(of_type(command(amp, k, 0.0), M.TELEMETRY)) for k in range(1, 11)]
    assert answered == [True] * 4 + [False] * 6  # device time 5 ms reached at the 5th step
    # muted, it hears nothing either: its watchdog takes the torque off
    amp.clock.advance(0.01)
    amp.poll()
    assert amp.state == DeviceState.FAULT and amp.torque_free and list(amp.outbox) == []

    amp, _ = make_amp(inject=FaultInjection(freeze_encoder_after_s=0.01))
    state_cmd(amp, StateCommand.ENABLE)
    counts, reports = [], []
    for k in range(1, 60):
        frames = command(amp, k, 0.05)
        reports += fault_reports(frames)
        counts += [decode_telemetry(p)[0] for p in of_type(frames, M.TELEMETRY)]
    assert len(set(counts[10:])) == 1  # frozen from 10 ms on
    assert reports[0][0] == FaultCode.ENCODER_FAULT and reports[0][3] == 20  # ms under torque
    assert amp.torque_free

    amp, _ = make_amp(inject=FaultInjection(fault_after_s=0.003, fault_code=FaultCode.OVERTEMPERATURE))
    state_cmd(amp, StateCommand.ENABLE)
    reports = []
    for k in range(1, 10):
        reports += fault_reports(command(amp, k, 0.0))
    # the fault, then (commands keep coming in FAULT) one COMMAND_NOT_ENABLED warning
    assert [r[0] for r in reports] == [FaultCode.OVERTEMPERATURE, FaultCode.COMMAND_NOT_ENABLED]
    assert amp.state == DeviceState.FAULT and amp.torque_free


def test_serving_loop_wakes_by_the_watchdog_deadline():
    # AmpServer.serve_forever waits on the port at most until next_deadline(): with a
    # silent host that is the watchdog expiry, so the trip is not late by a poll period
    amp, clock = make_amp(heartbeat_hz=1.0)
    state_cmd(amp, StateCommand.ENABLE)
    command(amp, 1, 0.0)
    t_cmd = clock.t
    assert amp.next_deadline(clock.t) == pytest.approx(t_cmd + 5e-3)
    amp2, clock2 = make_amp(time_mode="realtime", heartbeat_hz=1.0)
    state_cmd(amp2, StateCommand.ENABLE)
    assert amp2.next_deadline(clock2.t) == pytest.approx(clock2.t + 1e-3)  # next plant step
