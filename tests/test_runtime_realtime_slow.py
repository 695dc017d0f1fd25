"""The acceptance run: 10 s of the adaptive method at 2 kHz over slcan on a pty, real time.

The simulated amplifier runs in its own process (``hil sim-amp --serve slcan
--time-mode realtime``), the loop in this one with the real-time set-up (best effort),
the MCAP recorder in a third. Its RMSE must be within 20% of the lockstep result of the
same controller on the same sample (the compiled direct trial).

This VM stalls whole processes for 10-70 ms a few times a minute (FACTS.md): the link
timeouts, the amplifier watchdog and the consecutive-lateness stop are widened so that
such a stall is counted (overruns) rather than ending the run; the assertions are about
the result, not the timing.
"""

import numpy as np
import pytest
from _runtime_helpers import AMP_TORQUE_LIMIT_NM, RATE, adaptive_controller, paper_position

from hil.drivers.amplifier import AmplifierDriver
from hil.experiments.trial import run_direct
from hil.recording import read_recording
from hil.runtime.config import LoopConfig, RealtimeConfig, SchedulerConfig, load_safety_config
from hil.runtime.run import BenchRun, mcap_recorder
from hil.runtime.simamp import SimAmpProcess
from hil.runtime.supervisor import Supervisor
from hil.sim.inprocess import make_gripper

SAMPLE = "sponges"  # sample C between A = balloons and B = hard springs (pattern 1)


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_adaptive_run_at_2khz_over_slcan_in_real_time_matches_lockstep(tmp_path):
    ref = paper_position(RATE)
    lockstep = run_direct(adaptive_controller(), make_gripper(SAMPLE, RATE, seed=0),
                          reference_position_rad=ref)
    rmse_lockstep = lockstep.rmse_position_measured_rad

    cfg = SchedulerConfig(scheduler=LoopConfig(rate_hz=RATE, max_consecutive_late_s=1.0),
                          realtime=RealtimeConfig(mode="best_effort"))
    path = tmp_path / "adaptive.mcap"
    with SimAmpProcess("slcan", rate_hz=RATE, time_mode="realtime", sample=SAMPLE,
                       watchdog_ms=500.0, torque_limit_nm=AMP_TORQUE_LIMIT_NM, cpus=[0],
                       rt_priority=30) as amp:
        drv = AmplifierDriver.from_link(amp.link, rate_hz=RATE, telemetry_timeout_s=0.5,
                                        exchange_timeout_s=0.25)
        run = BenchRun(drv, adaptive_controller(), rate_hz=RATE, duration_s=10.0,
                       supervisor=Supervisor(load_safety_config(), RATE),
                       recorder=mcap_recorder(str(path), metadata={"sample": SAMPLE}),
                       scheduler_cfg=cfg, link=amp.link, reference_position_rad=ref)
        res = run.run()
    print(res.format())
    print(f"lockstep RMSE {rmse_lockstep:.5f} rad, real time {res.rmse_position_rad:.5f} rad")
    assert res.stop_reason == "completed", res.stop_detail
    assert res.n_ticks == 20000
    assert abs(res.rmse_position_rad - rmse_lockstep) <= 0.2 * rmse_lockstep
    assert res.final_estimate["ok"] == 1.0
    # the recorder (its own process) got every tick, and the stop record
    assert res.recorder.error is None and res.dropped == 0
    rec = read_recording(path)
    assert rec.n_samples == 20000
    assert np.array_equal(rec.channel("tick"), np.arange(20000))
    assert np.allclose(rec.channel("x_fb_rad"), res.log["x_fb_rad"])


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_lost_telemetry_over_slcan_in_real_time_stops_with_the_torque_off(tmp_path):
    from _runtime_helpers import position_controller

    from hil.runtime.recorder import RawRecordWriter, read_raw_records

    cfg = SchedulerConfig(scheduler=LoopConfig(rate_hz=RATE, max_consecutive_late_s=1.0),
                          realtime=RealtimeConfig(mode="best_effort"))
    path = tmp_path / "mute.raw"
    # the amplifier falls silent 1.5 s after it started (device time)
    with SimAmpProcess("slcan", rate_hz=RATE, time_mode="realtime", sample=SAMPLE,
                       watchdog_ms=500.0, torque_limit_nm=AMP_TORQUE_LIMIT_NM, cpus=[0],
                       rt_priority=30, inject="mute_after_s=1.5") as amp:
        drv = AmplifierDriver.from_link(amp.link, rate_hz=RATE, telemetry_timeout_s=0.3,
                                        exchange_timeout_s=0.15)
        run = BenchRun(drv, position_controller(), rate_hz=RATE, duration_s=5.0,
                       supervisor=Supervisor(load_safety_config(), RATE),
                       recorder=RawRecordWriter(path), scheduler_cfg=cfg, link=amp.link)
        res = run.run()
    assert res.stop_reason == "telemetry_timeout", res.stop_detail
    assert "DISABLE sent" in res.stop_detail
    assert 0.2 < res.n_ticks / RATE < 1.6
    assert "torque free: True" in amp.stderr
    records, stop = read_raw_records(path)
    assert len(records) == res.n_ticks and stop["stop_reason"] == "telemetry_timeout"
