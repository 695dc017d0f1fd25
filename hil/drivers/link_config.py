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

import argparse
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, model_validator

from hil.config import CONFIG_DIR, LinkTimeouts, StrictModel, config_names, read_toml, validate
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
    # overrides of configs/safety.toml [link] (and its simulated profile) for this link
    timeouts: LinkTimeouts = Field(default_factory=LinkTimeouts)
    # Wait for replies to non-cyclic requests (identity, state, parameters).
    reply_timeout_s: Annotated[float, Field(gt=0, le=30)] = 0.5
    # Poll for a reply this long before sleeping in the OS (0: sleep at once). A few
    # hundred microseconds save a scheduler wake-up per cycle, at the cost of that CPU.
    spin_us: Annotated[float, Field(ge=0, le=10_000)] = 0.0
    can: CanLinkConfig | None = None
    serial: SerialLinkConfig | None = None

    @model_validator(mode="before")
    @classmethod
    def _old_timeout_key(cls, data):
        """A link file of the first release names telemetry_timeout_periods at the top
        level: it is the [timeouts] key of the same name."""
        if isinstance(data, dict) and "telemetry_timeout_periods" in data:
            data = dict(data)
            t = dict(data.get("timeouts") or {})
            t.setdefault("telemetry_timeout_periods", data.pop("telemetry_timeout_periods"))
            data["timeouts"] = t
        return data

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


def resolve_link_path(name_or_path: str | Path) -> Path:
    """``"virtual"`` -> ``links/virtual.toml`` of the first config root that has it (./,
    $HIL_CONFIG_DIR, the user config dir, the packaged defaults); a path is returned as is."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return p
    found = config_names("links")
    if str(name_or_path) in found:
        return found[str(name_or_path)][0]
    known = ", ".join(sorted(found))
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


# ------------------------------------------------------------------ command line


def add_link_arguments(parser: argparse.ArgumentParser) -> None:
    """``--link`` plus flags that override or replace it (python-can and pyserial terms)."""
    from hil.argtypes import finite_float, int_range

    # finite and positive at parse time; the LinkConfig model holds the real ranges

    g = parser.add_argument_group("link (configs/links/*.toml, or flags)")
    g.add_argument("--link", metavar="NAME|PATH", help="link config: configs/links/NAME.toml or a path")
    g.add_argument("--interface", help="python-can interface (socketcan, pcan, kvaser, slcan, "
                                      "socketcand, virtual, ...); without --link: a CAN link")
    g.add_argument("--channel", help="CAN channel (can0, /dev/ttyACM0, PCAN_USBBUS1, ...)")
    g.add_argument("--bitrate", type=int_range(1), help="CAN bitrate [bit/s]")
    g.add_argument("--fd", action="store_true", default=None, help="CAN FD")
    g.add_argument("--data-bitrate", type=int_range(1), help="CAN FD data bitrate [bit/s]")
    g.add_argument("--can-option", action="append", default=[], metavar="KEY=VALUE",
                   help="extra python-can interface argument (repeatable), e.g. host=10.0.0.2")
    g.add_argument("--serial", metavar="URL", help="serial link: device or pyserial URL "
                                                   "(/dev/ttyUSB0, socket://host:port, loop://)")
    g.add_argument("--baudrate", type=int_range(1), help="serial baud rate")
    g.add_argument("--node-id", type=int_range(1, 31), help="amplifier node id")
    g.add_argument("--rate-hz", type=finite_float(0, lo_open=True), help="command rate [Hz]")


def _option_value(text: str) -> OptionValue:
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def link_from_args(args: argparse.Namespace) -> LinkConfig:
    """The link the flags of :func:`add_link_arguments` describe.

    ``--link`` loads a file and the other flags override its keys; without it,
    ``--serial`` makes a serial link and anything else a CAN link whose missing keys
    python-can's own configuration (CAN_INTERFACE, ~/.canrc) fills in.
    """
    from hil.errors import UsageError

    if args.link:
        path = resolve_link_path(args.link)
        data = read_toml(path)
        where: str | Path = f"{path} (with command-line overrides)"
    else:
        data = {"name": "command line", "kind": "serial" if args.serial else "can"}
        where = "command line"
    kind = data.get("kind")
    if args.serial and kind != "serial":
        raise UsageError("--serial makes a serial link: it cannot be combined with a CAN --link")
    can_flags = [f for f in ("interface", "channel", "bitrate", "fd", "data_bitrate")
                 if getattr(args, f) is not None] + (["can_option"] if args.can_option else [])
    if kind == "serial":
        if can_flags:
            names = ", ".join("--" + f.replace("_", "-") for f in can_flags)
            raise UsageError(f"{names}: CAN flags do not apply to a serial link")
        ser = dict(data.get("serial") or {})
        if args.serial:
            ser["url"] = args.serial
        if args.baudrate is not None:
            ser["baudrate"] = args.baudrate
        data["serial"] = ser
    else:
        if args.baudrate is not None:
            raise UsageError("--baudrate applies to serial links; CAN uses --bitrate")
        can_cfg = dict(data.get("can") or {})
        for f in ("interface", "channel", "bitrate", "fd", "data_bitrate"):
            if getattr(args, f) is not None:
                can_cfg[f] = getattr(args, f)
        options = dict(can_cfg.get("options") or {})
        for item in args.can_option:
            key, sep, value = item.partition("=")
            if not sep or not key:
                raise UsageError(f"--can-option '{item}' is not KEY=VALUE")
            options[key.strip()] = _option_value(value.strip())
        if options:
            can_cfg["options"] = options
        data["can"] = can_cfg
    if args.node_id is not None:
        data["node_id"] = args.node_id
    if args.rate_hz is not None:
        data["rate_hz"] = args.rate_hz
    return check_link(validate(LinkConfig, data, where), where)
