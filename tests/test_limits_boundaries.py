"""Sign and boundary of every limit and timer: negative values trip like positive ones,
a value exactly at a limit is inside it, each timer trips exactly at its threshold.

Host side: the supervisor (hil.runtime.supervisor, its physical limits in the compiled
hil.safety.limits.physical_check). Device side: the simulated
amplifier's torque limit, position window and watchdog (hil.sim.amplifier), on a fake
clock so "exactly at" is exact.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_protocol import messages
from firmware_protocol.enums import DeviceState, FaultCode, MessageType, ParamId, StateCommand
from firmware_protocol.fastcodec import encode_command
from hil.control.method import OUT_DTYPE
from hil.runtime.config import EstimatorWatchConfig, LimitsConfig, LinkWatchConfig, SafetyConfig
from hil.runtime.supervisor import Supervisor, Trip
from hil.sim.amp_config import AmplifierConfig
from hil.sim.amplifier import WATCHDOG_LEAD_S, SimulatedAmplifier
from hil.sim.plant import MotorFile, PlantConfig, SimulatedGripper
from hil.sim.samples import Sample

RATE = 2000.0
LIMITS = dict(force_limit_nm=2.0, force_command_limit_nm=3.0, torque_limit_nm=4.0,
              position_min_rad=-0.25, position_max_rad=1.5)


def _out(**fields):
    """The controller's one-element output record array, as Controller.out."""
    arr = np.zeros(1, OUT_DTYPE)
    rec = arr[0]
    rec["est_ok"] = 1.0
    rec["est_status"] = 1.0
    for k, v in fields.items():
        rec[k] = v
    return arr


def _sup(**kw):
    cfg = SafetyConfig(limits=LimitsConfig(**LIMITS), **kw)
    return Supervisor(cfg, RATE, check_estimator=True)


def _tick(s, k, out=None, **kw):
    args = dict(position_rad=0.5, seq_echo=k + 1, fresh=True, enabled=True, tau_nm=0.3)
    args.update(kw)
    return s.check(k / RATE, out=out if out is not None else _out(), **args)


# ----------------------------------------------------------------- supervisor


@pytest.mark.parametrize("field, limit, trip", [
    ("tau_nm", 4.0, Trip.TORQUE_LIMIT),
    ("f_rfob_nm", 2.0, Trip.FORCE_LIMIT),
    ("f_cmd_nm", 3.0, Trip.FORCE_COMMAND_LIMIT),
])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_magnitude_limits_hold_at_the_limit_and_trip_past_it_in_both_directions(field, limit, trip, sign):
    def run(value):
        s = _sup()
        if field == "tau_nm":
            return _tick(s, 500, tau_nm=value), s
        return _tick(s, 500, out=_out(**{field: value})), s

    assert run(sign * limit)[0] == 0                        # exactly at the limit: inside
    code, s = run(sign * math.nextafter(limit, math.inf))   # the next float past it: out
    assert code == trip and s.trip is trip
    assert run(sign * 2 * limit)[0] == trip


@pytest.mark.parametrize("position_rad, inside", [
    (-0.25, True), (1.5, True),
    (math.nextafter(-0.25, -math.inf), False), (math.nextafter(1.5, math.inf), False),
    (-1.0, False), (3.0, False),
])
def test_position_window_is_closed_at_both_ends(position_rad, inside):
    s = _sup()
    code = _tick(s, 500, position_rad=position_rad)
    assert code == (0 if inside else Trip.POSITION_LIMIT)


@pytest.mark.parametrize("periods", [1.0, 3.0, 7.0])
def test_telemetry_timeout_trips_exactly_at_its_period_count(periods):
    s = _sup(link=LinkWatchConfig(telemetry_timeout_periods=periods))
    assert _tick(s, 0) == 0
    n = int(periods)
    for k in range(1, n):  # n - 1 ticks without fresh telemetry: still running
        assert _tick(s, k, fresh=False) == 0
    assert _tick(s, n, fresh=False) == Trip.TELEMETRY_TIMEOUT  # the n-th
    assert f"no fresh telemetry for {n} periods" in s.detail


@pytest.mark.parametrize("periods", [1.0, 3.0, 5.0])
def test_stale_sequence_trips_exactly_at_its_period_count(periods):
    s = _sup(link=LinkWatchConfig(stale_sequence_periods=periods))
    n = int(periods)
    assert _tick(s, 0, seq_echo=7) == 0
    for k in range(1, n):  # the echo repeated n - 1 times: still running
        assert _tick(s, k, seq_echo=7) == 0
    assert _tick(s, n, seq_echo=7) == Trip.STALE_SEQUENCE


def test_estimator_unhealthy_timer_trips_past_unhealthy_s_not_at_it():
    """"est_ok false for longer than unhealthy_s": at exactly unhealthy_s it still runs."""
    s = _sup(estimator=EstimatorWatchConfig(unhealthy_s=0.25, warmup_s=0.5))
    bad = _out(est_ok=0.0, est_status=2.0)
    assert s.check(1.0, 0.5, 1, True, True, bad, 0.3) == 0            # first bad tick: t0
    assert s.check(1.25, 0.5, 2, True, True, bad, 0.3) == 0           # exactly 0.25 s later
    assert s.check(math.nextafter(1.25, 2.0), 0.5, 3, True, True, bad, 0.3) == Trip.ESTIMATOR_UNHEALTHY


def test_estimator_checks_start_exactly_at_the_warmup():
    s = _sup(estimator=EstimatorWatchConfig(unhealthy_s=0.25, warmup_s=0.5))
    bad = _out(est_ok=0.0, est_status=3.0)  # non-finite input: trips at once after warm-up
    assert s.check(math.nextafter(0.5, 0.0), 0.5, 1, True, True, bad, 0.3) == 0
    assert s.check(0.5, 0.5, 2, True, True, bad, 0.3) == Trip.ESTIMATOR_NONFINITE


# ------------------------------------------------------- simulated amplifier


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _amp(rate_hz=10_000.0, **cfg):
    """An amplifier on a frictionless, noise-free plant whose sample is out of reach."""
    plant = PlantConfig(coulomb_friction_nm=0.0, viscous_friction_nms_per_rad=0.0,
                        torque_noise_nm=0.0, contact_gap_rad=2.5)
    sample = Sample(label="far", stiffness_at_ref_nm_per_rad=1.0, hardening_per_rad=0.0,
                    damping_nms_per_rad=0.0)
    gripper = SimulatedGripper(MotorFile(plant=plant), sample, 1.0 / rate_hz)
    clock = Clock()
    amp = SimulatedAmplifier(gripper, AmplifierConfig(rate_hz=rate_hz, **cfg), clock=clock)
    return amp, clock


def _state(amp, cmd):
    amp.handle(MessageType.STATE_CONTROL, messages.encode(MessageType.STATE_CONTROL, command=int(cmd)))
    amp.outbox.clear()


def _param(amp, pid, value):
    amp.handle(MessageType.PARAM_WRITE, messages.encode(MessageType.PARAM_WRITE, param_id=int(pid), value=value))
    amp.outbox.clear()


def _fault_codes(amp):
    codes = [messages.decode(MessageType.FAULT_REPORT, p)["fault_code"] for t, p, _ in amp.outbox
             if t is MessageType.FAULT_REPORT]
    amp.outbox.clear()
    return codes


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_amplifier_torque_limit_in_both_directions(sign):
    amp, _ = _amp(torque_limit_nm=0.5)
    _state(amp, StateCommand.ENABLE)
    amp.handle(MessageType.COMMAND, encode_command(1, sign * 0.5, 0))  # at the limit: applied
    assert amp.state == DeviceState.ENABLED and amp.torque_cmd_nm == pytest.approx(sign * 0.5)
    assert _fault_codes(amp) == []
    amp.handle(MessageType.COMMAND, encode_command(2, sign * 0.500001, 0))  # 1 uNm past it
    assert amp.state == DeviceState.FAULT and amp.torque_free
    assert _fault_codes(amp) == [FaultCode.TORQUE_LIMIT]


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_amplifier_position_window_holds_at_each_end_and_faults_one_count_past(sign):
    """Driven slowly (under a count per period) toward one end of a +-5 count window:
    the count equal to the limit is inside, the next one faults with torque off."""
    amp, _ = _amp()
    _param(amp, ParamId.POSITION_LIMIT_MIN_COUNTS, -5)
    _param(amp, ParamId.POSITION_LIMIT_MAX_COUNTS, 5)
    _state(amp, StateCommand.ENABLE)
    limit = 5 if sign > 0 else -5
    seen_at_limit = False
    for seq in range(1, 3000):
        amp.handle(MessageType.COMMAND, encode_command(seq % 256 or 1, sign * 0.0005, 0))
        if abs(amp.count) <= 5:
            assert amp.state == DeviceState.ENABLED, amp.count
            seen_at_limit |= amp.count == limit
        else:
            break
    assert seen_at_limit
    assert amp.count == limit + (1 if sign > 0 else -1)
    assert amp.state == DeviceState.FAULT and amp.torque_free
    assert FaultCode.POSITION_LIMIT in _fault_codes(amp)


def test_amplifier_watchdog_is_torque_free_by_its_timeout_inclusive():
    """The watchdog removes the torque WATCHDOG_LEAD_S before the timeout runs out, so the
    torque is off by max(3 periods, 5 ms) after the last fresh command, inclusive."""
    amp, clock = _amp(rate_hz=1000.0, watchdog_timeout_s=0.01)
    _state(amp, StateCommand.ENABLE)
    amp.handle(MessageType.COMMAND, encode_command(1, 0.01, 0))  # fed at t = 0
    assert amp.watchdog_s == pytest.approx(0.01)
    trip_at = amp.watchdog_s - WATCHDOG_LEAD_S
    clock.t = math.nextafter(trip_at, 0.0)   # just before the lead: still enabled
    amp.poll()
    assert amp.state == DeviceState.ENABLED and amp.watchdog_trips == 0
    clock.t = trip_at                        # at it (inclusive): torque-free
    amp.poll()
    assert amp.state == DeviceState.FAULT and amp.watchdog_trips == 1 and amp.torque_free
