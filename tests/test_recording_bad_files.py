"""read_recording on files that are not ours: one clear RecordingError each."""

from __future__ import annotations

import json

import pytest
from _recording_helpers import CHANNELS, make_samples
from mcap.writer import Writer

from hil.errors import RecordingError
from hil.recording import RunWriter, infer_units, read_recording


def test_not_mcap(tmp_path):
    p = tmp_path / "demo.csv"
    p.write_text("t_s,x_rad\n0,0\n")
    with pytest.raises(RecordingError, match=r"demo.csv: not an MCAP file \(bad magic bytes\)"):
        read_recording(p)


def test_empty_missing_and_directory(tmp_path):
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(RecordingError, match=r"empty.mcap: is empty \(0 bytes\)"):
        read_recording(tmp_path / "empty.mcap")
    with pytest.raises(RecordingError, match=r"nope.mcap: no such file"):
        read_recording(tmp_path / "nope.mcap")
    with pytest.raises(RecordingError, match="is a directory"):
        read_recording(tmp_path)


def test_foreign_mcap(tmp_path):
    p = tmp_path / "foxglove.mcap"
    with p.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="some-other-tool 2.0")
        sid = w.register_schema("Pose", "jsonschema", json.dumps({"type": "object"}).encode())
        cid = w.register_channel("/robot/pose", "json", sid)
        w.add_message(cid, 1, b'{"x": 1}', 1)
        w.finish()
    with pytest.raises(RecordingError, match=(
            r"foxglove.mcap: an MCAP file, but not a hil recording \(no /hil/meta message; "
            r"written by 'some-other-tool 2.0'; topics: /robot/pose\)")):
        read_recording(p)


def test_truncated_inside_the_header(tmp_path):
    good = tmp_path / "good.mcap"
    w = RunWriter(good, kind="run", metadata={"rate_hz": 1000.0}, channels=CHANNELS,
                  units=infer_units(CHANNELS))
    w.write_block(make_samples(500))
    w.close("completed", {})
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(good.read_bytes()[:30])   # magic + part of the header record
    with pytest.raises(RecordingError, match=r"cut.mcap: truncated before any data was written"):
        read_recording(cut)


def test_other_format_version(tmp_path):
    p = tmp_path / "future.mcap"
    w = RunWriter(p, kind="run", metadata={"rate_hz": 1000.0}, channels=CHANNELS,
                  units=infer_units(CHANNELS))
    w.full_metadata = lambda: {**RunWriter.full_metadata(w), "format": "hil-recording/9"}
    w.write_block(make_samples(5))
    w.close("completed", {})
    with pytest.raises(RecordingError, match=r"format 'hil-recording/9' is not 'hil-recording/1'"):
        read_recording(p)
