"""Timing statistics of a scheduled run, computed after the loop from preallocated arrays.

The loop itself only writes integers into int64 arrays by index (no appends, no floats
kept); percentiles are computed here, once, when the run is over.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class StageStats:
    """Compute time of one stage of the tick, in microseconds."""

    name: str
    p50_us: float
    p99_us: float
    max_us: float


@dataclass(frozen=True)
class TimingStats:
    """Lateness, overruns and per-stage compute time of one run.

    ``lateness`` is how long after its absolute deadline a tick started. An overrun is a
    tick that started more than ``late_threshold_us`` late (or, with ``skip_to_next``, a
    slot that was skipped); ``late_episodes`` counts runs of consecutive overruns (one
    host stall is one episode, however many deadlines it spans). ``n_ticks`` is the
    number of ticks that ran, ``n_slots`` the number of deadlines the run was scheduled for.
    """

    rate_hz: float
    period_us: float
    late_threshold_us: float
    policy: str
    n_slots: int
    n_ticks: int
    lateness_p50_us: float
    lateness_p99_us: float
    lateness_max_us: float
    overruns: int
    skipped: int
    late_episodes: int
    max_consecutive_overruns: int
    max_consecutive_allowed: int
    stages: tuple[StageStats, ...]

    def stage(self, name: str) -> StageStats:
        for s in self.stages:
            if s.name == name:
                return s
        known = ", ".join(s.name for s in self.stages)
        raise KeyError(f"no stage named {name!r} (stages: {known})")

    def as_dict(self) -> dict:
        d = asdict(self)
        d["stages"] = {s.name: {k: v for k, v in asdict(s).items() if k != "name"}
                       for s in self.stages}
        return d

    def format(self) -> str:
        """A few human-readable lines (used by the bench and the tools)."""
        lines = [
            f"rate {self.rate_hz:g} Hz, {self.n_ticks}/{self.n_slots} ticks, policy {self.policy}",
            f"lateness p50 {self.lateness_p50_us:.2f} us  p99 {self.lateness_p99_us:.2f} us  "
            f"max {self.lateness_max_us:.1f} us",
            f"overruns {self.overruns} (late > {self.late_threshold_us:g} us) in "
            f"{self.late_episodes} episodes, skipped {self.skipped}, max consecutive "
            f"{self.max_consecutive_overruns} (stop at {self.max_consecutive_allowed})",
        ]
        for s in self.stages:
            lines.append(f"  {s.name:<8} p50 {s.p50_us:8.2f} us  p99 {s.p99_us:8.2f} us  "
                         f"max {s.max_us:9.1f} us")
        return "\n".join(lines)


def percentiles_us(values_ns: np.ndarray) -> tuple[float, float, float]:
    """(p50, p99, max) in us of an int64 ns array; NaN for an empty one."""
    if values_ns.size == 0:
        return (float("nan"),) * 3
    p50, p99 = np.percentile(values_ns, [50.0, 99.0])
    return float(p50) / 1e3, float(p99) / 1e3, float(values_ns.max()) / 1e3
