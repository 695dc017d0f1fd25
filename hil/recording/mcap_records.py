"""MCAP records of an untrusted file, read with bounds, telling truncated from corrupt.

mcap's own StreamReader trusts the file: a chunk's declared uncompressed size is
allocated as given (a 64 KB zstd bomb ran past 2 GB), lz4 decompresses without a limit,
and a CRC mismatch inside a complete chunk looks the same as a file cut short. Here:

- every record's length must fit in what is left of the file, else the file is
  **truncated** (its writer was killed mid-record: everything before it is kept);
- a record that is all there but does not parse, a chunk whose data does not
  decompress to its declared size or fails its CRC, and a data section that fails the
  Data End CRC are **corrupt** (:class:`CorruptRecordingError`);
- a chunk may declare at most ``MAX_CHUNK_BYTES`` uncompressed, and all chunks together
  at most ``MAX_TOTAL_BYTES_FLOOR + MAX_RATIO * file size``; decompression is streamed
  and stops one byte past the declared size, so memory stays bounded whatever the file
  says.

:func:`iter_records` yields the records (chunk contents in place of chunks) and returns,
as the generator's value, True when the file ended with a footer and False when it was
truncated.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from hil.errors import RecordingError

MAGIC = b"\x89MCAP0\r\n"
# Our writer ends a chunk at every 0.2 s flush (4 MiB backstop): 64 MiB is far above it.
MAX_CHUNK_BYTES = 64 * 2**20
MAX_TOTAL_BYTES_FLOOR = 64 * 2**20
MAX_RATIO = 100          # our JSON chunks compress 5-20x; a bomb does 1000x and more
MAX_FILE_BYTES = 8 * 2**30

_READERS: dict[int, Any] = {
    Opcode.ATTACHMENT: Attachment, Opcode.ATTACHMENT_INDEX: AttachmentIndex,
    Opcode.CHANNEL: Channel, Opcode.CHUNK: Chunk, Opcode.CHUNK_INDEX: ChunkIndex,
    Opcode.DATA_END: DataEnd, Opcode.FOOTER: Footer, Opcode.HEADER: Header,
    Opcode.MESSAGE_INDEX: MessageIndex, Opcode.METADATA: Metadata,
    Opcode.METADATA_INDEX: MetadataIndex, Opcode.SCHEMA: Schema,
    Opcode.STATISTICS: Statistics, Opcode.SUMMARY_OFFSET: SummaryOffset,
}
# records a chunk may hold
_IN_CHUNK = (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE)


class CorruptRecordingError(RecordingError):
    """The file is all there but damaged (bad CRC, undecodable chunk, broken record)."""


class NotMcapError(RecordingError):
    """The file does not start with the MCAP magic bytes."""


def _parse(opcode: int, body: bytes) -> Any:
    """One record from its complete body; None for unknown opcodes (skipped, as MCAP asks)."""
    if opcode == Opcode.MESSAGE:
        return Message.read(ReadDataStream(io.BytesIO(body)), len(body))
    cls = _READERS.get(opcode)
    if cls is None:
        return None
    return cls.read(ReadDataStream(io.BytesIO(body)))


def _decompress(chunk: Chunk, limit: int) -> bytes:
    size = chunk.uncompressed_size
    if size > limit:
        raise ValueError(f"a chunk declares {size} bytes uncompressed, above the reader's "
                         f"limit of {limit} (a decompression bomb?)")
    try:
        data = _inflate(chunk, size)
    except ValueError:
        raise
    except Exception as exc:  # zstandard.ZstdError, lz4's RuntimeError: a damaged chunk
        raise ValueError(f"a chunk does not decompress: {type(exc).__name__}: {exc}") from None
    if len(data) != size:
        got = f"more than {size}" if len(data) > size else str(len(data))
        raise ValueError(f"a chunk decompresses to {got} bytes, its header says {size}")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("a chunk fails its CRC (damaged data)")
    return data


def _inflate(chunk: Chunk, size: int) -> bytes:
    """The chunk's data, decompressed to at most ``size + 1`` bytes."""
    if chunk.compression == "":
        data = bytes(chunk.data)
    elif chunk.compression == "zstd":
        import zstandard

        reader = zstandard.ZstdDecompressor().stream_reader(
            io.BytesIO(chunk.data), read_across_frames=True)
        parts, got = [], 0
        while got <= size:
            part = reader.read(min(1 << 20, size + 1 - got))
            if not part:
                break
            parts.append(part)
            got += len(part)
        data = b"".join(parts)
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=size + 1)
    else:
        raise ValueError(f"unknown chunk compression {chunk.compression!r}")
    return data


def _chunk_records(data: bytes) -> Iterator[Any]:
    pos, end = 0, len(data)
    while pos < end:
        if end - pos < 9:
            raise ValueError("a chunk ends inside a record header")
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if length > end - pos - 9:
            raise ValueError("a record inside a chunk is longer than the chunk")
        body = data[pos + 9:pos + 9 + length]
        pos += 9 + length
        if opcode in _IN_CHUNK:
            yield _parse(opcode, body)


def iter_records(path: Path):
    """Yield the records of ``path``; the generator returns True (footer reached) or False
    (truncated). Raises NotMcapError, CorruptRecordingError, RecordingError."""
    size = os.path.getsize(path)
    if size > MAX_FILE_BYTES:
        raise RecordingError(f"{path}: {size} bytes, above the reader's limit of "
                             f"{MAX_FILE_BYTES} (not a recording of ours)")
    budget = MAX_TOTAL_BYTES_FLOOR + MAX_RATIO * size
    with path.open("rb") as fh:
        head = fh.read(len(MAGIC))
        if head != MAGIC[:len(head)] or not head:
            raise NotMcapError(f"{path}: not an MCAP file (bad magic bytes)")
        if len(head) < len(MAGIC):
            return False
        crc = zlib.crc32(head)
        pos = len(MAGIC)
        while True:
            hdr = fh.read(9)
            if len(hdr) < 9:
                return False                   # cut inside a record header
            opcode = hdr[0]
            (length,) = struct.unpack_from("<Q", hdr, 1)
            if length > size - pos - 9:
                return False                   # the record runs past the end of the file
            body = fh.read(length)
            offset = pos
            pos += 9 + length
            try:
                rec = _parse(opcode, body)
                if isinstance(rec, DataEnd) and rec.data_section_crc and \
                        rec.data_section_crc != crc:
                    raise ValueError("the data section fails its CRC (damaged data)")
                if isinstance(rec, Chunk):
                    limit = min(MAX_CHUNK_BYTES, budget)
                    data = _decompress(rec, limit)
                    budget -= len(data)
                    yield from _chunk_records(data)
                    rec = None
            except (ValueError, struct.error, UnicodeDecodeError, OverflowError,
                    MemoryError) as exc:
                raise CorruptRecordingError(
                    f"{path}: corrupt recording: record at byte {offset} "
                    f"(opcode 0x{opcode:02x}): {exc}") from None
            except Exception as exc:
                if type(exc).__module__.startswith(("zstandard", "lz4", "mcap")):
                    raise CorruptRecordingError(
                        f"{path}: corrupt recording: record at byte {offset} "
                        f"(opcode 0x{opcode:02x}): {type(exc).__name__}: {exc}") from None
                raise
            crc = zlib.crc32(hdr, crc)
            crc = zlib.crc32(body, crc)
            if rec is not None:
                yield rec
            if isinstance(rec, Footer):
                tail = fh.read(len(MAGIC))
                if tail != MAGIC:
                    return False if len(tail) < len(MAGIC) else _bad_tail(path)
                return True


def _bad_tail(path: Path) -> bool:
    raise CorruptRecordingError(f"{path}: corrupt recording: no MCAP magic after the footer")
