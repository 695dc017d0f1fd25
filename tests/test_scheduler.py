"""Fixed-rate scheduler: deadline bookkeeping, overrun counts and stop reasons.

Exact counts come from a fake clock with a stall of exactly X ns injected inside a tick;
one test injects a real time.sleep stall and asserts a lower bound only (logic, not timing).
"""

import time

import numpy as np
import pytest

from hil.errors import UsageError
from hil.runtime.clock import FakeClock, MonotonicClock
from hil.runtime.config import LoopConfig, OverrunPolicy, load_scheduler_config
from hil.runtime.scheduler import Scheduler

MS = 1_000_000


def _stalling_tick(sched, clock, stall_at, stall_ns, compute_ns=0):
    calls = []

    def tick(i):
        calls.append(i)
        clock.advance_ns(compute_ns)
        sched.lap(0)
        if i == stall_at:
            clock.advance_ns(stall_ns)
        sched.lap(1)
        sched.lap(2)
        return True

    return tick, calls


def test_on_time_run_has_zero_lateness_and_no_overruns():
    clock = FakeClock()
    s = Scheduler(1000.0, LoopConfig(), clock=clock)
    tick, calls = _stalling_tick(s, clock, -1, 0, compute_ns=100_000)
    r = s.run(tick, 500)
    assert r.stop_reason == "completed"
    assert calls == list(range(500))
    assert r.stats.n_ticks == 500 and r.stats.overruns == 0
    assert r.stats.lateness_max_us == 0.0
    # the control stage took exactly the injected 100 us every tick
    assert r.stats.stage("io").p50_us == 100.0
    assert r.stats.stage("tick").max_us == 100.0
    # absolute deadlines: the last tick started exactly 499 periods after the first
    assert clock.t_ns == s.t0_ns + 499 * MS + 100_000


@pytest.mark.parametrize("rate_hz, stall_ms, expected", [
    (1000.0, 5.5, 5),    # deadlines 1..5 ms after the stalled tick's start are passed
    (2000.0, 5.5, 10),   # 0.5 ms period: 11 deadlines passed, the 11th by only 0 us
    (4000.0, 2.6, 10),   # 0.25 ms: 10 deadlines passed by more than 0.1 period
    (1000.0, 0.05, 0),   # a stall shorter than the period costs nothing
])
def test_stall_costs_exactly_the_deadlines_it_spans(rate_hz, stall_ms, expected):
    clock = FakeClock()
    s = Scheduler(rate_hz, LoopConfig(max_consecutive_late_s=1.0), clock=clock)
    stall_ns = int(stall_ms * MS)
    tick, _ = _stalling_tick(s, clock, 20, stall_ns)
    r = s.run(tick, 200)
    period = s.period_ns
    threshold = s.late_threshold_ns
    # tick 20 + j starts (stall) - j periods late; it is an overrun if that exceeds 0.1 P
    manual = sum(1 for j in range(1, 1000) if stall_ns - j * period > threshold)
    assert manual == expected
    assert r.stats.overruns == expected
    assert r.stats.max_consecutive_overruns == expected
    assert r.stats.late_episodes == (1 if expected else 0)
    assert r.stop_reason == "completed" and r.stats.n_ticks == 200
    late_rows = np.flatnonzero(r.lateness_ns > threshold)
    assert list(late_rows) == list(range(21, 21 + expected))
    if expected:
        assert r.lateness_ns[21] == stall_ns - period
        assert r.stats.lateness_max_us == (stall_ns - period) / 1e3


def test_consecutive_misses_stop_the_run_with_reason_overrun():
    clock = FakeClock()
    # 3 ms of consecutive lateness allowed at 1 kHz -> stop at the 3rd late tick
    s = Scheduler(1000.0, LoopConfig(max_consecutive_late_s=0.003), clock=clock)
    assert s.max_consecutive == 3
    tick, calls = _stalling_tick(s, clock, 10, 10 * MS)
    r = s.run(tick, 100)
    assert r.stop_reason == "overrun"
    # ticks 11 and 12 ran late; the 3rd late one (would be 13) is not run
    assert calls[-1] == 12
    assert r.stats.n_ticks == 13
    assert r.stats.overruns == 3
    assert r.stats.max_consecutive_overruns == 3
    assert r.stats.late_episodes == 1
    assert r.stop_slot == 13


def test_skip_to_next_skips_and_counts_the_missed_slots():
    clock = FakeClock()
    cfg = LoopConfig(overrun_policy=OverrunPolicy.SKIP_TO_NEXT, max_consecutive_late_s=1.0)
    s = Scheduler(1000.0, cfg, clock=clock)
    tick, calls = _stalling_tick(s, clock, 10, int(5.5 * MS))
    r = s.run(tick, 100)
    # slots 11..15 passed during the stall; the loop resumes on time at slot 16
    assert r.stats.skipped == 5
    assert r.stats.overruns == 5
    assert r.stats.late_episodes == 1
    assert r.stats.n_ticks == 95
    assert r.stats.lateness_max_us == 0.0
    assert r.stop_reason == "completed"
    assert calls == list(range(95))


def test_skip_to_next_still_stops_after_too_many_missed_slots():
    clock = FakeClock()
    cfg = LoopConfig(overrun_policy="skip_to_next", max_consecutive_late_s=0.004)
    s = Scheduler(1000.0, cfg, clock=clock)
    tick, _ = _stalling_tick(s, clock, 10, int(7.5 * MS))
    r = s.run(tick, 100)
    assert r.stop_reason == "overrun"
    assert r.stats.skipped == 7


def test_two_stalls_are_two_episodes():
    clock = FakeClock()
    s = Scheduler(1000.0, LoopConfig(max_consecutive_late_s=1.0), clock=clock)

    def tick(i):
        if i in (10, 50):
            clock.advance_ns(3 * MS + MS // 2)
        return True

    r = s.run(tick, 100)
    assert r.stats.overruns == 6 and r.stats.late_episodes == 2
    assert r.stats.max_consecutive_overruns == 3


def test_late_wake_up_counts_even_without_a_long_tick():
    # A wake-up 0.2 period late (e.g. the VM stalled the sleeping process) is an overrun.
    clock = FakeClock(wake_latency_ns=200_000)
    s = Scheduler(1000.0, LoopConfig(max_consecutive_late_s=1.0), clock=clock)
    r = s.run(lambda i: True, 50)
    assert r.stats.overruns == 50
    assert r.stats.lateness_p50_us == 200.0


def test_tick_returning_false_stops_with_reason_stopped():
    s = Scheduler(1000.0, clock=FakeClock())
    r = s.run(lambda i: i < 9, 100)
    assert r.stop_reason == "stopped" and r.stats.n_ticks == 10


def test_exception_in_tick_propagates_after_the_result_is_kept():
    s = Scheduler(1000.0, clock=FakeClock())

    def tick(i):
        if i == 7:
            raise RuntimeError("boom")
        return True

    with pytest.raises(RuntimeError, match="boom"):
        s.run(tick, 100)
    assert s.result is not None
    assert s.result.stop_reason == "exception"
    assert s.result.stats.n_ticks == 7


def test_bad_arguments_are_refused():
    with pytest.raises(UsageError, match="rate_hz must be > 0 and <= 20000, got 0"):
        Scheduler(0.0)
    with pytest.raises(UsageError, match="n_slots must be >= 1, got 0"):
        Scheduler(1000.0, clock=FakeClock()).run(lambda i: True, 0)
    with pytest.raises(UsageError, match="stage names must be unique"):
        Scheduler(1000.0, stages=("io", "io"))


def test_default_config_file_loads():
    cfg = load_scheduler_config()
    assert cfg.scheduler.overrun_policy is OverrunPolicy.RUN_LATE_AND_COUNT
    assert cfg.scheduler.spin_s == pytest.approx(200e-6)
    assert cfg.realtime.mode == "best_effort"


@pytest.mark.timeout(30)
def test_real_sleep_stall_is_counted_on_the_real_clock():
    # 1 kHz on the real clock; a 20 ms sleep inside tick 50 spans at least 19 deadlines.
    # Other stalls of this VM can only add overruns, so the assertion is a lower bound.
    s = Scheduler(1000.0, LoopConfig(max_consecutive_late_s=10.0))
    assert isinstance(s.clock, MonotonicClock)

    def tick(i):
        if i == 50:
            time.sleep(0.020)
        return True

    r = s.run(tick, 300)
    assert r.stop_reason == "completed"
    assert r.stats.n_ticks == 300
    assert r.stats.overruns >= 19
    assert r.stats.max_consecutive_overruns >= 19
    # the tick after the stall started at least 19 ms late
    assert r.lateness_ns[51] >= 19 * MS
