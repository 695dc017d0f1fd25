"""Log the raw CAN traffic of a run in python-can's ASC or BLF format.

The process that owns the bus (the driver, inside the control loop) calls
``BusLogger.log(msg, rx)`` for every frame it sends or receives. That call
only packs the frame into a preallocated buffer with ``struct.pack_into``
(no allocation, no I/O); when the buffer is full it is written to a spool
file next to the log in one ``os.write`` (see docs/recordings.md for the
measured costs). ``close()`` — after the run, outside the hot path — turns
the spool into the ASC/BLF file with python-can's own writers, so
``can.LogReader``, ``python -m can.player`` and ``can.logconvert`` read it.

If the process dies, the spool (``<log>.spool``) keeps every full buffer;
``convert_spool(spool, log)`` turns it into a log afterwards.
"""

from __future__ import annotations

import io
import os
import struct
import time
from pathlib import Path

import can

from hil.errors import RecordingError, UsageError
from hil.outputs import create_exclusive, open_exclusive

# timestamp, arbitration id, flags, dlc, data length, data (CAN FD: up to 64 bytes)
_FRAME = struct.Struct("<dIBBB64sx")
FRAME_BYTES = _FRAME.size  # 80
SUFFIXES = (".asc", ".blf")

_EXT, _RTR, _ERR, _FD, _BRS, _ESI, _RX = (1 << i for i in range(7))


class BusLogger:
    """Raw frame log of one bus. Not thread-safe: call from the thread that owns the bus."""

    def __init__(self, path: str | os.PathLike, *, force: bool = False,
                 buffer_frames: int = 4096, channel: str | int | None = None):
        self.path = Path(path)
        if self.path.suffix.lower() not in SUFFIXES:
            raise UsageError(
                f"{self.path}: bus logs are written as python-can ASC or BLF; "
                f"name the file *.asc or *.blf"
            )
        if self.path.exists() and not force:
            raise RecordingError(f"{self.path} already exists; pass --force to overwrite it")
        if buffer_frames < 1:
            raise UsageError(f"buffer_frames must be >= 1, got {buffer_frames}")
        self.spool_path = self.path.with_name(self.path.name + ".spool")
        self.channel = channel
        self._buf = bytearray(FRAME_BYTES * buffer_frames)
        self._cap = buffer_frames
        self._n = 0                      # frames in the buffer
        self.n_frames = 0                # frames logged in total
        try:
            # never truncated, never through a symlink: an existing spool holds the frames
            # of an earlier run that did not finish, and is only ever converted or removed
            self._fd = create_exclusive(self.spool_path, force=False)
        except FileExistsError:
            raise RecordingError(
                f"{self.spool_path} exists: the raw frames of an earlier run that did not "
                f"finish; convert it (hil.recording.buslog.convert_spool) or remove it"
            ) from None
        except OSError as exc:
            raise RecordingError(f"{self.spool_path}: cannot create: {exc.strerror}") from None
        self._closed = False
        self._last_ts = 0.0
        self._pack = _FRAME.pack_into    # bound once: the hot path does no lookups

    def log(self, msg: can.Message, rx: bool) -> None:
        """Record one frame sent (``rx=False``) or received (``rx=True``) on the bus."""
        flags = (
            (_EXT if msg.is_extended_id else 0) | (_RTR if msg.is_remote_frame else 0)
            | (_ERR if msg.is_error_frame else 0) | (_FD if msg.is_fd else 0)
            | (_BRS if msg.bitrate_switch else 0) | (_ESI if msg.error_state_indicator else 0)
            | (_RX if rx else 0)
        )
        data = msg.data  # a bytearray: struct packs it without a copy
        # one host time base for both directions: the host's clock when it saw the frame,
        # never the interface's own stamp (a socketcand server's, an adapter's), kept
        # non-decreasing so a reader sees monotonic timestamps
        ts = time.time()
        if ts < self._last_ts:
            ts = self._last_ts
        self._last_ts = ts
        self._pack(self._buf, self._n * FRAME_BYTES, ts, msg.arbitration_id, flags, msg.dlc,
                   len(data), data)
        self._n += 1
        self.n_frames += 1
        if self._n == self._cap:
            self._spill()

    def _spill(self) -> None:
        if self._n:
            os.write(self._fd, memoryview(self._buf)[: self._n * FRAME_BYTES])
            self._n = 0

    def close(self) -> int:
        """Write the ASC/BLF log from the spool, remove the spool; returns the frame count."""
        if self._closed:
            return self.n_frames
        self._spill()
        os.close(self._fd)
        self._closed = True
        convert_spool(self.spool_path, self.path, channel=self.channel, force=True)
        self.spool_path.unlink()
        return self.n_frames

    def __enter__(self) -> BusLogger:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_spool(spool: str | os.PathLike, channel: str | int | None = None) -> list[can.Message]:
    """Frames of a spool file (a torn last record, from a killed process, is dropped)."""
    raw = Path(spool).read_bytes()
    out = []
    for off in range(0, len(raw) - FRAME_BYTES + 1, FRAME_BYTES):
        ts, can_id, flags, dlc, n, data = _FRAME.unpack_from(raw, off)
        out.append(can.Message(
            timestamp=ts, arbitration_id=can_id, is_extended_id=bool(flags & _EXT),
            is_remote_frame=bool(flags & _RTR), is_error_frame=bool(flags & _ERR),
            is_fd=bool(flags & _FD), bitrate_switch=bool(flags & _BRS),
            error_state_indicator=bool(flags & _ESI), is_rx=bool(flags & _RX),
            dlc=dlc, data=data[:n], channel=channel, check=False,
        ))
    return out


def convert_spool(spool: str | os.PathLike, path: str | os.PathLike, *,
                  channel: str | int | None = None, force: bool = False) -> int:
    """Write the frames of ``spool`` to ``path`` (.asc/.blf) with python-can's writer."""
    path = Path(path)
    if path.suffix.lower() not in SUFFIXES:
        raise UsageError(f"{path}: name the bus log *.asc or *.blf")
    try:
        fh = open_exclusive(path, force=force)
    except FileExistsError:
        raise RecordingError(f"{path} already exists; pass --force to overwrite it") from None
    except OSError as exc:
        raise RecordingError(f"{path}: cannot create: {exc.strerror}") from None
    # ASC stores times relative to the first frame and cannot go back in time; a frame
    # the driver stamped just after one it received would otherwise break that.
    frames = sorted(read_spool(spool, channel), key=lambda m: m.timestamp)
    if path.suffix.lower() == ".asc":
        writer = can.ASCWriter(io.TextIOWrapper(fh, encoding="utf-8", newline=""))
    else:
        writer = can.BLFWriter(fh)
    try:
        for m in frames:
            writer.on_message_received(m)
    finally:
        writer.stop()
    return len(frames)


class LoggingBus:
    """A python-can bus that logs every frame it sends and receives to a BusLogger.

    Wraps the bus a driver's transport owns (``transport.bus = LoggingBus(transport.bus,
    logger)``): ``send``/``recv`` pass through, each frame costs one ``BusLogger.log``.
    """

    def __init__(self, bus: can.BusABC, logger: BusLogger):
        self._bus = bus
        self._log = logger.log
        self.logger = logger

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._bus.send(msg, timeout)
        self._log(msg, False)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = self._bus.recv(timeout)
        if msg is not None:
            self._log(msg, True)
        return msg

    def shutdown(self) -> None:
        self._bus.shutdown()

    def __getattr__(self, name: str):
        return getattr(self._bus, name)
