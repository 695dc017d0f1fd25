"""The amplifier's parameters by name: read, write, dump to TOML and restore.

What ``hil params`` calls. Names, units, ranges and the read-only flag are those of
firmware_protocol.params.PARAMS (the protocol's one table)::

    with open_device("can0") as dev:
        dump = dump_params(dev)                  # {"identity": {...}, "params": {...}}
        set_params(dev, {"torque_limit_nm": 0.8})   # refused while ENABLED or out of range
        restore_params(dev, dump)                # writes what differs, checks the identity
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_protocol.enums import DeviceState
from firmware_protocol.params import PARAMS, ParamSpec
from hil.errors import UsageError
from hil.jobs.device import Device, read_state

# the simulation-only parameters (SIM_*, ids >= 0x20: sample, reset, ...) are not the
# device's settings: a real amplifier does not have them, and restoring one would put a
# fresh plant in a simulator; they are left out of list/get/dump/restore
DEVICE_PARAMS: list[ParamSpec] = [p for p in PARAMS.values() if int(p.id) < 0x20]
PARAM_BY_NAME: dict[str, ParamSpec] = {p.name: p for p in DEVICE_PARAMS}
WRITABLE: list[ParamSpec] = [p for p in DEVICE_PARAMS if not p.read_only]
IDENTITY_PARAMS: list[ParamSpec] = [p for p in DEVICE_PARAMS if p.read_only]
# identity values a restore must find equal (another kind of device: refused)
MUST_MATCH = ("vendor_id", "product_id")
DUMP_FORMAT = 1


def spec_named(name: str) -> ParamSpec:
    try:
        return PARAM_BY_NAME[name]
    except KeyError:
        raise UsageError(f"unknown parameter {name!r} (known: {', '.join(PARAM_BY_NAME)})"
                         ) from None


def physical(p: ParamSpec, value: float) -> float | int:
    """A decoded value as written by a person: an int, or the float rounded to the wire's
    resolution (800000 * 1e-6 reads 0.8, not 0.7999999999999999)."""
    if p.scale is None:
        return int(value)
    return round(float(value), max(0, math.ceil(-math.log10(p.scale))))


def read_params(dev: Device, names: list[str] | None = None) -> dict[str, float | int]:
    """Values of ``names`` (default every parameter), in the units of PARAMS."""
    specs = [spec_named(n) for n in names] if names else list(DEVICE_PARAMS)
    return {p.name: physical(p, dev.driver.read_param(p.id)) for p in specs}


def check_value(p: ParamSpec, value: Any) -> float | int:
    """``value`` as this parameter takes it, or UsageError naming its range and unit."""
    unit = f" {p.unit}" if p.unit else ""
    if p.read_only:
        raise UsageError(f"{p.name} is read-only (an identity value)")
    if isinstance(value, bool):
        raise UsageError(f"{p.name}: expected a number, got {value!r}")
    if isinstance(value, str):
        try:
            value = int(value, 0) if p.scale is None else float(value)
        except ValueError:
            kind = "an integer" if p.scale is None else "a number"
            raise UsageError(f"{p.name}: expected {kind}, got {value!r}") from None
    if not isinstance(value, int | float):   # a TOML list, table or date
        raise UsageError(f"{p.name}: expected a number, got {value!r}")
    if p.scale is None:
        if isinstance(value, float):
            if not value.is_integer():
                raise UsageError(f"{p.name} is an integer{unit}, got {value!r}")
            value = int(value)
    else:
        value = float(value)
    if not (isinstance(value, int) or math.isfinite(value)) or not p.lo <= value <= p.hi:
        raise UsageError(f"{p.name} = {value!r} is out of range {p.lo:g}..{p.hi:g}{unit}")
    return value


def refuse_if_enabled(dev: Device) -> dict[str, Any]:
    """Parameters are written only while the amplifier is not ENABLED (the protocol's rule,
    checked here first so the operator hears it before anything is sent)."""
    st = read_state(dev)
    if st["state"] == DeviceState.ENABLED.name:
        raise UsageError(f"{dev.where} is ENABLED (a run in progress?): parameters are written "
                         "only while it is disabled; stop the run first")
    return st


def set_params(dev: Device, values: dict[str, Any]) -> dict[str, float | int]:
    """Write ``values`` ({name: value}); returns what the amplifier holds afterwards."""
    checked = {n: check_value(spec_named(n), v) for n, v in values.items()}
    dev.driver.identify()
    refuse_if_enabled(dev)
    got: dict[str, float | int] = {}
    for name, v in checked.items():
        p = PARAM_BY_NAME[name]
        got[name] = physical(p, dev.driver.write_param(p.id, v))
    return got


def dump_params(dev: Device) -> dict[str, Any]:
    """Every parameter as a TOML-ready document: identity values and writable ones."""
    ident = dev.driver.identify()
    values = read_params(dev)
    return {
        "format": DUMP_FORMAT,
        "device": {"link": dev.label, "node_id": dev.driver.node_id,
                   "protocol": f"{ident.protocol_major}.{ident.protocol_minor}"},
        "identity": {p.name: values[p.name] for p in IDENTITY_PARAMS},
        "params": {p.name: values[p.name] for p in WRITABLE},
    }


def dump_toml(doc: dict[str, Any]) -> str:
    import tomli_w

    lines = ["# hil params dump: restore with 'hil params restore FILE --link L'",
             "# [params] are written back; [identity] is checked (vendor_id, product_id must",
             "# match). Units are in the names; ranges: 'hil params list'.", ""]
    return "\n".join(lines) + tomli_w.dumps(doc)


def load_dump(path: Path) -> dict[str, Any]:
    """A dump file, checked: known names, values in range (the error names the key)."""
    import tomllib

    try:
        doc = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UsageError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise UsageError(f"{path}: not a parameter dump: {exc}") from None
    if doc.get("format") != DUMP_FORMAT or not isinstance(doc.get("params"), dict):
        raise UsageError(f"{path}: not a parameter dump of format {DUMP_FORMAT} "
                         "(expected format = 1 and a [params] table)")
    for name, v in doc["params"].items():
        try:
            check_value(spec_named(name), v)
        except UsageError as exc:
            raise UsageError(f"{path}: [params] {exc}") from None
    return doc


@dataclass
class RestoreOutcome:
    written: dict[str, float | int]
    unchanged: list[str]
    warnings: list[str] = field(default_factory=list)


def restore_params(dev: Device, doc: dict[str, Any]) -> RestoreOutcome:
    """Write a dump's [params] back (only those that differ), after checking [identity]."""
    now = dump_params(dev)
    notes = []
    for key, want in (doc.get("identity") or {}).items():
        have = now["identity"].get(key)
        if have == want:
            continue
        if key in MUST_MATCH:
            raise UsageError(f"the dump is of another device: {key} {want!r} in the file, "
                             f"{have!r} on {dev.where}")
        notes.append(f"{key}: {want!r} in the file, {have!r} on the device")
    changes = {k: v for k, v in doc["params"].items() if now["params"].get(k) != v}
    written = set_params(dev, changes) if changes else {}
    unchanged = [k for k in doc["params"] if k not in changes]
    return RestoreOutcome(written, unchanged, notes)
