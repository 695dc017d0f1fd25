"""Units of recorded channels, inferred from the project's naming convention.

Every channel of a recording carries a unit. Names follow the project's suffix
convention (``_rad``, ``_nm``, ``_rad_s`` ...); the few estimator outputs that do
not end in a unit have fixed units listed here (the impedance model
f = M x'' + D x' + K x + H is in joint coordinates, eq. (7) of the paper).
"""

from __future__ import annotations

import numpy as np

from hil.errors import UsageError

# Spelling follows hil.control.method.OUT_UNITS ("N m", SI with a space).

# Longest suffix first: "_rad_s2" must win over "_s2" and "_rad_s" over "_s".
_SUFFIX_UNITS: tuple[tuple[str, str], ...] = (
    ("_rad_s2", "rad/s^2"),
    ("_rad_s", "rad/s"),
    ("_nm_per_rad", "N m/rad"),
    ("_rad", "rad"),
    ("_nm", "N m"),
    ("_hz", "Hz"),
    ("_us", "us"),
    ("_ns", "ns"),
    ("_ms", "ms"),
    ("_s", "s"),
    ("_a", "A"),
    ("_v", "V"),
    ("_count", "count"),
    ("_counts", "count"),
)

# Channels whose names carry no unit suffix.
_NAMED_UNITS: dict[str, str] = {
    "alpha_a": "1",
    "alpha_b": "1",
    "est_m": "kg m^2",
    "est_d": "N m s/rad",
    "est_k": "N m/rad",
    "est_h": "N m",
    "est_ok": "bool",
    "est_status": "enum",
    "est_in_contact": "bool",
    "alpha_state": "enum",
    "true_in_contact": "bool",
    "w_for": "1",
    "den": "N m",
    "tick": "count",
    "seq": "count",
    "encoder_count": "count",
    "overruns": "count",
    "flags": "bitfield",
    "status": "bitfield",
    "fault": "code",
    "fresh": "bool",
    "stop_code": "code",
}


def unit_for(name: str) -> str | None:
    """The unit of a channel called ``name``, or None if the convention does not say."""
    if name in _NAMED_UNITS:
        return _NAMED_UNITS[name]
    for suffix, unit in _SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return None


def infer_units(dtype: np.dtype, overrides: dict[str, str] | None = None) -> dict[str, str]:
    """Units for every field of ``dtype``; ``overrides`` wins. Unknown names are a UsageError."""
    overrides = overrides or {}
    units: dict[str, str] = {}
    missing = []
    for name in dtype.names or ():
        unit = overrides.get(name) or unit_for(name)
        if unit is None:
            missing.append(name)
        else:
            units[name] = unit
    if missing:
        raise UsageError(
            "no unit known for channel(s) " + ", ".join(repr(m) for m in missing)
            + ": name them with a unit suffix (_rad, _nm, _s ...) or pass units={...}"
        )
    return units
