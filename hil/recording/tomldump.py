"""TOML text of a run's full config, for recording metadata.

tomli-w does the writing; this only adapts config trees to it: TOML has no null,
so ``None`` (an unset optional key) is left out, and numpy scalars become Python
ones. Any other value tomli-w cannot write is a UsageError naming it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import tomli_w

from hil.errors import UsageError


def _plain(v: Any) -> Any:
    if isinstance(v, Mapping):
        return {k: _plain(x) for k, x in v.items() if x is not None}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):  # numpy scalar
        return v.item()
    return v


def dumps(data: Mapping[str, Any]) -> str:
    """TOML text for ``data`` (round-trips through tomllib)."""
    try:
        return tomli_w.dumps(_plain(data))
    except TypeError as exc:
        raise UsageError(f"cannot write this config to TOML: {exc}") from None
