"""The zero offset kept in a file: ``hil zero --save FILE`` writes it, ``hil capture`` and
``hil replay --zero-from FILE`` read it (the contact point, so x = 0 there, without
closing on the object again).

A small TOML file::

    offset_rad = 0.11698      # raw joint position of contact: x = 0 there
    force_nm = 0.0212         # RFOB force when contact was declared
    travel_time_s = 0.59
    link = "slcan-pty (slcan adapter (simulated on a pty))"
    sample = "balloons"
    found_at = "2026-12-15T02:50:01+00:00"
"""

from __future__ import annotations

import datetime as _dt
import math
from pathlib import Path

import tomli_w

from hil.config import read_toml
from hil.errors import ConfigError, RecordingError
from hil.jobs.simbench import ZeroResult


def write_zero_file(path: str | Path, res: ZeroResult, *, link: str, sample: str | None,
                    force: bool = False) -> Path:
    p = Path(path)
    doc = {"offset_rad": float(res.offset_rad), "force_nm": float(res.force_nm),
           "travel_time_s": float(res.travel_time_s), "link": link, "sample": sample or "",
           "found_at": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")}
    try:
        with p.open("wb" if force else "xb") as fh:   # x: never clobber without --force
            tomli_w.dump(doc, fh)
    except FileExistsError:
        raise RecordingError(f"{p} already exists; pass --force to overwrite it") from None
    except OSError as exc:
        raise RecordingError(f"cannot write {p}: {exc.strerror}") from None
    return p


def read_zero_file(path: str | Path) -> tuple[ZeroResult, dict]:
    """The ZeroResult kept in ``path`` (``source`` names the file) and the whole record."""
    p = Path(path)
    doc = read_toml(p)
    off = doc.get("offset_rad")
    if isinstance(off, bool) or not isinstance(off, int | float) or not math.isfinite(off) or abs(off) > 10:
        raise ConfigError(f"{p}: key 'offset_rad': must be a finite number of rad within "
                          f"+-10, got {off!r}")
    extra = {}
    for key in ("force_nm", "travel_time_s"):   # what the zeroing measured: optional, numbers if given
        v = doc.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v)):
            raise ConfigError(f"{p}: key '{key}': must be a finite number, got {v!r}")
        extra[key] = math.nan if v is None else float(v)
    res = ZeroResult(offset_rad=float(off), force_nm=extra["force_nm"], travel_time_s=extra["travel_time_s"],
                     ticks=0, source=str(p))
    return res, doc
