"""Link loss detected on time, over slcan and socketcand, the simulated amplifier in its own
process (issue 11): host detection <= 3 periods from the due time of the first missing
telemetry, amplifier torque-free <= max(3 periods, 5 ms) after the last command it heard
(inclusive), in at least 90% of the trials where the process concerned was scheduled when
it had to act (in every one with HIL_STRICT_TIMING=1: see the end of the test). Starved
trials (the process off the CPU, not by its choice, for more than 0.1 period then:
hil.runtime.linkloss) are counted and printed apart with their figures, and false alarms
of the strict timeouts too (run with -s). If more than half of the trials are starved for
either side there is nothing to judge: the test says so by skipping, loudly.

Both processes take SCHED_FIFO on their own CPU where allowed (the amplifier is its own
hardware at the bench; the host loop's real-time set-up is configs/scheduler.toml's).
"""

from __future__ import annotations

import math
import os

import pytest

from hil.runtime.config import load_scheduler_config
from hil.runtime.linkloss import LossReport, LossTrial, add_watchdog_figures, run_trials
from hil.runtime.realtime import RealtimeSession
from hil.runtime.simamp import SimAmpProcess

TRIALS = 20
SPEC_FRACTION = 0.9  # of the judged trials, at least, within the spec (see below)


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize("serve", ["slcan", "socketcand"])
def test_link_loss_detected_within_spec(serve):
    rate = 1000.0
    amp = SimAmpProcess(serve, rate_hz=rate, time_mode="realtime", sample="sponges",
                        cpus=[0], rt_priority=30).start()
    try:
        with RealtimeSession(load_scheduler_config().realtime, duration_s=240):
            rep = run_trials(amp.link, rate, TRIALS)
    finally:
        err = amp.close()
    add_watchdog_figures(rep, err)
    print(f"\n{serve}: {rep.format()}")
    # logic and counts, whatever the scheduling: every silence is detected by the host and
    # ends torque-free at the amplifier, each trip reported with its figures
    assert len(rep.trials) >= TRIALS // 2, rep.format()  # the rest: false alarms, retried
    assert all(t.detect_periods <= 20.0 for t in rep.trials), rep.format()
    assert all(math.isfinite(t.watchdog_s) for t in rep.trials), rep.format()
    host = rep.host_scheduled()
    ampok = rep.amp_scheduled()
    if len(host) < TRIALS // 2 or len(ampok) < TRIALS // 2:
        pytest.skip(f"MORE THAN HALF OF THE TRIALS STARVED, nothing to judge: {rep.format()}")
    # the spec in the trials where the process was scheduled. On a shared VM a side can be
    # late while its thread was executing all along (the hypervisor's stalls show no steal
    # here; seen: a 496 us watchdog check gap, a host wait ending 1.7 ms late), which no
    # classification can tell from slow code. So CI asserts the count: at least
    # SPEC_FRACTION of the judged trials meet the spec (a watchdog without its lead, or a
    # detection a period late, fails every trial); HIL_STRICT_TIMING=1 (a quiet machine, the
    # acceptance run) asserts every one. Figures: docs/runtime.md, "Link loss".
    host_late = [t for t in host if t.detect_periods > 3.0]
    amp_late = [t for t in ampok if t.watchdog_s > rep.watchdog_limit_s]
    if os.environ.get("HIL_STRICT_TIMING") == "1":
        assert not host_late and not amp_late, rep.format()
    assert len(host_late) <= (1 - SPEC_FRACTION) * len(host), rep.format()
    assert len(amp_late) <= (1 - SPEC_FRACTION) * len(ampok), rep.format()


def _trip_line(seq, el_us, gap_us, off_us, late_us, rq="0", steal="0"):
    return (f"sim-amp: watchdog trip {el_us} us after the last command (seq {seq}; limit 5000 "
            f"us); {rq} us on the run queue in the last 1 ms; check gap {gap_us} us, {off_us} us "
            f"off the CPU; spin began {late_us} us late; steal {steal} us\n")


def test_classification_reads_each_trip_once_and_names_the_starved():
    """The bookkeeping, without timing: which trial is starved for which side, by what."""
    rep = LossReport(1000.0, 3.0, 5e-3, 100e-6)
    rep.trials = [LossTrial(2.75, 0.0, last_seq=10),
                  LossTrial(2.99, 0.0, last_seq=10, host_off_cpu_s=150e-6),  # host starved
                  LossTrial(2.70, 0.0, last_seq=254)]
    err = (_trip_line(12, 4751, 5, 0, 300)  # trial 1: spun, on time
           + _trip_line(11, 6078, 1721, 1638, 71)  # trial 2: 1.6 ms off the CPU in the gap
           + _trip_line(1, 5345, 5343, 5222, 1592, rq="?", steal="?"))  # 3: wait woke late
    add_watchdog_figures(rep, err)
    assert [t.watchdog_s for t in rep.trials] == pytest.approx([4.751e-3, 6.078e-3, 5.345e-3])
    assert rep.host_scheduled() == [rep.trials[0], rep.trials[2]]
    assert rep.amp_scheduled() == [rep.trials[0]]
    assert math.isnan(rep.trials[2].amp_run_queue_s)
    text = rep.format()
    assert "host starved (1): 2.99 periods (150 us off the CPU" in text
    assert "amplifier starved (2): 6.078 ms (check gap 1721 us, 1638 us off the CPU" in text
    assert "5.345 ms (check gap 5343 us, 5222 us off the CPU, spin 1592 us late" in text
