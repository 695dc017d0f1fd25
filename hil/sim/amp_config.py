"""Configuration of the simulated amplifier (``configs/amplifier.toml``).

The same limits a real amplifier holds in its parameter table: torque limit,
joint position window, command watchdog and heartbeat rate. Values are in
physical units; the watchdog default follows the issue: no more than 3 command
periods or 5 ms, whichever is longer.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator

from hil.config import CONFIG_DIR, StrictModel, load

AMPLIFIER_CONFIG = CONFIG_DIR / "amplifier.toml"

# Watchdog floor: below this a 1-tick scheduling hiccup on the host would trip it.
WATCHDOG_FLOOR_S = 0.005
WATCHDOG_PERIODS = 3


class AmplifierConfig(StrictModel):
    """Limits and timing of the (simulated) amplifier; see configs/amplifier.toml."""

    node_id: Annotated[int, Field(ge=1, le=31)] = 1
    rate_hz: Annotated[float, Field(gt=0, le=20_000)] = 1000.0
    time_mode: Literal["lockstep", "realtime"] = "lockstep"
    # Motor-shaft torque limit: a larger command faults (TORQUE_LIMIT). Above the
    # supervisor's 15 Nm joint limit (configs/safety.toml): the amplifier is the last line.
    torque_limit_nm: Annotated[float, Field(gt=0, le=6.5535)] = 5.5
    # Joint-side position window: leaving it while enabled faults (POSITION_LIMIT).
    position_min_rad: Annotated[float, Field(ge=-10, le=10)] = -0.5
    position_max_rad: Annotated[float, Field(ge=-10, le=10)] = 2.0
    # 0 selects the default max(3 periods, 5 ms); else within the protocol's parameter
    # range watchdog_timeout_us 100 us .. 1 s.
    watchdog_timeout_s: Annotated[float, Field(ge=0, le=1.0)] = 0.0
    # heartbeat_period_ms 1 .. 10000 ms
    heartbeat_hz: Annotated[float, Field(ge=0.1, le=1000)] = 10.0
    serial_number: Annotated[int, Field(ge=0, le=0xFFFFFFFF)] = 0x5117A3D0
    firmware_version: str = "sim-1.0.0"

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @field_validator("watchdog_timeout_s")
    @classmethod
    def _watchdog_in_protocol_range(cls, v: float) -> float:
        if 0 < v < 1e-4:
            raise ValueError("must be 0 (default) or >= 0.0001 (the protocol's 100 us minimum)")
        return v

    def effective_watchdog_s(self) -> float:
        if self.watchdog_timeout_s > 0:
            return self.watchdog_timeout_s
        return min(default_watchdog_s(self.period_s), 1.0)


def default_watchdog_s(period_s: float) -> float:
    """max(3 command periods, 5 ms)."""
    return max(WATCHDOG_PERIODS * period_s, WATCHDOG_FLOOR_S)


def load_amplifier_config(path: str | Path | None = None) -> AmplifierConfig:
    from hil.errors import ConfigError

    p = Path(path) if path is not None else AMPLIFIER_CONFIG
    cfg = load(AmplifierConfig, p)
    if cfg.position_min_rad >= cfg.position_max_rad:
        raise ConfigError(
            f"{p}: key 'position_min_rad': must be < position_max_rad "
            f"({cfg.position_max_rad:g}), got {cfg.position_min_rad:g}"
        )
    return cfg
