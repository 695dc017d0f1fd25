"""Stop reasons and refusals no other test showed: link_lost, amplifier_disabled,
stale_sequence as the end of a run; a supervisor trip closing the MCAP file with its
reason; a position command refused before start; the host seeing the heartbeat stop;
every refusal of GainsConfig.check_rate.

Runs are BenchRun over the real driver and the in-process simulated amplifier
(lockstep, scheduler on a fake clock, as in test_runtime_run.py); each fault is
injected at a known tick from inside the loop.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _runtime_helpers import RATE, adaptive_controller, gains, in_process_amp, position_controller, supervisor

from firmware_protocol import messages
from firmware_protocol.enums import MessageType, StateCommand
from hil.errors import ConfigError, LinkTimeoutError
from hil.recording import read_recording
from hil.runtime.clock import FakeClock
from hil.runtime.config import LinkWatchConfig, SafetyConfig
from hil.runtime.recorder import RawRecordWriter, read_raw_records
from hil.runtime.run import BenchRun, mcap_recorder
from hil.runtime.supervisor import Supervisor

from _runtime_helpers import NO_RT  # isort: skip


def _at_tick(ctrl, tick, action):
    """``action()`` runs inside tick ``tick`` (before the controller's step)."""
    step = ctrl.step
    n = {"k": 0}

    def stepped(x):
        if n["k"] == tick:
            action()
        n["k"] += 1
        return step(x)

    ctrl.step = stepped
    return ctrl


def _run(ctrl, sim, seconds, *, sup=None, recorder=None, drv=None, **kw):
    drv = drv or sim.driver()
    run = BenchRun(drv, ctrl, rate_hz=RATE, duration_s=seconds, supervisor=sup or supervisor(),
                   recorder=recorder, scheduler_cfg=NO_RT, clock=FakeClock(), **kw)
    return run.run(), drv


def test_amplifier_disabled_mid_run_is_the_stop_reason(tmp_path):
    path = tmp_path / "disabled.raw"
    with in_process_amp("sponges") as sim:
        def disable():  # the amplifier goes to DISABLED on its own (another master, a switch)
            sim.amp.handle(MessageType.STATE_CONTROL,
                           messages.encode(MessageType.STATE_CONTROL, command=int(StateCommand.DISABLE)))

        # the telemetry of a disabled amplifier does not echo the commands it ignores: a
        # driver with the default 3-period timeout would call that a lost link first
        res, drv = _run(_at_tick(position_controller(), 400, disable), sim, 2.0,
                        recorder=RawRecordWriter(path), drv=sim.driver(telemetry_timeout_s=1.0))
        assert sim.amp.torque_free and drv.closed
    assert res.stop_reason == "amplifier_disabled", res.stop_detail
    assert "reports itself disabled" in res.stop_detail
    assert 400 <= res.n_ticks <= 403
    records, stop = read_raw_records(path)
    assert len(records) == res.n_ticks and stop["stop_reason"] == "amplifier_disabled"


def test_stale_sequence_mid_run_is_the_stop_reason(tmp_path):
    """The amplifier answers every command but its echo stops advancing (it takes each new
    command for a stale one): with a long telemetry timeout, stale_sequence trips first."""
    sup = Supervisor(SafetyConfig(link=LinkWatchConfig(telemetry_timeout_periods=1000,
                                                      stale_sequence_periods=3)), RATE)
    path = tmp_path / "stale.raw"
    with in_process_amp("sponges") as sim:
        def stick():  # half the sequence space ahead: every later command looks stale
            sim.amp.last_seq = (sim.amp.last_seq + 128) % 256

        drv = sim.driver(telemetry_timeout_s=5.0)
        res, drv = _run(_at_tick(position_controller(), 300, stick), sim, 2.0, sup=sup,
                        recorder=RawRecordWriter(path), drv=drv)
        assert sim.amp.torque_free
    assert res.stop_reason == "stale_sequence", res.stop_detail
    assert "echoed sequence stuck at" in res.stop_detail
    assert 300 <= res.n_ticks <= 305
    records, stop = read_raw_records(path)
    assert stop["stop_reason"] == "stale_sequence" and len(records) == res.n_ticks


def test_link_lost_mid_run_is_the_stop_reason(tmp_path):
    """The bus goes away under the driver (adapter unplugged): the send fails, the run
    ends with link_lost and says why; the recording closes with the same reason."""
    path = tmp_path / "lost.raw"
    with in_process_amp("sponges") as sim:
        drv = sim.driver()
        res, drv = _run(_at_tick(position_controller(), 500, lambda: drv.transport.bus.shutdown()), sim, 2.0,
                        recorder=RawRecordWriter(path), drv=drv)
    assert res.stop_reason == "link_lost", res.stop_detail
    assert "send failed" in res.stop_detail
    records, stop = read_raw_records(path)
    assert stop["stop_reason"] == "link_lost" and len(records) == res.n_ticks
    assert 499 <= res.n_ticks <= 501


def test_supervisor_trip_on_the_simulated_bench_closes_the_mcap_file_with_its_reason(tmp_path):
    path = tmp_path / "trip.mcap"
    with in_process_amp("hard_springs") as sim:
        res, drv = _run(position_controller(), sim, 5.0, sup=supervisor(force_limit_nm=0.3),
                        recorder=mcap_recorder(str(path)))
        assert sim.amp.torque_free and drv.closed
    assert res.stop_reason == "force_limit"
    assert "|f_rfob| = " in res.stop_detail and "> force_limit_nm = 0.3" in res.stop_detail
    rec = read_recording(path)
    assert rec.stop_reason == "force_limit" and not rec.truncated
    assert rec.n_samples == res.n_ticks > 0
    # the tick that tripped is the file's last (the limit also covers the predicted force,
    # so the measured one may still be just under it: 0.29 N m seen)
    assert rec.channel("tick")[-1] == res.n_ticks - 1
    assert np.max(np.abs(rec.channel("f_rfob_nm"))) > 0.25


def test_position_command_outside_the_window_is_refused_before_start(tmp_path):
    path = tmp_path / "refused.raw"
    ctrl = position_controller()
    x = ctrl.table[:, 0]
    k = int(np.argmax(x > 0.2))
    with in_process_amp("sponges") as sim:
        res, drv = _run(ctrl, sim, 10.0, sup=supervisor(position_max_rad=0.2),
                        recorder=RawRecordWriter(path))
        assert sim.amp.torque_free and sim.amp.steps == 0  # never enabled, never stepped
    assert res.stop_reason == "position_limit" and res.n_ticks == 0
    assert res.stop_detail == (
        f"position_limit at t = {k / RATE:.4f} s: refused before start: the command asks for "
        f"{x[k]:.4g} rad at t = {k / RATE:.4f} s, outside [-0.35, 0.2] rad")
    records, stop = read_raw_records(path)
    assert len(records) == 0 and stop["stop_reason"] == "position_limit"


def test_adaptive_runs_are_not_refused_in_advance():
    """ADAPTIVE blends online: its commands are checked each tick, not before start."""
    with in_process_amp("sponges") as sim:
        res, _ = _run(adaptive_controller(), sim, 0.05, sup=supervisor(position_max_rad=1.0))
    assert res.stop_reason == "completed" and res.n_ticks == 100


def test_host_detects_heartbeat_loss_after_three_periods_and_not_before():
    t = [0.0]
    with in_process_amp("sponges") as sim:
        drv = sim.driver(clock=lambda: t[0])
        drv.connect()
        hb = drv.heartbeat_period_s
        drv.service(0.0)            # frames received at t = 0
        sim.amp.muted = True        # the amplifier falls silent
        t[0] = 3 * hb               # exactly three heartbeat periods of silence: still up
        drv.service(0.0)
        t[0] = math.nextafter(3 * hb, 1.0)
        with pytest.raises(LinkTimeoutError, match=r"no frames \(heartbeat\) for .*DISABLE sent"):
            drv.service(0.0)


@pytest.mark.parametrize("change, rate_hz, message", [
    ({}, 99.0, "loop rate 99 Hz: must be >= 100 and <= 100000 Hz"),
    ({}, 100_001.0, "loop rate 100001 Hz: must be >= 100 and <= 100000 Hz"),
    ({"observer": {"dob_cutoff_rad_s": 800.0}}, 700.0, "too slow for the DOB cutoff 800 rad/s"),
    ({"observer": {"dob_cutoff_rad_s": 100.0}}, 400.0,
     "loop rate 400 Hz: excitation up to 100 Hz needs >= 5 samples a period, i.e. a rate >= 500 Hz"),
    ({"estimator": {"contact_window_s": 0.002}}, 2000.0,
     "loop rate 2000 Hz: estimator.contact_window_s = 0.002 s holds fewer than 8 samples"),
    ({"estimator": {"method": "paper", "window_s": 0.002}}, 2000.0,
     "loop rate 2000 Hz: estimator.window_s = 0.002 s holds fewer than 8 samples"),
    ({"excitation": {"window_s": 0.003}}, 2000.0,
     "loop rate 2000 Hz: excitation.window_s = 0.003 s holds fewer than 8 samples"),
    ({"excitation": {"modes": ["mrs", "bilateral"]}}, 2000.0, "excitation.modes: unknown mode(s) ['bilateral']"),
    ({"feedback": {"lowpass_hz": 400.0}}, 2000.0, "loop rate 2000 Hz is too slow for feedback.lowpass_hz = 400"),
])
def test_check_rate_refuses_each_unworkable_setting_saying_why(change, rate_hz, message):
    g = gains()
    update = {key: getattr(g, key).model_copy(update=sub) for key, sub in change.items()}
    cfg = g.model_copy(update=update)
    with pytest.raises(ConfigError) as info:
        cfg.check_rate(rate_hz)
    assert message in str(info.value)
    g.check_rate(2000.0)  # the defaults at 2 kHz: accepted
