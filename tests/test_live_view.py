"""``--live``: a real WebSocket client (websockets, Foxglove's protocol) subscribes to the
live view of a capture and gets the file's channels, schemas and bytes at their rates."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from _foxglove_client import collect
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent
SCHED = ROOT / "tests" / "data" / "scheduler-lenient.toml"
SAFETY = ROOT / "tests" / "data" / "safety-lenient-link.toml"
TOPICS = {"/hil/meta", "/hil/samples", "/hil/plot", "/hil/stop"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def file_messages(path: Path) -> tuple[dict, dict]:
    """(topic -> schema bytes, topic -> [(log_time, bytes)]) of an MCAP file."""
    with path.open("rb") as fh:
        r = make_reader(fh)
        summ = r.get_summary()
        schemas = {c.topic: summ.schemas[c.schema_id].data for c in summ.channels.values()}
        msgs: dict[str, list] = {}
        for _, ch, m in r.iter_messages():
            msgs.setdefault(ch.topic, []).append((m.log_time, m.data))
    return schemas, msgs


def run_live(tmp_path, argv: list, seconds: float):
    """Run ``hil capture ... --live`` in its own process and collect its live view."""
    port = free_port()
    out = tmp_path / "live.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.main", "capture", "position", "--sample", "balloons",
         "--duration-s", str(seconds), *map(str, argv), "--live", "--live-port", str(port),
         "-o", out], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        try:
            got = collect(f"ws://127.0.0.1:{port}", connect_timeout_s=120, timeout_s=120)
        except OSError:
            proc.kill()
            raise AssertionError("no live view: " + proc.communicate(timeout=30)[1]) from None
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stderr
    assert f"live view: ws://127.0.0.1:{port}" in stderr
    return got, out


def check_same_as_file(got, out: Path, n_samples: int) -> None:
    schemas, msgs = file_messages(out)
    # the same channels and schemas as the file
    assert set(got.channels) == TOPICS == set(schemas)
    for topic, ch in got.channels.items():
        assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
        assert json.loads(ch["schema"]) == json.loads(schemas[topic]), topic
    # every message from the moment the client subscribed: a gapless tail of the file's,
    # byte for byte, with the same log times
    for topic in ("/hil/samples", "/hil/plot"):
        live = [(lt, p) for _, lt, p in got.messages[topic]]
        # the client connects while the job starts up: most of the run, not all of it
        assert len(live) > 0.3 * len(msgs[topic]), (topic, len(live), len(msgs[topic]))
        assert live == msgs[topic][-len(live):], topic
    assert got.json("/hil/meta")[0] == json.loads(msgs["/hil/meta"][0][1])
    (stop,) = got.json("/hil/stop")
    assert stop["stop_reason"] == "completed" and stop["n_samples"] == n_samples


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_live_view_of_a_10khz_capture(tmp_path):
    """10 kHz on the in-process simulated bench paced to the wall clock (no CAN link
    carries 10 kHz: 'hil bus-budget'); the writer, and so the server, run beside it."""
    got, out = run_live(tmp_path, ["--rate-hz", "10000", "--pace"], 5)
    check_same_as_file(got, out, 50000)
    # rates, by the samples' own clock (exact by construction) and by the client's wall
    # clock: /hil/plot 1000 Hz (every 10th sample at 10 kHz), /hil/samples 20 Hz of
    # 500-sample blocks plus a short block at each 0.2 s flush (<= 25 Hz), /hil/meta 1 Hz
    assert got.log_rate_hz("/hil/plot") == pytest.approx(1000.0, rel=1e-3)
    assert 19.5 <= got.log_rate_hz("/hil/samples") <= 26.0
    wall = {t: got.wall_rate_hz(t) for t in ("/hil/plot", "/hil/samples", "/hil/meta")}
    print("wall-clock rates seen by the client:", wall)
    # measured 988-1032 Hz, 19.6-20.4 Hz and 0.99-1.00 Hz; the lower bounds leave room
    # for a loaded CI machine on which the paced simulation falls behind the wall clock
    assert 400 <= wall["/hil/plot"] <= 1400, wall
    assert 8 <= wall["/hil/samples"] <= 40, wall
    assert 0.4 <= wall["/hil/meta"] <= 1.6, wall


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_live_view_from_the_recorder_process_of_a_link_run(tmp_path):
    got, out = run_live(tmp_path, ["--link", "virtual", "--rate-hz", "2000", "--scheduler",
                                   SCHED, "--safety", SAFETY, "--watchdog-ms", "500"], 3)
    check_same_as_file(got, out, 6000)
    # 2 kHz: /hil/plot every 2nd sample (1000 Hz), /hil/samples 100-sample blocks (20 Hz)
    assert got.log_rate_hz("/hil/plot") == pytest.approx(1000.0, rel=1e-3)
    wall = {t: got.wall_rate_hz(t) for t in ("/hil/plot", "/hil/samples")}
    print("wall-clock rates seen by the client:", wall)
    assert 600 <= wall["/hil/plot"] <= 1400, wall
    assert 12 <= wall["/hil/samples"] <= 40, wall
