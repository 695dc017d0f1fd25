"""Recordings as untrusted input: bombs, bad metadata and blocks, bit flips.

Each is one RecordingError naming the problem (and `hil report` one line, exit 2), fast
and in bounded memory; a damaged file is "corrupt", never "truncated".
"""

from __future__ import annotations

import io
import struct
import time

import lz4.frame
import numpy as np
import pytest
import zstandard
from _recording_helpers import CHANNELS, GOOD_BLOCK, GOOD_CHANNELS, GOOD_META, make_samples, write_raw
from mcap.data_stream import RecordBuilder
from mcap.records import Chunk, DataEnd, Footer, Header

from hil.errors import RecordingError
from hil.recording import RunWriter, infer_units, read_recording
from hil.recording.mcap_records import MAGIC, MAX_CHUNK_BYTES, CorruptRecordingError
from tools.main import main


def _report_fails(capsys, path, match):
    t0 = time.monotonic()
    assert main(["report", str(path), "--no-figures"]) == 2
    took = time.monotonic() - t0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and match in err, err
    assert "Traceback" not in err
    return took


def test_a_good_raw_file_reads(tmp_path):
    rec = read_recording(write_raw(tmp_path / "ok.mcap", GOOD_META))
    assert rec.n_samples == 2 and rec.samples["tick"].tolist() == [0, 1]


BAD_META = [
    ({k: v for k, v in GOOD_META.items() if k != "channels"}, "'channels' (the list of recorded "
     "channels) is missing"),
    ({k: v for k, v in GOOD_META.items() if k != "rate_hz"}, "'rate_hz' (the loop rate) is "
     "missing"),
    ({**GOOD_META, "rate_hz": "fast"}, "'rate_hz' must be a number > 0 and <= 1e+06, got 'fast'"),
    ({**GOOD_META, "rate_hz": -5}, "'rate_hz' must be a number > 0"),
    ({**GOOD_META, "rate_hz": True}, "'rate_hz' must be a number > 0"),
    ({**GOOD_META, "rate_hz": 1e300}, "'rate_hz' must be a number > 0 and <= 1e+06"),
    ({**GOOD_META, "kind": "movie"}, "'kind' must be one of demonstration, run"),
    ({**GOOD_META, "channels": "t_s"}, "'channels' must be a list of 1 to 1024 channels"),
    ({**GOOD_META, "channels": []}, "'channels' must be a list of 1 to 1024 channels"),
    ({**GOOD_META, "channels": [None]}, "'channels[0]' must be an object"),
    ({**GOOD_META, "channels": [{"dtype": "<f8", "unit": "s"}]}, "'channels[0].name' must be a "
     "non-empty string, got None"),
    ({**GOOD_META, "channels": [{"name": 3, "dtype": "<f8", "unit": "s"}]},
     "'channels[0].name' must be a non-empty string, got 3"),
    ({**GOOD_META, "channels": [{"name": "t_s", "dtype": "<f8"}]}, "'channels[0].unit' must be"),
    ({**GOOD_META, "channels": [{"name": "t_s", "dtype": "O", "unit": "s"}]},
     "'channels[0].dtype' must be a scalar float, int, uint or bool numpy dtype, got 'O'"),
    ({**GOOD_META, "channels": [{"name": "t_s", "dtype": "<U8", "unit": "s"}]},
     "'channels[0].dtype' must be a scalar"),
    ({**GOOD_META, "channels": [{"name": "t_s", "dtype": "(1000000000,)f8", "unit": "s"}]},
     "'channels[0].dtype' must be a scalar"),
    ({**GOOD_META, "channels": [{"name": "t_s", "dtype": "nonsense", "unit": "s"}]},
     "'channels[0].dtype' must be a scalar"),
    ({**GOOD_META, "channels": [{"name": "t_s", "dtype": ["<f8"], "unit": "s"}]},
     "'channels[0].dtype' must be a non-empty string"),
    ({**GOOD_META, "channels": GOOD_CHANNELS + GOOD_CHANNELS[:1]},
     "'channels[2].name' must be unique, got 't_s'"),
    ([1, 2, 3], "the /hil/meta message is a list, not an object"),
]


@pytest.mark.parametrize(("meta", "match"), BAD_META, ids=range(len(BAD_META)))
def test_bad_metadata_is_one_clear_error(tmp_path, capsys, meta, match):
    p = write_raw(tmp_path / "bad.mcap", meta)
    with pytest.raises(RecordingError, match="bad metadata: ") as exc:
        read_recording(p)
    assert match in str(exc.value) and "\n" not in str(exc.value)
    _report_fails(capsys, p, match)


BAD_BLOCKS = [
    ([{"t_s": [0.0], "tick": [0]}], "'first_index' must be an integer >= 0, got None"),
    ([{**GOOD_BLOCK, "first_index": "0"}], "'first_index' must be an integer >= 0, got '0'"),
    ([{**GOOD_BLOCK, "first_index": -2}], "'first_index' must be an integer >= 0"),
    (["not a block"], "'first_index' must be an integer >= 0, got 'not a block'"),
    ([{"first_index": 0, "t_s": [0.0]}], "bad sample block at sample 0: no channel 'tick'"),
    ([{**GOOD_BLOCK, "tick": 7}], "channel 'tick' is a int, not a list"),
    ([{**GOOD_BLOCK, "tick": [0]}], "channel 'tick' has 1 samples, 't_s' has 2"),
    ([{**GOOD_BLOCK, "t_s": ["a", 0.1]}], "channel 't_s' must hold numbers (<f8)"),
    ([{**GOOD_BLOCK, "t_s": [True, 0.1]}], "channel 't_s' must hold numbers (<f8)"),
    ([{**GOOD_BLOCK, "tick": [0.5, 1]}], "channel 'tick' must hold integers that fit <i8"),
    ([{**GOOD_BLOCK, "tick": [0, 2**70]}], "channel 'tick' must hold integers that fit <i8"),
    ([{**GOOD_BLOCK, "tick": [None, 1]}], "channel 'tick' must hold integers"),
    ([GOOD_BLOCK, {**GOOD_BLOCK, "first_index": 5}], "samples 2..4 are missing from the middle"),
    ([GOOD_BLOCK, GOOD_BLOCK], "samples 0..1 are given twice in the recording"),
]


@pytest.mark.parametrize(("blocks", "match"), BAD_BLOCKS, ids=range(len(BAD_BLOCKS)))
def test_bad_blocks_are_one_clear_error(tmp_path, capsys, blocks, match):
    p = write_raw(tmp_path / "bad.mcap", GOOD_META, blocks)
    with pytest.raises(RecordingError) as exc:
        read_recording(p)
    assert match in str(exc.value) and "\n" not in str(exc.value), str(exc.value)
    _report_fails(capsys, p, match)


@pytest.mark.parametrize("stop", [["x"], {"stop_reason": 3}, {"stop_reason": "x", "summary": 1}])
def test_bad_stop_record(tmp_path, capsys, stop):
    p = write_raw(tmp_path / "bad.mcap", GOOD_META, stop=stop)
    _report_fails(capsys, p, "bad stop record: expected an object with a stop_reason string")


# -- decompression bombs ------------------------------------------------------------------

def _file_with_chunk(path, compression: str, data: bytes, declared: int, crc: int = 0):
    """magic, header, ONE chunk (any bytes, any declared size), data end, footer, magic."""
    b = RecordBuilder()
    Header(profile="", library="bomb").write(b)
    Chunk(compression=compression, data=data, message_start_time=0, message_end_time=0,
          uncompressed_crc=crc, uncompressed_size=declared).write(b)
    DataEnd(data_section_crc=0).write(b)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(b)
    path.write_bytes(MAGIC + b.end() + MAGIC)
    return path


def _zstd_zeros(n_bytes: int) -> bytes:
    out = io.BytesIO()
    with zstandard.ZstdCompressor(level=19).stream_writer(out, closefd=False) as w:
        block = bytes(1 << 20)
        for _ in range(n_bytes >> 20):
            w.write(block)
    return out.getvalue()


@pytest.fixture(scope="module")
def zstd_bomb():
    return _zstd_zeros(1 << 30)  # 1 GiB of zeros


@pytest.mark.timeout(60)
def test_zstd_bomb_declaring_its_size_is_refused_before_decompressing(tmp_path, capsys, zstd_bomb):
    assert len(zstd_bomb) < 64 * 1024   # measured 33 KB
    p = _file_with_chunk(tmp_path / "bomb.mcap", "zstd", zstd_bomb, declared=1 << 30)
    took = _report_fails(capsys, p, "a chunk declares 1073741824 bytes uncompressed, above "
                                    "the reader's limit")
    assert took < 10.0, took   # unbounded, an 8 KB bomb took 25 s; this one is 1 GiB


@pytest.mark.timeout(60)
def test_zstd_bomb_lying_about_its_size_stops_one_byte_past_it(tmp_path, capsys, zstd_bomb):
    p = _file_with_chunk(tmp_path / "bomb.mcap", "zstd", zstd_bomb, declared=1000)
    took = _report_fails(capsys, p, "corrupt recording: record at byte 29 (opcode 0x06)")
    assert took < 10.0, took   # unbounded, an 8 KB bomb took 25 s; this one is 1 GiB
    with pytest.raises(CorruptRecordingError, match="decompresses to more than 1000 bytes, "
                                                    "its header says 1000"):
        read_recording(p)


@pytest.mark.timeout(60)
def test_lz4_bomb(tmp_path, capsys):
    data = lz4.frame.compress(bytes(64 << 20))   # 64 MiB of zeros, 258 KB compressed
    p = _file_with_chunk(tmp_path / "bomb.mcap", "lz4", data, declared=4096)
    took = _report_fails(capsys, p, "corrupt recording")
    assert took < 10.0, took   # a hang guard: it inflates 64 MiB unbounded
    p2 = _file_with_chunk(tmp_path / "bomb2.mcap", "lz4", data, declared=MAX_CHUNK_BYTES + 1)
    _report_fails(capsys, p2, "above the reader's limit")


def test_a_huge_record_length_is_truncation_not_an_allocation(tmp_path):
    b = RecordBuilder()
    Header(profile="", library="x").write(b)
    raw = MAGIC + b.end() + bytes([0x06]) + struct.pack("<Q", 2**62) + b"tiny"
    (tmp_path / "long.mcap").write_bytes(raw)
    with pytest.raises(RecordingError, match="truncated before any data was written"):
        read_recording(tmp_path / "long.mcap")


# -- truncated or corrupt -----------------------------------------------------------------

def _good(tmp_path, compression="zstd"):
    p = tmp_path / f"good-{compression}.mcap"
    w = RunWriter(p, kind="run", metadata={"rate_hz": 1000.0}, channels=CHANNELS,
                  units=infer_units(CHANNELS), compression=compression, flush_interval_s=0.1)
    samples = make_samples(2000)
    for i in range(0, 2000, 100):     # 0.1 s per call: one chunk each (flush_interval_s)
        w.write_block(samples[i:i + 100])
    w.close("completed", {})
    return p


def _chunks(raw: bytes) -> list[tuple[int, int]]:
    """(offset, length) of every chunk record in an MCAP byte string."""
    out, pos = [], 8
    while pos + 9 <= len(raw):
        op = raw[pos]
        (n,) = struct.unpack_from("<Q", raw, pos + 1)
        if op == 0x06:
            out.append((pos, n))
        if op == 0x02:  # footer
            break
        pos += 9 + n
    return out


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_a_bit_flip_inside_a_chunk_is_corrupt_and_report_fails(tmp_path, capsys, compression):
    good = _good(tmp_path, compression)
    raw = bytearray(good.read_bytes())
    chunks = _chunks(bytes(raw))
    assert len(chunks) >= 3
    off, n = chunks[len(chunks) // 2]
    raw[off + 9 + n - 40] ^= 0x10            # inside the compressed data of a middle chunk
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(raw))
    with pytest.raises(CorruptRecordingError, match=rf"flipped.mcap: corrupt recording: "
                                                    rf"record at byte {off} \(opcode 0x06\)"):
        read_recording(bad)
    _report_fails(capsys, bad, "corrupt recording")


def test_cut_inside_a_chunk_is_truncated_and_keeps_the_chunks_before(tmp_path):
    good = _good(tmp_path)
    raw = good.read_bytes()
    chunks = _chunks(raw)
    off, n = chunks[len(chunks) // 2]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[:off + 9 + n // 2])
    with pytest.warns(UserWarning, match="truncated recording"):
        rec = read_recording(cut)
    assert rec.truncated and 0 < rec.n_samples < 2000
    assert np.array_equal(rec.samples["tick"], np.arange(rec.n_samples))
    full = read_recording(good)
    assert full.n_samples == 2000 and not full.truncated
