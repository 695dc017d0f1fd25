"""Bounded, non-blocking, single-producer single-consumer ring in shared memory.

The control loop (producer) hands one record per tick to the recorder process
(consumer) through a :class:`ShmRing`: a shared-memory file (``/dev/shm``, created with
``O_EXCL | O_NOFOLLOW``, mode 0600) mapped in both processes, holding a small header and a
numpy structured array of ``capacity`` records. Not ``multiprocessing.shared_memory``: on
Python 3.11 it starts multiprocessing's resource tracker, a ``python -c`` child with the
current directory first on its import path (a ``struct.py`` there would run). ``push`` never
blocks and never allocates a buffer: when the ring is full the record is dropped and the
drop counted, so the loop keeps its deadline whatever the consumer does.

Layout (all little-endian uint64 header words, then the records)::

    [0] write index   (written only by the producer: records pushed so far)
    [1] read index    (written only by the consumer: records consumed so far)
    [2] dropped       (written only by the producer: records refused because full)
    [3] closed        (producer: 1 once it will push no more)
    [4] capacity      [5] itemsize   [6] magic
    [7] heartbeat     (written only by the consumer: bumped every pass of its loop, so
                      the producer can tell a stalled or stopped consumer from an idle one)

Indices only grow; slot = index % capacity. The producer writes the record, then
publishes the new write index; the consumer copies records out, then publishes the new
read index. Each index word has one writer and aligned 8-byte stores are atomic, so no
lock is needed. This relies on the stores becoming visible in program order, which x86-64
(TSO) guarantees; on weakly ordered CPUs (aarch64) a torn record is possible in principle.
"""

from __future__ import annotations

import mmap
import os
import secrets
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hil.errors import UsageError

_MAGIC = 0x48494C52494E4731  # "HILRING1"
_HDR_WORDS = 8
_HDR_BYTES = _HDR_WORDS * 8
W_IDX, R_IDX, DROPPED, CLOSED, CAPACITY, ITEMSIZE, MAGIC, HEARTBEAT = range(8)


def _shm_dir() -> Path:
    d = Path("/dev/shm")
    return d if d.is_dir() else Path(tempfile.gettempdir())


class _SharedFile:
    """A named shared-memory block: a file in /dev/shm mapped with mmap."""

    def __init__(self, name: str, *, create: bool, size: int = 0) -> None:
        if "/" in name or name.startswith("."):
            raise UsageError(f"bad shared-memory name {name!r}")
        self.name = name
        self.path = _shm_dir() / name
        flags = os.O_RDWR | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
        if create:
            flags |= os.O_CREAT | os.O_EXCL
        fd = os.open(self.path, flags, 0o600)
        try:
            if create:
                os.ftruncate(fd, size)
            size = os.fstat(fd).st_size
            self._mmap = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        self.buf = memoryview(self._mmap)

    def close(self) -> None:
        self.buf.release()
        self._mmap.close()

    def unlink(self) -> None:
        os.unlink(self.path)


@dataclass(frozen=True)
class RingSpec:
    """What another process needs to attach: the shared-memory name, dtype and capacity."""

    name: str
    dtype: np.dtype
    capacity: int


class ShmRing:
    """SPSC ring of numpy records in shared memory. Create with :meth:`create`.

    Producer side: :meth:`push` (one record), :attr:`dropped`, :meth:`close_producer`.
    Consumer side (another process, :meth:`attach`): :meth:`read_block`, :attr:`available`.
    The creator owns the block and removes it with :meth:`unlink` (``close`` detaches).
    """

    def __init__(self, shm: _SharedFile, dtype: np.dtype, capacity: int,
                 owner: bool) -> None:
        self._shm = shm
        self.dtype = np.dtype(dtype)
        self.capacity = int(capacity)
        self.owner = owner
        self._hdr = np.ndarray((_HDR_WORDS,), dtype="<u8", buffer=shm.buf, offset=0)
        self.records = np.ndarray((self.capacity,), dtype=self.dtype, buffer=shm.buf,
                                  offset=_HDR_BYTES)
        # Producer-private copies: the producer is the only writer of these words.
        self._w = int(self._hdr[W_IDX])
        self._dropped = int(self._hdr[DROPPED])
        self._r_seen = int(self._hdr[R_IDX])
        self._closed = False

    # -- construction --------------------------------------------------------------------
    @classmethod
    def create(cls, dtype: np.dtype | list, capacity: int, *, name: str | None = None) -> ShmRing:
        """Allocate a ring of ``capacity`` records of ``dtype`` in new shared memory."""
        dt = np.dtype(dtype)
        if not dt.names:
            raise UsageError("the hand-off ring needs a structured dtype with named fields")
        if dt.hasobject:
            raise UsageError("the hand-off ring cannot carry Python objects (dtype has 'O')")
        capacity = int(capacity)
        if capacity < 2:
            raise UsageError(f"ring capacity must be >= 2 records, got {capacity}")
        name = name or f"hil-ring-{secrets.token_hex(6)}"
        shm = _SharedFile(name, create=True, size=_HDR_BYTES + capacity * dt.itemsize)
        hdr = np.ndarray((_HDR_WORDS,), dtype="<u8", buffer=shm.buf)
        hdr[:] = 0
        hdr[CAPACITY] = capacity
        hdr[ITEMSIZE] = dt.itemsize
        hdr[MAGIC] = _MAGIC
        del hdr
        return cls(shm, dt, capacity, owner=True)

    @classmethod
    def attach(cls, spec: RingSpec, *, track: bool = True) -> ShmRing:
        """Open a ring created by another process (``track`` is kept for callers; no
        resource tracker is involved, the creator alone unlinks the ring)."""
        try:
            shm = _SharedFile(spec.name, create=False)
        except FileNotFoundError:
            raise UsageError(f"no hand-off ring named {spec.name!r} (already unlinked?)") from None
        hdr = np.ndarray((_HDR_WORDS,), dtype="<u8", buffer=shm.buf)
        ok = (int(hdr[MAGIC]) == _MAGIC and int(hdr[CAPACITY]) == spec.capacity
              and int(hdr[ITEMSIZE]) == np.dtype(spec.dtype).itemsize)
        del hdr
        if not ok:
            shm.close()
            raise UsageError(f"shared memory {spec.name!r} is not a hand-off ring of "
                             f"{spec.capacity} x {np.dtype(spec.dtype).itemsize}-byte records")
        return cls(shm, spec.dtype, spec.capacity, owner=False)

    @property
    def spec(self) -> RingSpec:
        return RingSpec(self._shm.name, self.dtype, self.capacity)

    # -- producer ------------------------------------------------------------------------
    def push(self, record: np.ndarray | np.void | tuple) -> bool:
        """Copy one record into the ring; False (and one more drop counted) if it is full."""
        w = self._w
        if w - self._r_seen >= self.capacity:
            self._r_seen = int(self._hdr[R_IDX])  # refresh only when apparently full
            if w - self._r_seen >= self.capacity:
                self._dropped += 1
                self._hdr[DROPPED] = self._dropped
                return False
        self.records[w % self.capacity] = record
        self._w = w + 1
        self._hdr[W_IDX] = self._w  # publish after the record is in place
        return True

    def slot(self) -> int:
        """Index of the slot the next push would fill, or -1 if the ring is full.

        For building a record in place: write fields into ``records[i]``, then
        :meth:`commit`. A full ring counts the drop here.
        """
        w = self._w
        if w - self._r_seen >= self.capacity:
            self._r_seen = int(self._hdr[R_IDX])
            if w - self._r_seen >= self.capacity:
                self._dropped += 1
                self._hdr[DROPPED] = self._dropped
                return -1
        return w % self.capacity

    def commit(self) -> None:
        """Publish the record written into the slot returned by :meth:`slot`."""
        self._w += 1
        self._hdr[W_IDX] = self._w

    @property
    def pushed(self) -> int:
        """Records published so far (read from shared memory: valid on either side)."""
        return int(self._hdr[W_IDX])

    @property
    def dropped(self) -> int:
        """Records refused because the ring was full."""
        return int(self._hdr[DROPPED])

    def close_producer(self) -> None:
        """Tell the consumer no more records will come."""
        self._hdr[CLOSED] = 1

    @property
    def producer_closed(self) -> bool:
        return bool(self._hdr[CLOSED])

    # -- consumer ------------------------------------------------------------------------
    def beat(self) -> None:
        """Consumer: show that this side is alive (one store into the header)."""
        self._hdr[HEARTBEAT] = int(self._hdr[HEARTBEAT]) + 1

    @property
    def heartbeat(self) -> int:
        """The consumer's heartbeat count (readable on either side)."""
        return int(self._hdr[HEARTBEAT])

    @property
    def consumed(self) -> int:
        return int(self._hdr[R_IDX])

    @property
    def available(self) -> int:
        """Records pushed and not yet consumed."""
        return int(self._hdr[W_IDX]) - int(self._hdr[R_IDX])

    def read_block(self, max_records: int | None = None) -> np.ndarray:
        """Copy out up to ``max_records`` waiting records (oldest first) and release them.

        Returns a new array (possibly empty); the slots are free for the producer once
        this returns.
        """
        r = int(self._hdr[R_IDX])
        w = int(self._hdr[W_IDX])
        n = w - r
        if max_records is not None:
            n = min(n, int(max_records))
        if n <= 0:
            return np.empty(0, dtype=self.dtype)
        start = r % self.capacity
        first = min(n, self.capacity - start)
        if first == n:
            out = self.records[start:start + n].copy()
        else:
            out = np.concatenate((self.records[start:], self.records[: n - first]))
        self._hdr[R_IDX] = r + n  # release after the copy
        return out

    # -- lifetime ------------------------------------------------------------------------
    def close(self) -> None:
        """Detach this process's mapping (the numpy views go first)."""
        if self._shm is None:
            return
        self.records = np.empty(0, dtype=self.dtype)
        # Keep the counters readable after detaching.
        self._hdr = np.array(self._hdr, copy=True)
        self._shm.close()
        self._shm = None  # type: ignore[assignment]

    def unlink(self) -> None:
        """Remove the shared memory and detach (creator only; idempotent)."""
        if self.owner and self._shm is not None:
            try:
                self._shm.unlink()
            except FileNotFoundError:
                pass
            self.owner = False
        self.close()

    def __enter__(self) -> ShmRing:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.owner:
            self.unlink()
        else:
            self.close()
