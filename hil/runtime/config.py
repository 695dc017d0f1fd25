"""Config models of the runtime: ``configs/scheduler.toml`` (and, re-exported from
:mod:`hil.safety.config`, ``configs/safety.toml``).

Both load through :func:`hil.config.load`, so a bad value is an error naming the file,
the dotted key and the allowed range. Every value can be overridden per run with
``model.model_copy(update={...})`` or by building the model directly.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Literal, TypeVar

from pydantic import Field

from hil.config import CONFIG_DIR, LinkTimeouts, StrictModel, find_config, read_toml, validate
from hil.safety.config import (  # noqa: F401  (re-exported: the runtime's configs in one place)
    SAFETY_TOML,
    EstimatorWatchConfig,
    LimitsConfig,
    LinkWatchConfig,
    SafetyConfig,
    load_safety_config,
)

SCHEDULER_TOML = CONFIG_DIR / "scheduler.toml"

M = TypeVar("M", bound=StrictModel)


class OverrunPolicy(StrEnum):
    """What the loop does with a tick whose deadline has already passed."""

    # The late tick runs at once and is counted; deadlines stay on the original grid, so a
    # stall is followed by a burst of back-to-back ticks until the loop is on time again.
    RUN_LATE_AND_COUNT = "run_late_and_count"
    # The slots whose deadlines passed are skipped (counted as skipped and as overruns) and
    # the loop waits for the next future deadline. The controller then sees fewer steps than
    # slots, i.e. its command timeline falls behind wall-clock by the skipped slots.
    SKIP_TO_NEXT = "skip_to_next"


class LoopConfig(StrictModel):
    """``[scheduler]``: the fixed-rate loop."""

    rate_hz: Annotated[float, Field(gt=0, le=20_000)] = 2000.0
    spin_s: Annotated[float, Field(ge=0, le=0.01)] = 200e-6
    late_threshold_periods: Annotated[float, Field(gt=0, le=10)] = 0.1
    overrun_policy: OverrunPolicy = OverrunPolicy.RUN_LATE_AND_COUNT
    max_consecutive_late_s: Annotated[float, Field(gt=0, le=60)] = 0.1

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def max_consecutive_overruns(self, rate_hz: float | None = None) -> int:
        """``max_consecutive_late_s`` as a tick count at ``rate_hz`` (at least 1)."""
        rate = self.rate_hz if rate_hz is None else rate_hz
        return max(1, int(round(self.max_consecutive_late_s * rate)))


class RealtimeConfig(StrictModel):
    """``[realtime]``: what the loop asks of the OS while it runs."""

    mode: Literal["require", "best_effort", "off"] = "best_effort"
    priority: Annotated[int, Field(ge=1, le=98)] = 40
    cpus: list[Annotated[int, Field(ge=0, le=4095)]] = Field(default_factory=lambda: [1])
    lock_memory: bool = True
    freeze_gc: bool = True
    max_rt_duration_s: Annotated[float, Field(gt=0, le=3600)] = 600.0


class SchedulerConfig(StrictModel):
    """The whole of ``configs/scheduler.toml``."""

    scheduler: LoopConfig = Field(default_factory=LoopConfig)
    realtime: RealtimeConfig = Field(default_factory=RealtimeConfig)


@dataclass(frozen=True)
class Timeouts:
    """The timeouts one run uses, and which profile they came from."""

    telemetry_timeout_periods: float
    exchange_timeout_periods: float
    stale_sequence_periods: float
    amplifier_watchdog_ms: float        # 0: the amplifier's own
    max_consecutive_late_s: float
    profile: str                        # "strict", "simulated", plus "+ link file"

    def apply(self, safety: SafetyConfig, sched: SchedulerConfig
              ) -> tuple[SafetyConfig, SchedulerConfig]:
        link = safety.link.model_copy(update={
            "telemetry_timeout_periods": self.telemetry_timeout_periods,
            "exchange_timeout_periods": self.exchange_timeout_periods,
            "stale_sequence_periods": self.stale_sequence_periods,
            "amplifier_watchdog_ms": self.amplifier_watchdog_ms})
        loop = sched.scheduler.model_copy(
            update={"max_consecutive_late_s": self.max_consecutive_late_s})
        return (safety.model_copy(update={"link": link}),
                sched.model_copy(update={"scheduler": loop}))


def link_timeouts(safety: SafetyConfig, sched: SchedulerConfig, link_file: LinkTimeouts | None,
                  *, simulated: bool) -> Timeouts:
    """One set of timeouts: safety.toml [link] (strict, for a real amplifier), its
    [link.simulated] profile when the amplifier is simulated, then the link file's
    [timeouts]. One knob per quantity; the scheduler's late limit joins them."""
    vals = {"telemetry_timeout_periods": safety.link.telemetry_timeout_periods,
            "exchange_timeout_periods": safety.link.exchange_timeout_periods,
            "stale_sequence_periods": safety.link.stale_sequence_periods,
            "amplifier_watchdog_ms": safety.link.amplifier_watchdog_ms,
            "max_consecutive_late_s": sched.scheduler.max_consecutive_late_s}
    profile = "strict"
    layers = [safety.link.simulated] if simulated else []
    if simulated:
        profile = "simulated"
    if link_file is not None and any(v is not None for v in link_file.model_dump().values()):
        layers.append(link_file)
        profile += " + link file"
    for layer in layers:
        for k, v in layer.model_dump().items():
            if v is not None:
                vals[k] = v
    return Timeouts(profile=profile, **vals)


def _load_whole(model: type[M], path: str | Path | None, name: str) -> M:
    p = Path(path) if path is not None else find_config(name)[0]
    return validate(model, read_toml(p), p)


def load_scheduler_config(path: str | Path | None = None) -> SchedulerConfig:
    """Load ``path``, or ``scheduler.toml`` from the config search path (hil.config)."""
    return _load_whole(SchedulerConfig, path, "scheduler.toml")


__all__ = [
    "OverrunPolicy",
    "LoopConfig",
    "RealtimeConfig",
    "SchedulerConfig",
    "LimitsConfig",
    "LinkWatchConfig",
    "EstimatorWatchConfig",
    "SafetyConfig",
    "Timeouts",
    "link_timeouts",
    "load_scheduler_config",
    "load_safety_config",
]
