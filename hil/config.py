"""TOML configuration: pydantic models validated at load time.

Every error names the file, the dotted key and the allowed range, e.g.::

    configs/gains.toml: key 'position.k_pos_per_s2': must be > 0 and <= 1e+07, got -5

Models forbid unknown keys so a misspelled key is an error, not a silent default.
"""

from __future__ import annotations

import os
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, TypeVar

import annotated_types
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from hil.errors import ConfigError

# The packaged defaults (package data: hil/configs is the layout's configs/ folder), a real
# directory in a wheel, an editable install and a checkout alike.
CONFIG_DIR = Path(str(resources.files("hil").joinpath("configs")))
APP_NAME = "hil-gripper"


def config_roots() -> list[tuple[str, Path]]:
    """Where link, job, safety and scheduler files are looked for, first match wins:
    the current directory, ``$HIL_CONFIG_DIR``, the user's config directory
    (platformdirs), the packaged defaults. Each root has the packaged layout
    (``safety.toml``, ``links/NAME.toml``, ``jobs/NAME.toml``)."""
    import platformdirs

    roots = [("current directory", Path.cwd())]
    env = os.environ.get("HIL_CONFIG_DIR")
    if env:
        roots.append(("$HIL_CONFIG_DIR", Path(env)))
    roots.append(("user config dir", Path(platformdirs.user_config_dir(APP_NAME))))
    roots.append(("packaged defaults", CONFIG_DIR))
    return roots


def find_config(relpath: str) -> tuple[Path, str]:
    """(path, which root) of the first ``relpath`` along :func:`config_roots`; the packaged
    path (which may not exist) if none has it."""
    for label, root in config_roots():
        p = root / relpath
        if p.is_file():
            return p, label
    return CONFIG_DIR / relpath, "packaged defaults"


def config_names(subdir: str) -> dict[str, tuple[Path, str]]:
    """Every ``subdir/NAME.toml`` found along the search path: NAME -> (path, root)."""
    found: dict[str, tuple[Path, str]] = {}
    for label, root in config_roots():
        d = root / subdir
        if d.is_dir():
            for f in sorted(d.glob("*.toml")):
                found.setdefault(f.stem, (f, label))
    return found

M = TypeVar("M", bound=BaseModel)


class StrictModel(BaseModel):
    """Base for config sections: unknown keys are errors, values are not coerced from strings."""

    # allow_inf_nan=False: TOML has inf and nan literals; no setting of ours means them
    model_config = ConfigDict(extra="forbid", strict=False, frozen=True, allow_inf_nan=False)


def _constraints(field: Any) -> list[Any]:
    """The field's constraint objects, including those inside ``Annotated[T, Field(...)] | None``."""
    found = list(field.metadata)
    for arg in getattr(field.annotation, "__args__", ()):
        for meta in getattr(arg, "__metadata__", ()):
            found.extend(getattr(meta, "metadata", [meta]))
    return found


def _field_range(model: type[BaseModel], loc: tuple[Any, ...]) -> str:
    """Describe the constraints on the field at ``loc`` ("> 0 and <= 1e+07"), or ''."""
    current: Any = model
    field = None
    skip_key = False  # the next loc part is a dict key or list index, not a field name
    for part in loc:
        if skip_key or isinstance(part, int):
            skip_key = False
            continue
        fields = getattr(current, "model_fields", None)
        if not fields or part not in fields:
            return ""
        field = fields[part]
        ann = field.annotation
        origin = getattr(ann, "__origin__", None)
        skip_key = origin in (dict, list)
        current = None
        for cand in (ann, *getattr(ann, "__args__", ())):
            if isinstance(cand, type) and issubclass(cand, BaseModel):
                current = cand
    if field is None:
        return ""
    parts = []
    for meta in _constraints(field):
        for attr, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
            if isinstance(meta, getattr(annotated_types, attr.capitalize())):
                parts.append(f"{sym} {getattr(meta, attr):g}")
    if parts:
        return " and ".join(parts)
    if field.annotation is not None:
        return f"of type {getattr(field.annotation, '__name__', str(field.annotation))}"
    return ""


def _printable(text: str) -> str:
    """``text`` with control and other unprintable characters escaped (\\r, \\x85): a key of a
    user's file is echoed in an error line, which a raw \\r or \\n would break."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def format_validation_error(path: str | Path, model: type[BaseModel], err: ValidationError) -> str:
    """One line per problem: file, dotted key, allowed range and the value given."""
    lines = []
    for e in err.errors():
        key = _printable(".".join(str(p) for p in e["loc"])) or "<top level>"
        kind = e["type"]
        if kind == "missing":
            rng = _field_range(model, e["loc"])
            what = "is missing" + (f" (must be {rng})" if rng else "")
        elif kind == "extra_forbidden":
            what = "is not a known key (misspelled?)"
        else:
            rng = _field_range(model, e["loc"])
            numeric = kind in ("float_parsing", "float_type", "int_parsing", "int_type", "int_from_float")
            if kind == "value_error":  # a validator's own sentence says more than the range
                what = e["msg"].removeprefix("Value error, ")
            elif rng and not rng.startswith("of type"):
                what = f"must be {'a number ' if numeric else ''}{rng}"
            else:
                what = e["msg"][0].lower() + e["msg"][1:]
            what += f", got {e.get('input')!r}"
        lines.append(f"{path}: key '{key}': {what}")
    return "\n".join(lines)


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file, turning I/O and syntax errors into ConfigError naming the file."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such config file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: not UTF-8 text (byte {exc.start}: "
                          f"{exc.reason})") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory, not a config file") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror}") from None


def validate(model: type[M], data: dict[str, Any], path: str | Path = "<config>") -> M:
    """Validate ``data`` against ``model``; errors become ConfigError naming file and key."""
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(format_validation_error(path, model, err)) from None


def load(model: type[M], path: str | Path, section: str | None = None) -> M:
    """Load ``path`` (optionally one top-level ``section`` of it) into ``model``."""
    data = read_toml(path)
    if section is not None:
        if section not in data:
            raise ConfigError(f"{path}: missing section [{section}]")
        data = data[section]
    return validate(model, data, path)


class LinkTimeouts(StrictModel):
    """Timeouts a link file (``[timeouts]``) or a profile may override; None: not named.

    Shared by the link file (hil.drivers.link_config) and the safety file
    (hil.safety.config: the strict defaults and ``[link.simulated]``); the link file's
    section wins over both (hil.runtime.config.link_timeouts).
    """

    # host: no fresh telemetry for this many periods stops the run (driver and supervisor)
    telemetry_timeout_periods: Annotated[float, Field(ge=1, le=10_000)] | None = None
    # host: wait this many periods for a command's telemetry before counting it missing
    exchange_timeout_periods: Annotated[float, Field(gt=0, le=1000)] | None = None
    # host: the echoed command sequence not advancing for this many periods
    stale_sequence_periods: Annotated[float, Field(ge=1, le=10_000)] | None = None
    # amplifier: command watchdog written at connect [ms]; 0 = the amplifier's own
    amplifier_watchdog_ms: Annotated[float, Field(ge=0, le=1000)] | None = None
    # host loop: late for this long in a row stops the run (scheduler.max_consecutive_late_s)
    max_consecutive_late_s: Annotated[float, Field(gt=0, le=60)] | None = None
