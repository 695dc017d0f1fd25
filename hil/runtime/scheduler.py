"""Fixed-rate scheduler: absolute deadlines on the monotonic clock, sleep then spin.

Deadline ``k`` is ``t0 + k * period``: a late tick never shifts the grid, so the loop does
not drift. Each tick's lateness (start minus deadline) and the compute time of each stage
are written by index into int64 arrays allocated before the loop starts, so the tick
allocates nothing that lives on; statistics are computed once the run is over.

Overruns are never silent. A tick that starts more than ``late_threshold_periods`` after
its deadline is an overrun; with ``run_late_and_count`` it runs at once and is counted,
with ``skip_to_next`` the slots already passed are skipped and counted. When ticks have
been late for ``max_consecutive_late_s`` in a row the run stops with reason ``"overrun"``
(the caller then puts the motor in its safe state).

The tick function is called as ``tick(i)`` with ``i`` the number of ticks already run; it
returns True to go on, False to stop (reason ``"stopped"``). Inside a tick,
``scheduler.lap(stage)`` closes the compute-time measurement of ``stages[stage]``.
An exception raised by the tick propagates, after ``result`` has been filled in with
reason ``"exception"``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from hil.errors import UsageError
from hil.runtime.clock import Clock, MonotonicClock
from hil.runtime.config import LoopConfig, OverrunPolicy
from hil.runtime.timing import StageStats, TimingStats, percentiles_us

DEFAULT_STAGES = ("io", "control", "handoff")

STOP_COMPLETED = "completed"
STOP_OVERRUN = "overrun"
STOP_STOPPED = "stopped"
STOP_EXCEPTION = "exception"


@dataclass(frozen=True)
class ScheduleResult:
    """Outcome of :meth:`Scheduler.run`.

    ``lateness_ns`` and ``stage_ns`` (shape ``(len(stages) + 1, n_ticks)``, last row the
    whole tick) are the raw per-tick arrays, trimmed to the ticks that ran.
    ``stop_slot`` is the slot at which the loop stopped (``n_slots`` when it completed).
    """

    stop_reason: str
    stop_slot: int
    stats: TimingStats
    lateness_ns: np.ndarray
    stage_ns: np.ndarray


class Scheduler:
    """Run a tick function at a fixed rate; see the module docstring.

    Parameters
    ----------
    rate_hz:
        Loop rate; overrides ``cfg.rate_hz``. The period is rounded to whole ns.
    cfg:
        ``[scheduler]`` section (spin time, overrun threshold and policy, stop limit).
    stages:
        Names of the stages the tick closes with :meth:`lap`, in order.
    clock:
        Defaults to :class:`MonotonicClock`; tests pass a :class:`FakeClock`.
    """

    def __init__(
        self,
        rate_hz: float | None = None,
        cfg: LoopConfig | None = None,
        *,
        stages: Sequence[str] = DEFAULT_STAGES,
        clock: Clock | None = None,
    ) -> None:
        self.cfg = cfg if cfg is not None else LoopConfig()
        rate = float(self.cfg.rate_hz if rate_hz is None else rate_hz)
        if not 0.0 < rate <= 20_000.0:
            raise UsageError(f"rate_hz must be > 0 and <= 20000, got {rate:g}")
        self.period_ns = int(round(1e9 / rate))
        self.rate_hz = 1e9 / self.period_ns
        self.spin_ns = int(round(self.cfg.spin_s * 1e9))
        self.late_threshold_ns = int(round(self.cfg.late_threshold_periods * self.period_ns))
        self.policy = OverrunPolicy(self.cfg.overrun_policy)
        self.max_consecutive = self.cfg.max_consecutive_overruns(self.rate_hz)
        self.stages = tuple(stages)
        if len(set(self.stages)) != len(self.stages) or "tick" in self.stages:
            raise UsageError(f"stage names must be unique and not 'tick', got {self.stages}")
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.result: ScheduleResult | None = None
        # Per-tick state read by the tick function (plain attributes: cheap to read).
        self.t0_ns = 0
        self.slot = 0
        self.deadline_ns = 0
        self.lateness_ns = 0
        self._row = 0
        self._lap_ns = 0
        self._stop_requested = False
        self._stage_ns = np.zeros((len(self.stages) + 1, 1), dtype=np.int64)
        self._lateness = np.zeros(1, dtype=np.int64)
        self._prepared = 0

    # -- inside a tick -------------------------------------------------------------------
    def lap(self, stage: int) -> None:
        """Close stage ``stage`` of the current tick: time since the tick start or last lap."""
        now = self.clock.now_ns()
        self._stage_ns[stage, self._row] = now - self._lap_ns
        self._lap_ns = now

    def request_stop(self) -> None:
        """Stop after the current tick (reason ``"stopped"``); safe from a signal handler."""
        self._stop_requested = True

    # -- the loop ------------------------------------------------------------------------
    def prepare(self, n_slots: int) -> None:
        """Allocate (and touch) the per-tick arrays for a run of ``n_slots`` now.

        Call it before the amplifier is enabled: for a long run this is tens of MB, and
        its watchdog would otherwise see the allocation as a silent host. ``run`` calls
        it itself if it was not called for this size.
        """
        n_slots = int(n_slots)
        if n_slots < 1:
            raise UsageError(f"n_slots must be >= 1, got {n_slots}")
        # np.ones then zero: writes every page now, so the loop takes no page faults
        self._lateness = np.ones(n_slots, dtype=np.int64)
        self._lateness[:] = 0
        self._stage_ns = np.ones((len(self.stages) + 1, n_slots), dtype=np.int64)
        self._stage_ns[:] = 0
        self._prepared = n_slots

    def run(self, tick: Callable[[int], bool], n_slots: int) -> ScheduleResult:
        """Run ``tick`` for up to ``n_slots`` deadlines; returns (and keeps) the result."""
        n_slots = int(n_slots)
        if n_slots < 1:
            raise UsageError(f"n_slots must be >= 1, got {n_slots}")
        if self._prepared != n_slots:
            self.prepare(n_slots)
        self._prepared = 0  # one run per preparation
        n_stages = len(self.stages)
        lateness = self._lateness
        stage_ns = self._stage_ns
        self._stop_requested = False
        self.result = None

        clock = self.clock
        period = self.period_ns
        spin = self.spin_ns
        threshold = self.late_threshold_ns
        limit = self.max_consecutive
        skip = self.policy is OverrunPolicy.SKIP_TO_NEXT

        k = 0
        row = 0
        overruns = 0
        skipped = 0
        skip_events = 0
        consecutive = 0
        max_consecutive = 0
        reason = STOP_EXCEPTION
        # First deadline one period out, so the first tick is not late by construction.
        t0 = clock.now_ns() + period
        self.t0_ns = t0
        try:
            while k < n_slots:
                deadline = t0 + k * period
                if skip:
                    now = clock.now_ns()
                    if now - deadline > threshold:
                        k_next = (now - t0) // period + 1
                        missed = k_next - k
                        skipped += missed
                        overruns += missed
                        skip_events += 1
                        consecutive += missed
                        if consecutive > max_consecutive:
                            max_consecutive = consecutive
                        if consecutive >= limit:
                            k = min(k_next, n_slots)
                            reason = STOP_OVERRUN
                            break
                        k = k_next
                        if k >= n_slots:
                            break
                        deadline = t0 + k * period
                start = clock.wait_until_ns(deadline, spin)
                late = start - deadline
                lateness[row] = late
                if late > threshold:
                    overruns += 1
                    consecutive += 1
                    if consecutive > max_consecutive:
                        max_consecutive = consecutive
                    if consecutive >= limit:
                        # Stop instead of running yet another late tick.
                        reason = STOP_OVERRUN
                        break
                else:
                    consecutive = 0
                self.slot = k
                self.deadline_ns = deadline
                self.lateness_ns = late
                self._row = row
                self._lap_ns = start
                keep = tick(row)
                stage_ns[n_stages, row] = clock.now_ns() - start
                row += 1
                k += 1
                if not keep or self._stop_requested:
                    reason = STOP_STOPPED
                    break
            else:
                reason = STOP_COMPLETED
            if reason == STOP_EXCEPTION:  # left the loop by a break on a skip at the end
                reason = STOP_COMPLETED
        finally:
            self.result = self._build(reason, k, n_slots, row, lateness, stage_ns, overruns,
                                      skipped, skip_events, max_consecutive)
        return self.result

    def _build(self, reason: str, k: int, n_slots: int, rows: int, lateness: np.ndarray,
               stage_ns: np.ndarray, overruns: int, skipped: int, skip_events: int,
               max_consecutive: int) -> ScheduleResult:
        lat = lateness[:rows].copy()
        late = lateness[:rows + 1 if rows < n_slots else rows] > self.late_threshold_ns
        episodes = int(np.count_nonzero(late[1:] & ~late[:-1]) + (late[:1].sum()))
        stg = stage_ns[:, :rows].copy()
        names = (*self.stages, "tick")
        stages = tuple(StageStats(name, *percentiles_us(stg[i])) for i, name in enumerate(names))
        p50, p99, mx = percentiles_us(lat)
        stats = TimingStats(
            rate_hz=self.rate_hz,
            period_us=self.period_ns / 1e3,
            late_threshold_us=self.late_threshold_ns / 1e3,
            policy=self.policy.value,
            n_slots=n_slots,
            n_ticks=rows,
            lateness_p50_us=p50,
            lateness_p99_us=p99,
            lateness_max_us=mx,
            overruns=overruns,
            skipped=skipped,
            late_episodes=episodes + skip_events,
            max_consecutive_overruns=max_consecutive,
            max_consecutive_allowed=self.max_consecutive,
            stages=stages,
        )
        return ScheduleResult(reason, min(k, n_slots), stats, lat, stg)
