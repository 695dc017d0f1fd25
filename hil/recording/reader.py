"""Read recordings written by hil.recording.mcap_writer.

``read_recording`` reads the file sequentially with mcap's StreamReader, so a
file whose writer was killed (no summary, no footer, perhaps half a chunk at
the end) still yields every finished chunk; such a recording comes back with
``truncated=True`` and ``stop_reason=None``. Files that are not MCAP, or MCAP
written by another tool, are RecordingErrors that say which.

Files are untrusted input: decompression and allocation are bounded
(hil.recording.mcap_records), a damaged file (a bit flip inside a chunk, a bad
CRC) is a :class:`CorruptRecordingError`, never "truncated", and the metadata and
every sample block are checked against the schema the writer uses (channels,
rate, kinds, dtypes, lengths): each problem is one RecordingError naming it.
"""


from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Channel, Footer, Message, Metadata, Schema

from hil.errors import RecordingError
from hil.recording.mcap_records import NotMcapError, iter_records
from hil.recording.mcap_writer import (
    FORMAT,
    KINDS,
    SCHEMA_PREFIX,
    TOPIC_META,
    TOPIC_SAMPLES,
    TOPIC_STOP,
)

# what a recording's metadata may declare (the writer records scalar channels only)
MAX_CHANNELS = 1024
MAX_RATE_HZ = 1e6
_DTYPE_KINDS = "fiub"


class TruncatedRecordingWarning(UserWarning):
    """A recording had no stop record: its writer was killed; finished chunks were kept."""


@dataclass
class Recording:
    """One demonstration or run, as read back from its file.

    ``samples`` is a structured array with the dtype the writer was given
    (lossless: float64 channels round-trip exactly). ``stop_reason`` is None
    when the writer never closed (killed); then ``truncated`` is True.
    """

    path: Path
    kind: str
    metadata: dict[str, Any]
    samples: np.ndarray
    units: dict[str, str]
    rate_hz: float
    stop_reason: str | None
    summary: dict[str, Any] = field(default_factory=dict)
    truncated: bool = False
    library: str = ""

    @property
    def n_samples(self) -> int:
        return len(self.samples)

    @property
    def duration_s(self) -> float:
        return self.n_samples / self.rate_hz

    @property
    def t_s(self) -> np.ndarray:
        """Sample times (s): the recorded t_s channel, else index / rate."""
        if "t_s" in (self.samples.dtype.names or ()):
            return self.samples["t_s"]
        return np.arange(self.n_samples) / self.rate_hz

    @property
    def mode(self) -> str | None:
        return self.metadata.get("mode")

    @property
    def sample(self) -> str | None:
        return self.metadata.get("sample")

    def channel(self, name: str) -> np.ndarray:
        names = self.samples.dtype.names or ()
        if name not in names:
            raise RecordingError(
                f"{self.path}: no channel {name!r} (has: {', '.join(names)})"
            )
        return self.samples[name]


def read_recording(path: str | Path, *, kind: str | None = None,
                   allow_truncated: bool = True) -> Recording:
    """Read a recording. ``kind`` ("demonstration"/"run"), if given, must match.

    A truncated file (writer killed) gives a TruncatedRecordingWarning and a
    Recording with ``truncated=True``, or a RecordingError if not
    ``allow_truncated``.
    """
    p = Path(path)
    if kind is not None and kind not in KINDS:
        raise RecordingError(f"unknown recording kind {kind!r}; expected one of {KINDS}")
    if not p.exists():
        raise RecordingError(f"{p}: no such file")
    if p.is_dir():
        raise RecordingError(f"{p}: is a directory, not a recording")
    if p.stat().st_size == 0:
        raise RecordingError(f"{p}: is empty (0 bytes), not a recording")
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    meta: dict | None = None
    stop: dict | None = None
    blocks: list[dict] = []
    footer = False
    library = ""
    gen = iter_records(p)
    ended: Any = None
    try:
        while True:
            try:
                rec = next(gen)
            except StopIteration as si:
                ended = si.value
                break
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Footer):
                footer = True
            elif type(rec).__name__ == "Header":
                library = rec.library
            elif isinstance(rec, Metadata):
                pass  # the same content arrives as /hil/meta and /hil/stop messages
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None:
                    continue
                if ch.topic == TOPIC_SAMPLES:
                    blocks.append(_decode(p, rec))
                elif ch.topic == TOPIC_META and meta is None:
                    meta = _decode(p, rec)
                elif ch.topic == TOPIC_STOP:
                    stop = _decode(p, rec)
    except NotMcapError:
        raise RecordingError(
            f"{p}: not an MCAP file (bad magic bytes); hil recordings are MCAP files "
            "written by 'hil capture' or 'hil replay'"
        ) from None
    ours = [s for s in schemas.values() if s.name.startswith(SCHEMA_PREFIX)]
    if meta is None or not ours:
        if not footer and ended is not True and not channels:
            raise RecordingError(f"{p}: truncated before any data was written (empty recording)")
        topics = sorted({c.topic for c in channels.values()})
        raise RecordingError(
            f"{p}: an MCAP file, but not a hil recording (no {TOPIC_META} message; "
            f"written by {library or 'an unknown tool'!r}; topics: {', '.join(topics) or 'none'})"
        )
    if not isinstance(meta, dict):
        raise RecordingError(f"{p}: bad metadata: the {TOPIC_META} message is a "
                             f"{type(meta).__name__}, not an object")
    if meta.get("format") != FORMAT:
        raise RecordingError(
            f"{p}: recording format {meta.get('format')!r} is not {FORMAT!r} "
            "(written by another version of this software?)"
        )
    dtype, units, rate_hz = _check_meta(p, meta)
    rec_kind = meta["kind"]
    if kind is not None and rec_kind != kind:
        raise RecordingError(f"{p}: is a {rec_kind} recording, expected a {kind}")
    if stop is not None and not (isinstance(stop, dict)
                                 and isinstance(stop.get("stop_reason"), str)
                                 and isinstance(stop.get("summary", {}), (dict, type(None)))):
        raise RecordingError(f"{p}: bad stop record: expected an object with a stop_reason "
                             f"string and a summary object, got {_short(stop)}")
    samples = _assemble(p, blocks, dtype)
    truncated = stop is None or not footer
    if truncated:
        detail = f"{len(samples)} samples ({len(samples) / rate_hz:.3f} s) recovered"
        if not allow_truncated:
            raise RecordingError(
                f"{p}: truncated recording (its writer was killed before it closed the "
                f"file; {detail}); capture it again"
            )
        warnings.warn(f"{p}: truncated recording, {detail}", TruncatedRecordingWarning,
                      stacklevel=2)
    return Recording(
        path=p,
        kind=rec_kind,
        metadata=meta,
        samples=samples,
        units=units,
        rate_hz=rate_hz,
        stop_reason=None if stop is None else stop.get("stop_reason"),
        summary={} if stop is None else (stop.get("summary") or {}),
        truncated=truncated,
        library=library,
    )


def _decode(p: Path, rec: Message) -> dict:
    try:
        return json.loads(rec.data)
    except (ValueError, UnicodeDecodeError) as exc:
        raise RecordingError(f"{p}: corrupt message at log time {rec.log_time} ns: {exc}") from None


def _short(value: Any, n: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= n else text[:n] + "..."


def _check_meta(p: Path, meta: dict) -> tuple[np.dtype, dict[str, str], float]:
    """The channels' dtype, their units and the rate, or a RecordingError naming the key."""
    def bad(key: str, want: str, got: Any) -> RecordingError:
        return RecordingError(f"{p}: bad metadata: {key!r} {want}, got {_short(got)}")

    if meta.get("kind") not in KINDS:
        raise bad("kind", f"must be one of {', '.join(KINDS)}", meta.get("kind"))
    if "rate_hz" not in meta:
        raise RecordingError(f"{p}: bad metadata: 'rate_hz' (the loop rate) is missing")
    rate = meta["rate_hz"]
    if (isinstance(rate, bool) or not isinstance(rate, (int, float)) or not math.isfinite(rate)
            or not 0 < rate <= MAX_RATE_HZ):
        raise bad("rate_hz", f"must be a number > 0 and <= {MAX_RATE_HZ:g}", rate)
    if "channels" not in meta:
        raise RecordingError(f"{p}: bad metadata: 'channels' (the list of recorded channels) "
                             "is missing")
    chans = meta["channels"]
    if not isinstance(chans, list) or not 1 <= len(chans) <= MAX_CHANNELS:
        raise bad("channels", f"must be a list of 1 to {MAX_CHANNELS} channels", chans)
    fields, units = [], {}
    for i, c in enumerate(chans):
        key = f"channels[{i}]"
        if not isinstance(c, dict):
            raise bad(key, "must be an object with name, dtype and unit", c)
        for k in ("name", "dtype", "unit"):
            if not isinstance(c.get(k), str) or not c[k] or len(c[k]) > 200:
                raise bad(f"{key}.{k}", "must be a non-empty string", c.get(k))
        if c["name"] in units:
            raise bad(f"{key}.name", "must be unique", c["name"])
        try:
            dt = np.dtype(c["dtype"])
        except (TypeError, ValueError, SyntaxError):
            dt = None
        if dt is None or dt.kind not in _DTYPE_KINDS or dt.shape != () or dt.itemsize > 8 \
                or dt.names:
            raise bad(f"{key}.dtype", "must be a scalar float, int, uint or bool numpy dtype",
                      c["dtype"])
        fields.append((c["name"], dt))
        units[c["name"]] = c["unit"]
    return np.dtype(fields), units, float(rate)


def _assemble(p: Path, blocks: list[Any], dtype: np.dtype) -> np.ndarray:
    """The sample blocks as one array, each checked against the channels' dtype."""
    names = dtype.names
    checked = []
    for b in blocks:
        first = b.get("first_index") if isinstance(b, dict) else None
        if isinstance(first, bool) or not isinstance(first, int) or first < 0:
            raise RecordingError(f"{p}: bad sample block: 'first_index' must be an integer "
                                 f">= 0, got {_short(first if isinstance(b, dict) else b)}")
        missing = [n for n in names if n not in b]
        if missing:
            raise RecordingError(f"{p}: bad sample block at sample {first}: no channel "
                                 f"{missing[0]!r}")
        m = None
        for name in names:
            col = b[name]
            if not isinstance(col, list):
                raise RecordingError(f"{p}: bad sample block at sample {first}: channel "
                                     f"{name!r} is a {type(col).__name__}, not a list")
            if m is None:
                m = len(col)
            elif len(col) != m:
                raise RecordingError(f"{p}: bad sample block at sample {first}: channel "
                                     f"{name!r} has {len(col)} samples, {names[0]!r} has {m}")
        checked.append((first, m or 0, b))
    n = sum(m for _, m, _ in checked)
    out = np.zeros(n, dtype)
    pos = 0
    for first, m, b in sorted(checked, key=lambda t: t[0]):
        if first != pos:
            what = "missing from the middle of" if first > pos else "given twice in"
            lo, hi = (pos, first - 1) if first > pos else (first, pos - 1)
            raise RecordingError(f"{p}: samples {lo}..{hi} are {what} the recording "
                                 "(corrupt file)")
        for name in names:
            _fill(p, out[name], pos, m, b[name], dtype.fields[name][0], name, first)
        pos += m
    return out


_NUMBER_TYPES = frozenset({float, int, type(None)})


def _fill(p: Path, dest: np.ndarray, pos: int, m: int, col: list, dt: np.dtype, name: str,
          first: int) -> None:
    kind = dt.kind
    types = set(map(type, col))   # C speed: a 10 kHz, 10 s file has 100 000 values a channel
    if kind == "f":   # numbers, or null (written for NaN/inf)
        ok = types <= _NUMBER_TYPES
    elif kind == "b":
        ok = types <= {bool}
    else:
        info = np.iinfo(dt)
        ok = types <= {int} and (not col or (info.min <= min(col) and max(col) <= info.max))
    if not ok:
        want = {"f": "numbers", "b": "booleans"}.get(kind, f"integers that fit {dt.str}")
        raise RecordingError(f"{p}: bad sample block at sample {first}: channel {name!r} "
                             f"must hold {want} ({dt.str})")
    if kind == "f" and type(None) in types:
        col = [np.nan if v is None else v for v in col]
    dest[pos:pos + m] = np.array(col, dtype=dt)
