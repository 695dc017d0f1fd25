"""Read recordings written by hil.recording.mcap_writer.

``read_recording`` reads the file sequentially with mcap's StreamReader, so a
file whose writer was killed (no summary, no footer, perhaps half a chunk at
the end) still yields every finished chunk; such a recording comes back with
``truncated=True`` and ``stop_reason=None``. Files that are not MCAP, or MCAP
written by another tool, are RecordingErrors that say which.
"""

from __future__ import annotations

import json
import struct
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader

from hil.errors import RecordingError
from hil.recording.mcap_writer import (
    FORMAT,
    KINDS,
    SCHEMA_PREFIX,
    TOPIC_META,
    TOPIC_SAMPLES,
    TOPIC_STOP,
)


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


def _records(path: Path):
    """Yield MCAP records; returns (via StopIteration value) whether the file ended cleanly."""
    with path.open("rb") as fh:
        reader = StreamReader(fh, validate_crcs=True)
        it = reader.records
        while True:
            try:
                rec = next(it)
            except StopIteration:
                return True
            except InvalidMagic:
                raise
            except (EndOfFile, struct.error, CRCValidationError, McapError, ValueError,
                    EOFError) as exc:
                # A half-written record at the end of a killed writer's file;
                # zstd/lz4 errors on a torn chunk land in ValueError/McapError too.
                return exc
            except Exception as exc:  # zstandard.ZstdError is not a ValueError
                if type(exc).__module__.startswith(("zstandard", "lz4")):
                    return exc
                raise
            yield rec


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
    gen = _records(p)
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
    except InvalidMagic:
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
    if meta.get("format") != FORMAT:
        raise RecordingError(
            f"{p}: recording format {meta.get('format')!r} is not {FORMAT!r} "
            "(written by another version of this software?)"
        )
    rec_kind = meta.get("kind")
    if kind is not None and rec_kind != kind:
        raise RecordingError(f"{p}: is a {rec_kind} recording, expected a {kind}")
    dtype = np.dtype([(c["name"], c["dtype"]) for c in meta["channels"]])
    units = {c["name"]: c["unit"] for c in meta["channels"]}
    samples = _assemble(p, blocks, dtype)
    truncated = stop is None or not footer
    if truncated:
        detail = f"{len(samples)} samples ({len(samples) / meta['rate_hz']:.3f} s) recovered"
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
        rate_hz=float(meta["rate_hz"]),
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


def _assemble(p: Path, blocks: list[dict], dtype: np.dtype) -> np.ndarray:
    n = sum(len(b[dtype.names[0]]) for b in blocks)
    out = np.zeros(n, dtype)
    pos = 0
    for b in sorted(blocks, key=lambda b: b["first_index"]):
        if b["first_index"] != pos:
            raise RecordingError(
                f"{p}: samples {pos}..{b['first_index'] - 1} are missing from the middle of "
                "the recording (corrupt file)"
            )
        m = len(b[dtype.names[0]])
        for name in dtype.names:
            col = b[name]
            if dtype.fields[name][0].kind == "f":
                # null (written for NaN/inf) becomes NaN
                out[name][pos:pos + m] = np.array(col, dtype=float)
            else:
                out[name][pos:pos + m] = col
        pos += m
    return out
