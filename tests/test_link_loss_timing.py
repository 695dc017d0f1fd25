"""Link loss detected on time, over slcan and socketcand, the simulated amplifier in its own
process (issue 11): host detection <= 3 periods from the due time of the first missing
telemetry, amplifier torque-free <= max(3 periods, 5 ms) after the last command it heard
(inclusive), strictly, in every trial where the process concerned was scheduled when it
had to act. Starved trials (the process off the CPU, not by its choice, for more than 0.1
period then: hil.runtime.linkloss) are counted and printed apart with their figures, and
false alarms of the strict timeouts too (run with -s). If more than half of the trials are
starved for either side there is nothing to judge: the test says so by skipping, loudly.

Both processes take SCHED_FIFO on their own CPU where allowed (the amplifier is its own
hardware at the bench; the host loop's real-time set-up is configs/scheduler.toml's).
"""

from __future__ import annotations

import math

import pytest

from hil.runtime.config import load_scheduler_config
from hil.runtime.linkloss import add_watchdog_figures, run_trials
from hil.runtime.realtime import RealtimeSession
from hil.runtime.simamp import SimAmpProcess

TRIALS = 20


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
    # the spec, strictly, in every trial where the process was scheduled (measured at load
    # 3-4: host 2.50-2.84 periods, amplifier 4.950-4.962 ms; docs/runtime.md)
    assert all(t.detect_periods <= 3.0 for t in host), rep.format()
    assert all(t.watchdog_s <= rep.watchdog_limit_s for t in ampok), rep.format()
