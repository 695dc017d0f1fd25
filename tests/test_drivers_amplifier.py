"""The host driver against the simulated amplifier on python-can's virtual bus, in-process."""

from __future__ import annotations

import math
import time

import pytest

from firmware_protocol.enums import DeviceState, FaultCode, ParamId, StateCommand
from firmware_protocol.version import PROTOCOL_VERSION_MAJOR, PROTOCOL_VERSION_MINOR
from hil.drivers.errors import (
    PowerStageFaultError,
    TorqueLimitFaultError,
    WatchdogFaultError,
    fault_error,
)
from hil.errors import (
    AmplifierFaultError,
    DriverError,
    IncompatibleDeviceError,
    LinkTimeoutError,
    UsageError,
)
from hil.sim.amp_config import AmplifierConfig
from hil.sim.faults import FaultInjection
from hil.sim.inprocess import InProcessAmplifier

pytestmark = pytest.mark.timeout(30)

RAD_PER_COUNT = 2 * math.pi / (6750 * 3.0)


class StepClock:
    """A clock that advances a fixed step each time it is read (deterministic timeouts)."""

    def __init__(self, step_s: float) -> None:
        self.t = 0.0
        self.step_s = step_s

    def __call__(self) -> float:
        self.t += self.step_s
        return self.t


@pytest.fixture
def sim():
    cfg = AmplifierConfig(watchdog_timeout_s=1.0, torque_limit_nm=1.0)
    with InProcessAmplifier(rate_hz=1000.0, config=cfg) as s:
        yield s


def test_connect_reports_identity_and_leaves_the_device_disabled(sim):
    with sim.driver() as drv:
        ident = drv.connect()
        assert (ident.protocol_major, ident.protocol_minor) == (
            PROTOCOL_VERSION_MAJOR, PROTOCOL_VERSION_MINOR)
        assert (ident.vendor_id, ident.product_id) == (0x4D54, 0x4018)
        assert str(ident) == "vendor 0x4d54 product 0x4018 firmware 1.0 protocol 1.0"
        assert drv.state == DeviceState.DISABLED and sim.amp.state == DeviceState.DISABLED
        assert drv.position_rad == 0.0 and sim.amp.steps == 0  # probing moved nothing


def test_exchange_converts_joint_and_motor_units(sim):
    with sim.driver() as drv:
        drv.connect()
        start = drv.enable()
        assert start.enabled and start.position_rad == 0.0
        tel = drv.exchange(0.3)  # joint Nm
        assert sim.amp.torque_cmd_nm == pytest.approx(0.1, abs=1e-6)  # motor side on the wire
        assert tel.fresh and tel.seq_echo == drv.seq
        for _ in range(20):
            tel = drv.exchange(0.3)
        assert tel.motor_torque_nm == pytest.approx(0.1, abs=1e-4)
        assert tel.joint_torque_nm == pytest.approx(0.3, abs=3e-4)
        assert tel.encoder_count == sim.amp.count > 0
        assert tel.position_rad == pytest.approx(sim.amp.count * RAD_PER_COUNT, rel=1e-12)
        assert tel.device_time_s == pytest.approx(21e-3)
        assert drv.stats.commands == 21 and drv.stats.missing == 0 and drv.stats.late == 0


def test_encoder_and_device_time_unwrap_past_their_16_bit_wrap(sim):
    with sim.driver() as drv:
        drv.connect()
        drv.write_param(ParamId.POSITION_LIMIT_MIN_COUNTS, -10**6)
        drv.enable()
        for _ in range(200):  # 200 ms: device time wraps at 65.536 ms three times
            tel = drv.exchange(0.0)
        assert tel.device_time_s == pytest.approx(0.2)
        # move the finger back (away from the sample) past half the 16-bit count range
        rec = sim.plant.rec[0]
        for k in range(1, 41):
            rec["position_rad"] = -k * 0.3
            rec["velocity_rad_s"] = 0.0
            tel = drv.exchange(0.0)
        assert tel.encoder_count == sim.amp.count < -32768
        assert tel.position_rad == pytest.approx(-12.0, abs=0.01)


def test_incompatible_major_version_is_refused_and_nothing_enabled():
    with InProcessAmplifier(protocol_major=PROTOCOL_VERSION_MAJOR + 1) as sim:
        drv = sim.driver()
        with pytest.raises(IncompatibleDeviceError) as e:
            drv.connect()
        drv.close()
        assert str(e.value) == (
            f"amplifier node 1 on CAN virtual {sim.channel} refused: device speaks protocol "
            f"{PROTOCOL_VERSION_MAJOR + 1}.0, this host speaks {PROTOCOL_VERSION_MAJOR}.0: major "
            "versions differ, so message layouts differ; update the host software"
        )
        assert sim.amp.state == DeviceState.DISABLED and sim.amp.torque_free


def test_no_answer_names_the_link_and_the_likely_cause():
    with InProcessAmplifier(inject=FaultInjection(drop=1.0)) as sim:
        with sim.driver(reply_timeout_s=0.02) as drv:
            with pytest.raises(LinkTimeoutError) as e:
                drv.connect(tries=2)
    assert str(e.value) == (
        f"amplifier node 1 on CAN virtual {sim.channel}: no IDENTITY within 0.02 s (2 requests); "
        "is it powered and connected, is node_id right, does the bitrate match the bus?"
    )


def test_fault_report_raises_its_typed_exception(sim):
    with sim.driver() as drv:
        drv.connect()
        drv.enable()
        with pytest.raises(TorqueLimitFaultError) as e:
            drv.exchange(3.3)  # 1.1 Nm motor side, above the 1.0 Nm limit
        assert e.value.code == FaultCode.TORQUE_LIMIT and e.value.detail == 1_100_000
        assert str(e.value).startswith(
            "amplifier node 1 faulted: torque limit exceeded: |torque_ref_nm| above "
            "torque_limit_nm; torque removed")
        assert str(e.value).endswith("(detail 1100000)")
        assert drv.state == DeviceState.FAULT and sim.amp.torque_free
        with pytest.raises(TorqueLimitFaultError):
            drv.enable()  # refused in FAULT
        drv.fault_reset()
        drv.enable()
        assert drv.exchange(0.1).fresh


def test_fault_error_classes_by_code():
    assert isinstance(fault_error(FaultCode.WATCHDOG_TIMEOUT, 6000, 1), WatchdogFaultError)
    assert isinstance(fault_error(FaultCode.UNDERVOLTAGE, 9000, 2), PowerStageFaultError)
    err = fault_error(200, None, 3)
    assert isinstance(err, AmplifierFaultError) and err.code == 200
    assert str(err) == ("amplifier node 3 faulted: unknown fault code 200 (defined by a newer "
                        "protocol minor version?)")


def test_lost_fault_report_still_stops_on_the_status_bit():
    with InProcessAmplifier(config=AmplifierConfig(watchdog_timeout_s=1.0)) as sim:
        with sim.driver() as drv:
            drv.connect()
            drv.enable()
            sim.amp.inject = FaultInjection(fault_after_s=0.0, fault_code=FaultCode.OVERCURRENT)
            sim.amp.outbox.clear()
            orig = sim.amp._report
            sim.amp._report = lambda code, detail: None  # the FAULT_REPORT frame is lost
            with pytest.raises(AmplifierFaultError) as e:
                drv.exchange(0.0)
            sim.amp._report = orig
            assert "faulted" in str(e.value)


def test_telemetry_loss_is_detected_within_three_periods_and_disable_sent():
    clock = StepClock(50e-6)  # every clock read: 50 us
    with InProcessAmplifier(config=AmplifierConfig(watchdog_timeout_s=1.0)) as sim:
        with sim.driver(clock=clock) as drv:
            drv.connect()
            drv.enable()
            for _ in range(10):
                drv.exchange(0.01)
            sim.amp.inject = FaultInjection(drop=1.0)  # the amplifier still hears, says nothing
            due = clock.t   # the next command's telemetry is due from now on
            missing = 0
            with pytest.raises(LinkTimeoutError) as e:
                for _ in range(10):
                    drv.exchange(0.01)
                    missing += 1
            # the third unanswered command ends its 0.8-period wait: 2.4 ms, plus the 12
            # reads of this fake clock (50 us each, 0.6 ms); a real clock adds microseconds
            detected = clock.t - due
            assert 2.4e-3 <= detected <= 3e-3, detected
            assert missing == 2 and drv.stats.missing == 3
            assert "no telemetry for" in str(e.value) and str(e.value).endswith(
                "(limit 3.0 ms = 3 periods); DISABLE sent")
            sim.server.pump()
            assert sim.amp.state == DeviceState.DISABLED and sim.amp.torque_free
            drv.clock = time.perf_counter  # close() waits in real time


def test_the_wait_that_declares_the_loss_keeps_to_the_first_missing_replys_clock():
    """A host whose third command goes out late (a stall) still knows the loss 2.8 periods
    after the first missing reply was due: that wait is cut to the first one's clock."""
    clock = StepClock(10e-6)  # every clock read: 10 us
    with InProcessAmplifier(config=AmplifierConfig(watchdog_timeout_s=1.0)) as sim:
        with sim.driver(clock=clock) as drv:
            drv.connect()
            drv.enable()
            for _ in range(10):
                drv.exchange(0.01)
            sim.amp.inject = FaultInjection(drop=1.0)
            due = clock.t
            assert not drv.exchange(0.01).fresh  # first missing: sent at due + 10 us
            clock.t = due + 1e-3
            assert not drv.exchange(0.01).fresh
            clock.t = due + 2.6e-3  # the third command goes out 0.6 ms late
            with pytest.raises(LinkTimeoutError):
                drv.exchange(0.01)
            # 2.8 ms after the first was sent, plus this fake clock's last reads (10 us
            # each); a full 0.8 ms wait from the late send would end at 3.4 ms
            detected = clock.t - due
            assert 2.8e-3 <= detected <= 2.9e-3, detected
            assert drv.stats.missing == 3
            drv.clock = time.perf_counter  # close() waits in real time


def test_dropped_telemetry_costs_one_stale_tick_not_the_run():
    inj = FaultInjection(drop=0.05, seed=11)
    with InProcessAmplifier(inject=inj, config=AmplifierConfig(watchdog_timeout_s=1.0)) as sim:
        with sim.driver(telemetry_timeout_s=1.0, reply_timeout_s=0.05) as drv:
            drv.connect()
            drv.enable()
            fresh = sum(drv.exchange(0.0).fresh for _ in range(400))
            assert drv.stats.missing == 400 - fresh
            assert 0 < drv.stats.missing < 40


def test_duplicated_telemetry_is_counted(sim):
    with sim.driver() as drv:
        drv.connect()
        drv.enable()
        sim.amp.inject = FaultInjection(duplicate=1.0)
        for _ in range(50):
            assert drv.exchange(0.0).fresh
        drv.poll_telemetry(0.0)
        assert drv.stats.duplicates == 50 and drv.stats.late == 0


def test_close_sends_disable_on_exception_and_ctrl_c_and_is_idempotent(sim):
    for exc in (RuntimeError("controller bug"), KeyboardInterrupt()):
        with pytest.raises(type(exc)):
            with sim.driver() as drv:
                drv.connect()
                drv.enable()
                drv.exchange(0.05)
                assert sim.amp.state == DeviceState.ENABLED
                raise exc
        sim.server.pump()
        assert sim.amp.state == DeviceState.DISABLED and sim.amp.torque_free
        drv.close()
        drv.close()
        assert drv.closed and drv.transport.closed


def test_parameters_through_the_driver(sim):
    with sim.driver() as drv:
        drv.connect()
        assert drv.read_param(ParamId.TORQUE_LIMIT_NM) == pytest.approx(1.0)
        assert drv.write_param(ParamId.TORQUE_LIMIT_NM, 0.25) == pytest.approx(0.25)
        assert sim.amp.torque_limit_nm == pytest.approx(0.25)
        drv.configure_watchdog(0.02)
        assert sim.amp.watchdog_s == pytest.approx(0.02)
        assert drv.read_param(ParamId.ENCODER_COUNTS_PER_REV) == 6750
        with pytest.raises(DriverError) as e:
            drv.write_param(ParamId.SERIAL_NUMBER, 5)
        assert str(e.value) == (f"amplifier node 1 on CAN virtual {sim.channel}: PARAM_WRITE "
                                "SERIAL_NUMBER refused: read only")
        with pytest.raises(UsageError, match='field "torque_limit_nm" value less than or equal'):
            drv.write_param(ParamId.TORQUE_LIMIT_NM, 7.0)
        drv.enable()
        with pytest.raises(DriverError, match="refused: not while enabled"):
            drv.write_param(ParamId.TORQUE_LIMIT_NM, 0.5)


def test_bad_torque_is_a_usage_error_and_nothing_sent(sim):
    with sim.driver() as drv:
        drv.connect()
        drv.enable()
        before = drv.stats.commands
        with pytest.raises(UsageError, match=r"^joint torque nan Nm cannot be commanded"):
            drv.exchange(float("nan"))
        with pytest.raises(UsageError, match=r"^joint torque 30.0 Nm cannot be commanded"):
            drv.exchange(30.0)
        assert drv.stats.commands == before and sim.amp.state == DeviceState.ENABLED


def test_quick_stop_and_heartbeat_service(sim):
    with sim.driver() as drv:
        drv.connect()
        drv.enable()
        drv.quick_stop()
        assert drv.state == DeviceState.DISABLED and sim.amp.quick_stopped
        drv.service(0.0)
        assert drv.ping() >= 0.0


def test_threaded_realtime_amplifier_with_its_own_clock():
    cfg = AmplifierConfig(watchdog_timeout_s=0.5, rate_hz=1000.0)
    with InProcessAmplifier(config=cfg, time_mode="realtime", threaded=True) as sim:
        with sim.driver(telemetry_timeout_s=0.5, exchange_timeout_s=0.2) as drv:
            drv.connect()
            drv.enable()
            steps0 = sim.amp.steps
            for _ in range(20):
                assert drv.exchange(0.0).fresh
            # stepped by its own thread on the wall clock (1 kHz): 100 more steps, i.e. 0.1 s
            # of wall time, with no command sent meanwhile (polled until a deadline)
            deadline = time.monotonic() + 5.0
            while sim.amp.steps < steps0 + 100 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert sim.amp.steps >= steps0 + 100
        assert sim.amp.state != DeviceState.ENABLED


def test_state_command_table_matches_protocol():
    # the driver waits for the state the protocol's state machine predicts
    from firmware_protocol.state_machine import next_state

    assert next_state(DeviceState.FAULT, StateCommand.ENABLE) == DeviceState.FAULT
