"""Link configuration (``configs/links/*.toml``): which transport, which channel, which rate.

A link file names one transport and the amplifier node on it::

    name = "bench CAN"
    kind = "can"            # "can" or "serial"
    node_id = 1
    rate_hz = 1000.0

    [can]
    interface = "socketcan" # any python-can interface; omit to use python-can's own config
    channel = "can0"
    bitrate = 1000000

    [can.options]           # extra keyword arguments of that python-can interface
    receive_own_messages = false

Omitted CAN keys (``interface``, ``channel``, ``bitrate``) fall back to python-can's
own configuration: the ``CAN_INTERFACE`` / ``CAN_CHANNEL`` / ``CAN_BITRATE`` /
``CAN_CONFIG`` environment variables and ``~/.canrc`` / ``can.ini`` (section
``config_context`` or ``[default]``), exactly as :func:`can.util.load_config` reads them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field

from hil.config import CONFIG_DIR, StrictModel, read_toml, validate
from hil.errors import ConfigError

LINKS_DIR = CONFIG_DIR / "links"

OptionValue = str | int | float | bool


class CanLinkConfig(StrictModel):
    """A CAN link through python-can."""

    interface: str | None = None
    channel: str | None = None
    bitrate: Annotated[int, Field(gt=0, le=1_000_000)] | None = None
    fd: bool = False
    data_bitrate: Annotated[int, Field(gt=0, le=8_000_000)] | None = None
    config_context: str | None = None
    options: dict[str, OptionValue] = Field(default_factory=dict)


class SerialLinkConfig(StrictModel):
    """A serial link through pyserial: a device path or a pyserial URL."""

    url: str
    baudrate: Annotated[int, Field(gt=0, le=12_000_000)] = 3_000_000
    low_latency: bool = True


class LinkConfig(StrictModel):
    """One host-to-amplifier link."""

    name: str = ""
    kind: Literal["can", "serial"]
    node_id: Annotated[int, Field(ge=1, le=31)] = 1
    rate_hz: Annotated[float, Field(gt=0, le=20_000)] = 1000.0
    # Host gives up on the link after this many command periods without telemetry.
    telemetry_timeout_periods: Annotated[float, Field(ge=1, le=10_000)] = 3.0
    # Wait for replies to non-cyclic requests (identity, state, parameters).
    reply_timeout_s: Annotated[float, Field(gt=0, le=30)] = 0.5
    can: CanLinkConfig | None = None
    serial: SerialLinkConfig | None = None

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


def resolve_link_path(name_or_path: str | Path) -> Path:
    """``"virtual"`` -> ``configs/links/virtual.toml``; a path is returned as is."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    candidate = LINKS_DIR / f"{name_or_path}.toml"
    if candidate.exists():
        return candidate
    known = ", ".join(sorted(f.stem for f in LINKS_DIR.glob("*.toml")))
    raise ConfigError(f"no link config named '{name_or_path}' (known: {known}; or give a path)")


def check_link(cfg: LinkConfig, path: str | Path = "<link>") -> LinkConfig:
    """The section named by ``kind`` must be present."""
    if getattr(cfg, cfg.kind) is None:
        raise ConfigError(f"{path}: key '{cfg.kind}': kind = '{cfg.kind}' needs a [{cfg.kind}] section")
    return cfg


def load_link(name_or_path: str | Path) -> LinkConfig:
    """Load and validate a link file; errors name the file, key and range."""
    path = resolve_link_path(name_or_path)
    return check_link(validate(LinkConfig, read_toml(path), path), path)
