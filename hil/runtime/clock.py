"""Clocks for the fixed-rate loop: the real monotonic clock and a fake one for tests.

The scheduler only ever calls two methods, so a test can replace the clock and inject a
stall of exactly X ns, which makes overrun counts and stop reasons deterministic.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    """What the scheduler needs of a clock (integer nanoseconds, monotonic)."""

    def now_ns(self) -> int:
        """Current time in ns on a monotonic clock."""
        ...

    def wait_until_ns(self, deadline_ns: int, spin_ns: int) -> int:
        """Return at or after ``deadline_ns`` (at once if it has passed); returns the wake time."""
        ...


class MonotonicClock:
    """CLOCK_MONOTONIC via ``time.perf_counter_ns``; sleep until ``spin_ns`` early, then spin.

    ``time.sleep`` alone wakes 80-90 us late here; sleeping until ~200 us before the
    deadline and spinning the rest hits it within ~0.1 us (FACTS.md).
    """

    __slots__ = ()

    def now_ns(self) -> int:
        return time.perf_counter_ns()

    def wait_until_ns(self, deadline_ns: int, spin_ns: int) -> int:
        now = time.perf_counter_ns()
        remaining_ns = deadline_ns - spin_ns - now
        if remaining_ns > 0:
            time.sleep(remaining_ns * 1e-9)
            now = time.perf_counter_ns()
        while now < deadline_ns:
            now = time.perf_counter_ns()
        return now


class FakeClock:
    """A clock that moves only when told: waits jump to the deadline, ``advance`` stalls.

    ``wake_latency_ns`` is added to every wait that had to wait, to model a late wake-up.
    """

    def __init__(self, start_ns: int = 1_000_000_000, wake_latency_ns: int = 0) -> None:
        self.t_ns = int(start_ns)
        self.wake_latency_ns = int(wake_latency_ns)

    def now_ns(self) -> int:
        return self.t_ns

    def wait_until_ns(self, deadline_ns: int, spin_ns: int) -> int:
        if self.t_ns < deadline_ns:
            self.t_ns = deadline_ns + self.wake_latency_ns
        return self.t_ns

    def advance_ns(self, dt_ns: int) -> None:
        """Let ``dt_ns`` pass (a stall or a compute time)."""
        if dt_ns < 0:
            raise ValueError(f"a clock cannot go back: advance_ns({dt_ns})")
        self.t_ns += int(dt_ns)

    def advance_s(self, dt_s: float) -> None:
        self.advance_ns(int(round(dt_s * 1e9)))
