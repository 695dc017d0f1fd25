"""A small TOML emitter for recording metadata (the full config of a run).

The standard library reads TOML (tomllib) but does not write it, and the
project's dependencies include no writer. Configs are plain trees of tables,
strings, numbers, booleans and arrays of those, which is all this handles;
anything else is a UsageError rather than a silently wrong file. Output is
checked to round-trip through tomllib in the tests.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import re
from collections.abc import Mapping
from typing import Any

from hil.errors import UsageError

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: Any) -> str:
    if not isinstance(k, str):
        raise UsageError(f"TOML keys must be strings, got {k!r}")
    return k if _BARE_KEY.match(k) else json.dumps(k)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        # JSON string escapes are valid TOML basic-string escapes
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (_dt.datetime, _dt.date, _dt.time)):
        return v.isoformat()
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    if hasattr(v, "item"):  # numpy scalar
        return _value(v.item())
    raise UsageError(f"cannot write a {type(v).__name__} value to TOML: {v!r}")


def dumps(data: Mapping[str, Any]) -> str:
    """TOML text for ``data``: scalars first, then one [table] per nested mapping."""
    lines: list[str] = []
    _emit(data, (), lines)
    return "\n".join(lines).strip() + "\n"


def _is_table_array(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(isinstance(x, Mapping) for x in v)


def _emit(table: Mapping[str, Any], path: tuple[str, ...], lines: list[str]) -> None:
    for k, v in table.items():
        if v is None:
            continue  # TOML has no null: absent means unset
        if not isinstance(v, Mapping) and not _is_table_array(v):
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in table.items():
        if isinstance(v, Mapping):
            sub = (*path, _key(k))
            lines.append("")
            lines.append("[" + ".".join(sub) + "]")
            _emit(v, sub, lines)
        elif _is_table_array(v):
            sub = (*path, _key(k))
            for item in v:
                lines.append("")
                lines.append("[[" + ".".join(sub) + "]]")
                _emit(item, sub, lines)
