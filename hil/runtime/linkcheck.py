"""The link budget, checked before a run starts (firmware_protocol.link_budget).

A rate the link cannot carry (worst case, every frame fully stuffed) is refused with the
budget paragraph in the message, e.g. 4 kHz on classic CAN at 1 Mbit/s.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from firmware_protocol.errors import LinkBudgetError
from firmware_protocol.link_budget import LinkBudget, check_rate
from hil.errors import UsageError


def budget_params(link: Any) -> tuple[str, dict[str, float]]:
    """(link kind for check_rate, its parameters) of a LinkConfig."""
    if link.kind == "serial":
        return "uart", {"baud": float(link.serial.baudrate)}
    can = link.can
    params: dict[str, float] = {}
    if can is not None and can.bitrate:
        params["bitrate"] = float(can.bitrate)
    fd = bool(can is not None and can.fd)
    if fd and can.data_bitrate:
        params["data_bitrate"] = float(can.data_bitrate)
    return ("canfd" if fd else "can"), params


def check_link_budget(link: Any, rate_hz: float) -> LinkBudget:
    """Check ``rate_hz`` against a link: a LinkConfig, a link name/path (configs/links),
    or ``(kind, params)`` as check_rate takes them. Raises UsageError with the budget."""
    if isinstance(link, (str, Path)):
        from hil.drivers.link_config import load_link

        link = load_link(link)
    if isinstance(link, tuple):
        kind, params = link
        where = kind
    else:
        kind, params = budget_params(link)
        where = f"link '{link.name or link.kind}'"
    try:
        return check_rate(kind, rate_hz, **params)
    except LinkBudgetError as exc:
        raise UsageError(f"{where}: {exc}") from None
