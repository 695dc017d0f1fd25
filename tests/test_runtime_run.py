"""BenchRun over the real driver and the in-process simulated amplifier (lockstep).

The scheduler runs on a fake clock here, so a run takes only its compute time and
stalls are injected exactly; the timing itself is measured in bench/ and in the slow
cross-process test.
"""

from dataclasses import replace

import numpy as np
import pytest
from _runtime_helpers import (
    NO_RT,
    RATE,
    adaptive_controller,
    force_controller,
    gains,
    in_process_amp,
    paper_force,
    paper_position,
    position_controller,
    position_demos,
    supervisor,
)

from hil.control.method import Controller, ControlMode
from hil.errors import UsageError
from hil.experiments.trial import run_direct
from hil.runtime.clock import FakeClock
from hil.runtime.config import LoopConfig, SchedulerConfig
from hil.runtime.recorder import RawRecordWriter, read_raw_records
from hil.runtime.run import BenchRun, mcap_recorder
from hil.runtime.supervisor import Trip
from hil.sim.faults import FaultInjection
from hil.sim.inprocess import make_gripper


def _run(ctrl, sim, seconds=None, *, sup=None, recorder=None, cfg=NO_RT, clock=None, **kw):
    drv = sim.driver()
    run = BenchRun(drv, ctrl, rate_hz=RATE, duration_s=seconds, supervisor=sup or supervisor(),
                   recorder=recorder, scheduler_cfg=cfg, clock=clock or FakeClock(), **kw)
    return run.run(), drv


def _stall_at(ctrl, tick, action):
    """Wrap controller.step so ``action()`` runs inside tick ``tick`` (an injected fault)."""
    step = ctrl.step
    count = {"n": 0}

    def stepped(x):
        if count["n"] == tick:
            action()
        count["n"] += 1
        return step(x)

    ctrl.step = stepped
    return ctrl


@pytest.mark.timeout(120)
def test_bench_run_reproduces_the_direct_trial_exactly():
    # One algorithm, two drivers: the bus run and the compiled direct trial agree.
    seconds = 1.0
    direct = run_direct(position_controller(), make_gripper("sponges", RATE, 0),
                        reference_position_rad=paper_position())
    with in_process_amp("sponges") as sim:
        res, drv = _run(position_controller(), sim, seconds)
    n = int(seconds * RATE)
    assert res.stop_reason == "completed" and res.n_ticks == n
    # The wire carries the torque in 1e-6 Nm steps, so now and then the encoder lands one
    # count (0.31 mrad) the other way; otherwise the two runs are the same.
    count_rad = 2 * np.pi / (6750 * 3.0)
    diff = np.abs(res.log["x_meas_rad"] - direct.log["x_meas_rad"][:n])
    assert diff.max() <= count_rad * 1.0001
    assert np.count_nonzero(diff > 1e-12) < 0.02 * n
    ref = paper_position()[:n]
    expected = np.sqrt(np.mean((direct.log["x_fb_rad"][:n] - ref) ** 2))
    assert res.rmse_position_rad == pytest.approx(expected, rel=2e-3)
    assert np.isnan(res.rmse_force_nm)  # no force reference for a position run
    # every tick answered in time, each command's echo advanced by one
    assert res.not_fresh == 0 and res.link["missing"] == 0
    assert np.all(res.log["tau_sent_nm"] == res.log["tau_ref_nm"])
    # the stop: zero torque then DISABLE, and the driver closed
    assert sim.amp.torque_free and drv.closed


@pytest.mark.timeout(120)
def test_recorder_process_gets_every_tick_and_the_stop_reason(tmp_path):
    path = tmp_path / "run.raw"
    with in_process_amp("sponges") as sim:
        res, _ = _run(position_controller(), sim, 0.5, recorder=RawRecordWriter(path))
    records, stop = read_raw_records(path)
    assert res.recorded == res.n_ticks == len(records) == 1000 and res.dropped == 0
    assert np.array_equal(records["tick"], np.arange(1000))
    assert np.array_equal(records["x_meas_rad"], res.log["x_meas_rad"])
    assert stop["stop_reason"] == "completed"
    assert stop["summary"]["rmse_position_rad"] == pytest.approx(res.rmse_position_rad)
    assert stop["summary"]["n_ticks"] == 1000


@pytest.mark.timeout(120)
def test_mcap_recording_of_a_run(tmp_path):
    from hil.recording import read_recording

    path = tmp_path / "run.mcap"
    with in_process_amp("sponges") as sim:
        res, _ = _run(position_controller(), sim, 0.25,
                      recorder=mcap_recorder(str(path), metadata={"sample": "sponges"}))
    assert res.recorder is not None and res.recorder.error is None
    rec = read_recording(path)
    assert rec.n_samples == res.n_ticks == 500
    assert np.array_equal(rec.channel("x_meas_rad"), res.log["x_meas_rad"])


@pytest.mark.timeout(120)
def test_force_demonstration_asking_ten_times_the_limit_is_refused_before_enabling(tmp_path):
    limit = 1.0
    cmd = paper_force(scale=10.0 * limit / 0.8)  # eq. (20) scaled to peak at 10 x the limit
    path = tmp_path / "refused.raw"
    with in_process_amp("sponges") as sim:
        res, drv = _run(force_controller(cmd), sim, 5.0, recorder=RawRecordWriter(path),
                        sup=supervisor(force_limit_nm=limit, force_command_limit_nm=limit))
        assert sim.amp.torque_free and sim.amp.steps == 0  # never enabled, never stepped
    assert res.stop_reason == "force_command_limit" and res.n_ticks == 0
    k = int(np.argmax(np.abs(cmd) > limit))
    assert res.stop_detail == (
        f"force_command_limit at t = {k / RATE:.4f} s: refused before start: the command "
        f"asks for {cmd[k]:.4g} Nm at t = {k / RATE:.4f} s (peak 10 Nm), above "
        "force_command_limit_nm = 1")
    records, stop = read_raw_records(path)
    assert len(records) == 0 and stop["stop_reason"] == "force_command_limit"
    assert drv.closed


@pytest.mark.timeout(120)
def test_blended_demonstrations_asking_ten_times_the_limit_trip_online(tmp_path):
    # ADAPTIVE computes its force command every tick: the supervisor catches it there.
    a, b = position_demos()
    scale = 10.0 * 1.0 / max(np.abs(a.force_nm).max(), np.abs(b.force_nm).max())
    a10, b10 = (replace(d, force_nm=d.force_nm * scale * 10) for d in (a, b))
    ctrl = Controller(gains(), RATE, ControlMode.ADAPTIVE, demo_a=a10, demo_b=b10)
    path = tmp_path / "trip.raw"
    with in_process_amp("sponges") as sim:
        # force limit above the command limit: the command, not the force, must trip first
        res, drv = _run(ctrl, sim, 5.0, recorder=RawRecordWriter(path),
                        sup=supervisor(force_limit_nm=2.0, force_command_limit_nm=1.0))
        # lockstep: one plant step per command. Ticks 0..k-1 sent their commands, tick k
        # sent zero torque instead, then DISABLE: torque-free one period after the trip.
        assert sim.amp.steps == res.n_ticks
        assert sim.amp.torque_free and sim.amp.torque_cmd_nm == 0.0
    assert res.stop_reason == "force_command_limit"
    log = res.log
    k = res.n_ticks - 1
    assert np.all(np.abs(log["f_cmd_nm"][:k]) <= 1.0) and abs(log["f_cmd_nm"][k]) > 1.0
    # the command of the trip tick was not sent: zero torque went out instead
    assert log["tau_sent_nm"][k] == 0.0 and log["tau_ref_nm"][k] != 0.0
    assert log["stop_code"][k] == Trip.FORCE_COMMAND_LIMIT and np.all(log["stop_code"][:k] == 0)
    assert np.max(np.abs(log["f_rfob_nm"])) < 2.0
    records, stop = read_raw_records(path)
    assert len(records) == res.n_ticks and records["stop_code"][-1] == Trip.FORCE_COMMAND_LIMIT
    assert stop["stop_reason"] == "force_command_limit"


@pytest.mark.timeout(120)
def test_host_stall_stops_the_run_with_reason_overrun(tmp_path):
    clock = FakeClock()
    stall_tick = 300
    ctrl = _stall_at(position_controller(), stall_tick, lambda: clock.advance_s(0.050))
    cfg = SchedulerConfig(scheduler=LoopConfig(max_consecutive_late_s=0.010),
                          realtime=NO_RT.realtime)
    path = tmp_path / "stall.raw"
    with in_process_amp("sponges") as sim:
        res, drv = _run(ctrl, sim, 2.0, cfg=cfg, clock=clock, recorder=RawRecordWriter(path))
        assert sim.amp.torque_free
    # 0.010 s at 2 kHz = 20 consecutive late ticks allowed; the 20th is not run
    assert res.stop_reason == "overrun"
    assert res.timing.max_consecutive_overruns == 20 and res.overruns == 20
    assert res.n_ticks == stall_tick + 1 + 19
    assert "20 consecutive late ticks (limit 20" in res.stop_detail
    records, stop = read_raw_records(path)
    assert len(records) == res.n_ticks and stop["stop_reason"] == "overrun"
    assert drv.closed


@pytest.mark.timeout(120)
def test_lost_telemetry_ends_in_telemetry_timeout(tmp_path):
    # The amplifier falls silent 0.2 s (device time) into the run.
    path = tmp_path / "mute.raw"
    with in_process_amp("sponges", inject=FaultInjection(mute_after_s=0.2)) as sim:
        res, drv = _run(position_controller(), sim, 2.0, recorder=RawRecordWriter(path))
        assert drv.closed
    assert res.stop_reason == "telemetry_timeout"
    assert 0.19 <= res.n_ticks / RATE <= 0.21
    records, stop = read_raw_records(path)
    assert len(records) == res.n_ticks and stop["stop_reason"] == "telemetry_timeout"
    assert np.array_equal(records["tick"], np.arange(res.n_ticks))


@pytest.mark.timeout(120)
def test_estimator_fed_nan_trips_estimator_nonfinite(tmp_path):
    ctrl = adaptive_controller()
    bad_tick = 1200  # 0.6 s: after warm-up, with a healthy estimate

    def poison():  # the estimator's force input filter fed a NaN
        ctrl.estimator.rec["ff"] = np.nan

    _stall_at(ctrl, bad_tick, poison)
    path = tmp_path / "nan.raw"
    with in_process_amp("sponges") as sim:
        res, _ = _run(ctrl, sim, 2.0, recorder=RawRecordWriter(path),
                      reference_position_rad=paper_position())
        assert sim.amp.torque_free
    assert res.stop_reason == "estimator_nonfinite"
    assert res.n_ticks == bad_tick + 1
    log = res.log
    assert log["est_ok"][bad_tick - 1] == 1.0  # healthy before
    assert log["est_status"][bad_tick] == 4.0  # solve gave a non-finite result
    assert np.isfinite(log["tau_ref_nm"]).all()  # the last good estimate was kept
    assert log["tau_sent_nm"][bad_tick] == 0.0
    records, stop = read_raw_records(path)
    assert len(records) == bad_tick + 1 and stop["stop_reason"] == "estimator_nonfinite"


@pytest.mark.timeout(120)
def test_amplifier_fault_is_reported():
    with in_process_amp("sponges", inject=FaultInjection(fault_after_s=0.1, fault_code=6)) as sim:
        res, drv = _run(position_controller(), sim, 1.0)
    assert res.stop_reason == "amplifier_fault"
    assert "faulted" in res.stop_detail and drv.closed
    assert 0.09 <= res.n_ticks / RATE <= 0.11


@pytest.mark.timeout(120)
def test_ctrl_c_stops_safely_and_closes_the_recording(tmp_path):
    ctrl = position_controller()

    def interrupt():
        raise KeyboardInterrupt

    _stall_at(ctrl, 100, interrupt)
    path = tmp_path / "int.raw"
    with in_process_amp("sponges") as sim:
        res, drv = _run(ctrl, sim, 1.0, recorder=RawRecordWriter(path))
        assert sim.amp.torque_free and drv.closed
    assert res.stop_reason == "interrupted" and res.n_ticks == 100
    records, stop = read_raw_records(path)
    assert len(records) == 100 and stop["stop_reason"] == "interrupted"


@pytest.mark.timeout(120)
def test_a_bug_in_the_loop_is_raised_after_the_safe_stop(tmp_path):
    ctrl = position_controller()

    def bug():
        raise ZeroDivisionError("a bug")

    _stall_at(ctrl, 50, bug)
    path = tmp_path / "bug.raw"
    with in_process_amp("sponges") as sim:
        drv = sim.driver()
        run = BenchRun(drv, ctrl, rate_hz=RATE, duration_s=1.0, supervisor=supervisor(),
                       recorder=RawRecordWriter(path), scheduler_cfg=NO_RT, clock=FakeClock())
        with pytest.raises(ZeroDivisionError, match="a bug"):
            run.run()
        assert sim.amp.torque_free and drv.closed
    assert run.result.stop_reason == "exception"
    records, stop = read_raw_records(path)
    assert len(records) == 50
    assert stop["stop_reason"] == "exception"
    assert stop["summary"]["stop_detail"].endswith("ZeroDivisionError: a bug")


def test_a_rate_the_link_cannot_carry_is_refused_with_the_budget():
    from hil.drivers.link_config import load_link

    with in_process_amp("sponges", rate=4000.0) as sim:
        ctrl = position_controller(4000.0)
        with pytest.raises(UsageError, match=r"link 'slcan adapter \(simulated on a pty\)': 4000 "
                                             r"Hz cannot be carried on this link\. classic CAN 1 "
                                             r"Mbit/s.*at most 3704 Hz worst case"):
            BenchRun(sim.driver(), ctrl, rate_hz=4000.0, duration_s=1.0,
                     supervisor=supervisor(4000.0), link=load_link("slcan-pty"))


def test_mismatched_rates_and_durations_are_refused():
    with in_process_amp("sponges") as sim:
        drv = sim.driver()
        with pytest.raises(UsageError, match="the controller runs at 1000 Hz, the run at 2000 Hz"):
            BenchRun(drv, position_controller(1000.0), rate_hz=RATE, duration_s=1.0,
                     supervisor=supervisor())
        with pytest.raises(UsageError, match=r"duration_s = 11 s is longer than the command "
                                             r"\(10 s left\)"):
            BenchRun(drv, position_controller(), rate_hz=RATE, duration_s=11.0,
                     supervisor=supervisor())
        drv.close()


@pytest.mark.timeout(120)
def test_a_recorder_that_falls_behind_costs_counted_drops_not_the_deadline(tmp_path):
    from _runtime_helpers import SlowRawWriter

    path = tmp_path / "slow.raw"
    with in_process_amp("sponges") as sim:
        # a 16-record ring (8 ms) and a writer that needs 50 ms per block
        res, _ = _run(position_controller(), sim, 1.0, ring_s=0.001,
                      recorder=SlowRawWriter(path, 0.05))
    assert res.stop_reason == "completed" and res.n_ticks == 2000
    assert res.dropped > 0
    assert res.recorded + res.dropped == res.n_ticks
    records, stop = read_raw_records(path)
    assert len(records) == res.recorded
    assert np.all(np.diff(records["tick"]) > 0)  # in order, gaps where records were dropped
    assert stop["summary"]["dropped"] == res.dropped


def test_require_mode_refuses_to_start_and_names_what_failed():
    from hil.runtime.config import RealtimeConfig
    from hil.runtime.realtime import RealtimeError

    cfg = SchedulerConfig(realtime=RealtimeConfig(mode="require", cpus=[4095],
                                                  lock_memory=False))
    with in_process_amp("sponges") as sim:
        drv = sim.driver()
        run = BenchRun(drv, position_controller(), rate_hz=RATE, duration_s=1.0,
                       supervisor=supervisor(), scheduler_cfg=cfg, clock=FakeClock())
        with pytest.raises(RealtimeError, match=r"not obtained: CPU affinity \[4095\]: EINVAL"):
            run.run()
        assert sim.amp.steps == 0 and sim.amp.torque_free and drv.closed


@pytest.mark.timeout(60)
def test_no_amplifier_on_the_link_is_a_start_up_error(tmp_path):
    from hil.drivers.amplifier import AmplifierDriver
    from hil.drivers.transports import CanTransport
    from hil.errors import LinkTimeoutError

    drv = AmplifierDriver(CanTransport(1, interface="virtual", channel="hil-test-nobody"),
                          rate_hz=RATE, reply_timeout_s=0.05)
    path = tmp_path / "none.raw"
    run = BenchRun(drv, position_controller(), rate_hz=RATE, duration_s=1.0,
                   supervisor=supervisor(), recorder=RawRecordWriter(path),
                   scheduler_cfg=NO_RT, clock=FakeClock())
    with pytest.raises(LinkTimeoutError, match="no IDENTITY within 0.05 s"):
        run.run()
    assert drv.closed and run.result is None
    records, stop = read_raw_records(path)
    assert len(records) == 0 and stop["stop_reason"].startswith("not started: LinkTimeoutError")


@pytest.mark.timeout(120)
def test_the_loop_allocates_nothing_that_lives_on():
    # Once warm, a tick (controller, supervisor, driver, in-process amplifier, hand-off)
    # leaves no Python objects behind: traced memory flat, gc generation-0 count unchanged.
    import gc
    import tracemalloc

    ctrl = position_controller()
    marks = {}

    def mark():
        marks[len(marks)] = (tracemalloc.get_traced_memory()[0], gc.get_count()[0])

    step = ctrl.step
    n = {"k": 0}

    def stepped(x):
        if n["k"] in (1000, 3900):
            mark()
        n["k"] += 1
        return step(x)

    ctrl.step = stepped
    tracemalloc.start()
    try:
        with in_process_amp("sponges") as sim:
            res, _ = _run(ctrl, sim, 2.0)
    finally:
        tracemalloc.stop()
    assert res.stop_reason == "completed"
    (mem0, gen0_a), (mem1, gen0_b) = marks[0], marks[1]
    assert mem1 - mem0 < 4096  # 2900 ticks: well under 2 bytes a tick
    assert gen0_b == gen0_a
