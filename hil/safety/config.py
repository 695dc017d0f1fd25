"""Config models of the safety limits: ``configs/safety.toml``.

Loaded through :func:`hil.config.load`, so a bad value is an error naming the file, the
dotted key and the allowed range. The limits are checked every tick by the compiled core
(:mod:`hil.safety.limits`), which the bench runtime's supervisor and the experiment
harness both call.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import Field

from hil.config import CONFIG_DIR, LinkTimeouts, StrictModel, find_config, read_toml, validate
from hil.errors import ConfigError

SAFETY_TOML = CONFIG_DIR / "safety.toml"


class LimitsConfig(StrictModel):
    """``[limits]``: joint-side force, position and torque limits."""

    force_limit_nm: Annotated[float, Field(gt=0, le=100)] = 12.0
    force_command_limit_nm: Annotated[float, Field(gt=0, le=100)] = 12.0
    position_min_rad: Annotated[float, Field(ge=-10, le=10)] = -0.35
    position_max_rad: Annotated[float, Field(ge=-10, le=10)] = 1.75
    torque_limit_nm: Annotated[float, Field(gt=0, le=100)] = 15.0
    # Command rate limits (hil.safety.rate), applied inside the controller's command stage.
    position_rate_limit_rad_s: Annotated[float, Field(gt=0, le=1000)] = 20.0
    force_rate_limit_nm_s: Annotated[float, Field(gt=0, le=10_000)] = 100.0
    # Force prediction (hil.safety.limits): the RFOB's lag and the finger's joint inertia.
    force_predict_lag_s: Annotated[float, Field(ge=0, le=0.1)] = 1.25e-3
    finger_inertia_kgm2: Annotated[float, Field(gt=0, le=1.0)] = 1.5e-5

    def check(self, path: str | Path = "<limits>") -> LimitsConfig:
        """Cross-field check (pydantic reports field ranges only); returns self."""
        if not self.position_min_rad < self.position_max_rad:
            raise ConfigError(
                f"{path}: key 'limits.position_min_rad': must be < limits.position_max_rad "
                f"({self.position_max_rad:g}), got {self.position_min_rad:g}"
            )
        return self


def _simulated_profile() -> LinkTimeouts:
    return LinkTimeouts(telemetry_timeout_periods=1000.0, exchange_timeout_periods=20.0,
                        stale_sequence_periods=1000.0, amplifier_watchdog_ms=1000.0,
                        max_consecutive_late_s=60.0)


class LinkWatchConfig(StrictModel):
    """``[link]``: telemetry timeout, reply wait, stale-sequence detection, the amplifier's
    watchdog; ``[link.simulated]``: the profile used when the amplifier says it is
    simulated (hil.runtime.config.link_timeouts)."""

    telemetry_timeout_periods: Annotated[float, Field(ge=1, le=10_000)] = 3.0
    exchange_timeout_periods: Annotated[float, Field(gt=0, le=1000)] = 0.8
    stale_sequence_periods: Annotated[float, Field(ge=1, le=10_000)] = 3.0
    amplifier_watchdog_ms: Annotated[float, Field(ge=0, le=1000)] = 0.0
    simulated: LinkTimeouts = Field(default_factory=_simulated_profile)


class EstimatorWatchConfig(StrictModel):
    """``[estimator]``: estimator-health checks."""

    unhealthy_s: Annotated[float, Field(gt=0, le=60)] = 0.5
    warmup_s: Annotated[float, Field(ge=0, le=60)] = 0.2


class SafetyConfig(StrictModel):
    """The whole of ``configs/safety.toml``."""

    limits: LimitsConfig = Field(default_factory=LimitsConfig)
    link: LinkWatchConfig = Field(default_factory=LinkWatchConfig)
    estimator: EstimatorWatchConfig = Field(default_factory=EstimatorWatchConfig)


def load_safety_config(path: str | Path | None = None) -> SafetyConfig:
    """Load ``path``, or ``safety.toml`` from the config search path (hil.config)."""
    p = Path(path) if path is not None else find_config("safety.toml")[0]
    cfg = validate(SafetyConfig, read_toml(p), p)
    cfg.limits.check(p)
    return cfg
