"""Write demonstration and run recordings as MCAP with JSON-schema channels.

A recording is one MCAP file (profile "", library "hil-gripper/<version> ...")
with these channels, all ``json`` messages with ``jsonschema`` schemas:

``/hil/meta``     one message at the start: everything in the metadata (below).
``/hil/samples``  the lossless record: one columnar block per ``block_s`` of
                  samples, ``{"first_index": n, "t_s": [...], "x_cmd_rad": [...], ...}``.
``/hil/plot``     one message per sample, decimated to at most ``plot_rate_hz``,
                  with the same fields as scalars: what Foxglove's and
                  PlotJuggler's plot panels draw directly.
``/hil/stop``     one message at a normal close: stop reason and summary.

The same metadata is also written as MCAP metadata records ("hil.recording" at
the start, "hil.stop" at close) so ``mcap info``-style tools show it without
decoding messages. Why this layout, and what it costs: docs/decisions/004-recording-format.md.

Crash safety: the writer finishes the open chunk and flushes the file (to the
OS, which survives the death of the process) whenever ``flush_interval_s`` of
sample time or of wall time has passed since the last flush, so a SIGKILL loses
at most that much (default 0.2 s) of what had reached the writer. The reader
recovers every finished chunk of a file that has no footer.

The writer runs in the recorder process, never in the control loop. It may be
built in one process and used in another: the file is opened at the first
``open()``/``write_block()``, and an unopened writer pickles.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap import __version__ as _mcap_version
from mcap.writer import CompressionType, Writer

import hil
from hil.errors import RecordingError, UsageError
from hil.outputs import open_exclusive
from hil.recording import tomldump
from hil.recording.live import LiveConfig, LiveServer

FORMAT = "hil-recording/1"
KINDS = ("demonstration", "run")
TOPIC_META = "/hil/meta"
TOPIC_SAMPLES = "/hil/samples"
TOPIC_PLOT = "/hil/plot"
TOPIC_STOP = "/hil/stop"
SCHEMA_PREFIX = "hil."
LIBRARY = f"hil-gripper/{hil.__version__}; mcap-python/{_mcap_version}"

_JSON_KIND = {"f": "number", "i": "integer", "u": "integer", "b": "boolean"}


def _json_default(obj: Any) -> Any:
    """Let metadata hold numpy scalars/arrays and paths."""
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


# allow_nan=False: Foxglove's JSON parser rejects NaN; non-finite samples are written as
# null (see _column) and metadata is sanitized. One encoder, built once: json.dumps with
# options builds a new one per call, a third of the cost of a plot message.
_ENCODER = json.JSONEncoder(default=_json_default, allow_nan=False, separators=(",", ":"))


def _dumps(obj: Any) -> bytes:
    return _ENCODER.encode(obj).encode()


def _sanitize(obj: Any) -> Any:
    """Metadata copy with non-finite floats as None (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _sanitize(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_sanitize(v) for v in obj]
    if hasattr(obj, "tolist"):
        return _sanitize(obj.tolist())
    return obj


def _column(values: np.ndarray) -> list:
    """One channel of a block as a JSON-ready list (non-finite floats become null)."""
    out = values.tolist()
    if values.dtype.kind == "f" and not np.isfinite(values).all():
        bad = np.flatnonzero(~np.isfinite(values))
        for i in bad.tolist():
            out[i] = None
    return out


def _field_schema(kind: str, unit: str, array: bool) -> dict:
    jtype = _JSON_KIND[kind]
    scalar: dict[str, Any] = {"type": [jtype, "null"] if kind == "f" else jtype}
    if array:
        return {"type": "array", "items": scalar, "description": f"unit: {unit}"}
    return {**scalar, "description": f"unit: {unit}"}


class RunWriter:
    """Write one demonstration or run to an MCAP file.

    Parameters
    ----------
    path:
        Output file. An existing file is a RecordingError unless ``force``.
    kind:
        ``"demonstration"`` or ``"run"``.
    metadata:
        Everything that describes the recording. Must hold ``rate_hz`` (the
        loop rate, Hz). Expected keys: ``mode``, ``sample``, ``link``,
        ``gains``, ``filters_hz``, ``config`` (a dict, also stored as TOML
        text). Numbers, strings, lists and dicts only.
    channels:
        numpy structured dtype of the records given to ``write_block``.
        Fields of kind float, int, uint or bool, scalar only.
    units:
        Unit of every field (see hil.recording.units.infer_units).
    block_s, plot_rate_hz, flush_interval_s:
        Samples per ``/hil/samples`` message (s of data), the rate of the
        decimated ``/hil/plot`` view (Hz), and the longest time data stays
        unflushed (s; bounds the loss on SIGKILL).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        kind: str,
        metadata: dict,
        channels: np.dtype,
        units: dict[str, str],
        force: bool = False,
        block_s: float = 0.05,
        plot_rate_hz: float = 1000.0,
        flush_interval_s: float = 0.2,
        compression: str = "zstd",
        live: LiveConfig | None = None,
    ):
        if kind not in KINDS:
            raise UsageError(f"recording kind must be one of {KINDS}, got {kind!r}")
        dtype = np.dtype(channels)
        if not dtype.names:
            raise UsageError("channels must be a structured numpy dtype with named fields")
        for name in dtype.names:
            f = dtype.fields[name][0]
            if f.kind not in _JSON_KIND or f.shape != ():
                raise UsageError(
                    f"channel {name!r} has dtype {f.str}{f.shape or ''}: only scalar "
                    "float, int, uint and bool channels can be recorded"
                )
        missing = [n for n in dtype.names if n not in units]
        if missing:
            raise UsageError("no unit given for channel(s) " + ", ".join(map(repr, missing)))
        rate_hz = metadata.get("rate_hz")
        if not isinstance(rate_hz, (int, float)) or not rate_hz > 0:
            raise UsageError(f"metadata must hold rate_hz > 0 (the loop rate), got {rate_hz!r}")
        for label, val in (("block_s", block_s), ("flush_interval_s", flush_interval_s),
                           ("plot_rate_hz", plot_rate_hz)):
            if not val > 0:
                raise UsageError(f"{label} must be > 0, got {val!r}")
        if compression not in ("zstd", "lz4", "none"):
            raise UsageError(f"compression must be zstd, lz4 or none, got {compression!r}")
        self.path = Path(path)
        self.kind = kind
        self.force = force
        self.dtype = dtype
        self.units = {n: units[n] for n in dtype.names}
        self.rate_hz = float(rate_hz)
        self.metadata = _sanitize(dict(metadata))
        self.block_n = max(1, int(round(block_s * self.rate_hz)))
        self.plot_every = max(1, math.ceil(self.rate_hz / plot_rate_hz))
        self.flush_interval_s = float(flush_interval_s)
        self.compression = compression
        self._check_target()
        self._fh: IO[bytes] | None = None
        self._mcap: Writer | None = None
        self._pending: list[np.ndarray] = []
        self._pending_n = 0
        self._n_written = 0          # samples handed to MCAP so far
        self._closed = False
        self._start_ns = 0
        self._last_flush_wall = 0.0
        self._last_flush_index = 0
        self._has_t = "t_s" in dtype.names
        self.live = live.check() if live is not None else None
        self._live: LiveServer | None = None

    # -- lifecycle -------------------------------------------------------------------------
    def _check_target(self) -> None:
        if self.path.exists() and not self.force:
            raise RecordingError(f"{self.path} already exists; pass --force to overwrite it")
        if not self.path.parent.is_dir():
            raise RecordingError(f"{self.path.parent} is not a directory")

    def __getstate__(self) -> dict:
        if self._fh is not None:
            raise RecordingError("an open RunWriter cannot be moved to another process")
        return self.__dict__.copy()

    def __enter__(self) -> RunWriter:
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self._closed:
            reason = "normal" if exc_type is None else f"error: {exc_type.__name__}: {exc}"
            self.close(reason, {})

    @property
    def n_samples(self) -> int:
        """Samples accepted so far (written or pending)."""
        return self._n_written + self._pending_n

    def open(self) -> None:
        """Create the file and write the header, schemas and metadata (idempotent)."""
        if self._fh is not None:
            return
        if self._closed:
            raise RecordingError(f"{self.path}: writer already closed")
        try:
            self._fh = open_exclusive(self.path, force=self.force)
        except FileExistsError:
            raise RecordingError(
                f"{self.path} already exists; pass --force to overwrite it"
            ) from None
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot create: {exc.strerror}") from None
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}[self.compression]
        # chunk_size is a backstop only; chunks normally end at each timed flush.
        self._mcap = w = Writer(self._fh, chunk_size=4 * 1024 * 1024, compression=comp)
        w.start(profile="", library=LIBRARY)
        self._start_ns = time.time_ns()
        names = self.dtype.names
        fields = {n: self.dtype.fields[n][0].kind for n in names}
        sample_props = {n: _field_schema(fields[n], self.units[n], array=True) for n in names}
        block_schema = {
            "title": SCHEMA_PREFIX + "SampleBlock",
            "type": "object",
            "description": "Consecutive loop samples, one array per channel (columnar).",
            "properties": {
                "first_index": {"type": "integer", "description": "index of the first sample"},
                **sample_props,
            },
            "required": ["first_index", *names],
        }
        plot_schema = {
            "title": SCHEMA_PREFIX + "Sample",
            "type": "object",
            "description": f"One loop sample, every {self.plot_every}th, for plotting.",
            "properties": {
                "index": {"type": "integer", "description": "sample index"},
                **{n: _field_schema(fields[n], self.units[n], array=False) for n in names},
            },
        }
        meta_schema = {"title": SCHEMA_PREFIX + "Meta", "type": "object"}
        stop_schema = {
            "title": SCHEMA_PREFIX + "Stop",
            "type": "object",
            "properties": {"stop_reason": {"type": "string"}, "summary": {"type": "object"},
                           "n_samples": {"type": "integer"}},
        }
        self._ch = {}
        if self.live is not None:
            self._live = LiveServer(self.live)
        for topic, schema in ((TOPIC_META, meta_schema), (TOPIC_SAMPLES, block_schema),
                              (TOPIC_PLOT, plot_schema), (TOPIC_STOP, stop_schema)):
            sid = w.register_schema(schema["title"], "jsonschema", _dumps(schema))
            self._ch[topic] = w.register_channel(topic, "json", sid)
            if self._live is not None:
                self._live.add_channel(topic, schema["title"], _dumps(schema))
        self.metadata.setdefault("created_unix_ns", self._start_ns)
        meta = self.full_metadata()
        w.add_metadata("hil.recording", self._metadata_record(meta))
        w.add_message(self._ch[TOPIC_META], self._start_ns, _dumps(meta), self._start_ns)
        if self._live is not None:
            self._live.set_meta(TOPIC_META, _dumps(meta), self._start_ns)
        self._flush()

    def _add(self, topic: str, log_time_ns: int, data: bytes, publish_time_ns: int,
             sequence: int = 0) -> None:
        """One message into the file, and the same bytes to the live view if there is one."""
        self._mcap.add_message(self._ch[topic], log_time_ns, data, publish_time_ns,
                               sequence=sequence)
        if self._live is not None:
            self._live.publish(topic, data, log_time_ns)

    def full_metadata(self) -> dict:
        """The /hil/meta message: caller's metadata plus what the writer knows."""
        return {
            **self.metadata,
            "format": FORMAT,
            "kind": self.kind,
            "rate_hz": self.rate_hz,
            "software_version": hil.__version__,
            "python": platform.python_version(),
            "mcap_python": _mcap_version,
            "channels": [
                {"name": n, "dtype": self.dtype.fields[n][0].str, "unit": self.units[n]}
                for n in self.dtype.names
            ],
            "block_samples": self.block_n,
            "plot_every": self.plot_every,
            "flush_interval_s": self.flush_interval_s,
        }

    @staticmethod
    def _metadata_record(meta: dict) -> dict[str, str]:
        """MCAP metadata records are str->str: scalars as text, the rest as JSON/TOML."""
        rec: dict[str, str] = {}
        for k, v in meta.items():
            if k == "config" and isinstance(v, dict):
                rec["config_toml"] = tomldump.dumps(v)
            if isinstance(v, str):
                rec[k] = v
            elif isinstance(v, (bool, int, float)) or v is None:
                rec[k] = json.dumps(v)
            else:
                rec[k + "_json"] = _dumps(v).decode()
        return rec

    # -- data ------------------------------------------------------------------------------
    def write_block(self, records: np.ndarray) -> None:
        """Accept consecutive samples (a structured array of ``channels``' dtype)."""
        if self._closed:
            raise RecordingError(f"{self.path}: write after close")
        if records.dtype != self.dtype:
            if records.dtype.names != self.dtype.names:
                raise UsageError(
                    f"records have fields {records.dtype.names}, this writer expects "
                    f"{self.dtype.names}"
                )
            records = records.astype(self.dtype)
        self.open()
        if len(records):
            # copy: the caller's buffer (a shared-memory ring) is reused after we return
            self._pending.append(np.array(records, copy=True))
            self._pending_n += len(records)
        while self._pending_n >= self.block_n:
            self._emit(self.block_n)
        now = time.monotonic()
        # n_samples, not _n_written: pending samples count as "data not yet flushed"
        due_data = (self.n_samples - self._last_flush_index) >= self.flush_interval_s * self.rate_hz
        if due_data or now - self._last_flush_wall >= self.flush_interval_s:
            if self._pending_n:
                self._emit(self._pending_n)
            self._flush()

    def _take(self, n: int) -> np.ndarray:
        buf = np.concatenate(self._pending) if len(self._pending) > 1 else self._pending[0]
        block, rest = buf[:n], buf[n:]
        self._pending = [rest] if len(rest) else []
        self._pending_n = len(rest)
        return block

    def _log_time(self, index: int, t_s: float | None) -> int:
        if t_s is None or not math.isfinite(t_s):
            t_s = index / self.rate_hz
        return self._start_ns + int(round(t_s * 1e9))

    def _emit(self, n: int) -> None:
        block = self._take(n)
        first = self._n_written
        t = block["t_s"] if self._has_t else None
        msg = {"first_index": first}
        cols = {}
        for name in self.dtype.names:
            cols[name] = msg[name] = _column(block[name])
        # log and publish time: the block's first sample (a constant publish time piles
        # every block at t0 in tools that plot by publish time, e.g. PlotJuggler)
        lt0 = self._log_time(first, None if t is None else float(t[0]))
        self._add(TOPIC_SAMPLES, lt0, _dumps(msg), lt0, sequence=first)
        # decimated per-sample view: sample indices that are multiples of plot_every
        start = (-first) % self.plot_every
        names = self.dtype.names
        for i in range(start, n, self.plot_every):
            idx = first + i
            row = {"index": idx}
            for name in names:
                row[name] = cols[name][i]
            lt = self._log_time(idx, None if t is None else float(t[i]))
            self._add(TOPIC_PLOT, lt, _dumps(row), lt, sequence=idx)
        self._n_written += n

    def _flush(self) -> None:
        self._mcap.flush()   # finishes the chunk, writes and flushes the stream
        self._last_flush_wall = time.monotonic()
        self._last_flush_index = self._n_written

    def close(self, stop_reason: str, summary: dict | None = None) -> None:
        """Write what is pending, the stop record, the summary/index, and close the file."""
        if self._closed:
            return
        self.open()
        if self._pending_n:
            self._emit(self._pending_n)
        w = self._mcap
        end_ns = self._log_time(self._n_written, None)
        stop = {"stop_reason": str(stop_reason), "summary": _sanitize(summary or {}),
                "n_samples": self._n_written}
        self._add(TOPIC_STOP, end_ns, _dumps(stop), end_ns)
        w.add_metadata("hil.stop", self._metadata_record(stop))
        w.finish()
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._fh.close()
        self._closed = True
        if self._live is not None:
            live, self._live = self._live, None
            live.close()
