"""SIGKILL a real writer process mid-recording; the file must read back with <= 0.5 s lost."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from _recording_helpers import make_samples

from hil.errors import RecordingError
from hil.recording import TruncatedRecordingWarning, read_recording

ROOT = Path(__file__).resolve().parent.parent

# The child writes 20-sample blocks of a 2 kHz recording, reports how many samples it
# has handed to the writer, then waits for "go" before the next block: when the parent
# kills it, exactly `handed` samples had reached the writer.
CHILD = textwrap.dedent("""
    import sys
    sys.path[:0] = [{root!r}, {tests!r}]
    from _recording_helpers import CHANNELS, make_samples
    from hil.recording import RunWriter, infer_units
    a = make_samples(20000, rate_hz=2000.0)
    w = RunWriter(sys.argv[1], kind="demonstration", channels=CHANNELS,
                  units=infer_units(CHANNELS),
                  metadata={{"rate_hz": 2000.0, "mode": "force", "sample": "A"}},
                  flush_interval_s=float(sys.argv[2]))
    for k in range(0, len(a), 20):
        w.write_block(a[k:k + 20])
        print(w.n_samples, flush=True)
        if sys.stdin.readline().strip() != "go":
            break
    w.close("completed", {{}})
""")


def _run_and_kill(path: Path, kill_after: int, flush_interval_s: float) -> int:
    code = CHILD.format(root=str(ROOT), tests=str(ROOT / "tests"))
    proc = subprocess.Popen([sys.executable, "-c", code, str(path), str(flush_interval_s)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    handed = 0
    try:
        while handed < kill_after:
            line = proc.stdout.readline()
            assert line, "writer process died early"
            handed = int(line)
            if handed < kill_after:
                proc.stdin.write("go\n")
                proc.stdin.flush()
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=10) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return handed


@pytest.mark.timeout(60)
@pytest.mark.parametrize("kill_after", [2000, 3340, 5980])
def test_sigkill_loses_at_most_half_a_second(tmp_path, kill_after):
    path = tmp_path / "killed.mcap"
    handed = _run_and_kill(path, kill_after, flush_interval_s=0.2)
    with pytest.warns(TruncatedRecordingWarning, match="truncated recording"):
        rec = read_recording(path)
    assert rec.truncated and rec.stop_reason is None
    lost_s = (handed - rec.n_samples) / rec.rate_hz
    assert 0.0 <= lost_s <= 0.2 + 1e-9, f"lost {lost_s:.3f} s of {handed / 2000:.3f} s"
    # what was recovered is exactly the first samples, bit for bit
    expected = make_samples(20000, rate_hz=2000.0)[: rec.n_samples]
    for name in expected.dtype.names:
        assert np.array_equal(rec.samples[name], expected[name]), name
    assert rec.metadata["mode"] == "force" and rec.kind == "demonstration"
    with pytest.raises(RecordingError,
                       match=r"killed.mcap: truncated recording .* capture it again"):
        read_recording(path, allow_truncated=False)


@pytest.mark.timeout(60)
def test_file_cut_mid_chunk_keeps_finished_chunks(tmp_path):
    """A torn last chunk (a kill during the write itself) is dropped, the rest kept."""
    path = tmp_path / "full.mcap"
    handed = _run_and_kill(path, 4000, flush_interval_s=0.2)
    data = path.read_bytes()
    for cut in (len(data) - 1, len(data) - 333, len(data) // 2):
        torn = tmp_path / f"torn{cut}.mcap"
        torn.write_bytes(data[:cut])
        with pytest.warns(TruncatedRecordingWarning):
            rec = read_recording(torn)
        assert 0 < rec.n_samples <= handed
        assert np.array_equal(rec.samples["tick"], np.arange(rec.n_samples))
