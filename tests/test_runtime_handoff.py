"""The shared-memory hand-off ring and the recorder process that drains it."""

import os
import signal
import time

import numpy as np
import pytest

from hil.errors import RecordingError, UsageError
from hil.runtime.handoff import RingSpec, ShmRing
from hil.runtime.recorder import (
    STOP_PARENT_DIED,
    RawRecordWriter,
    RecorderProcess,
    read_raw_records,
)

DT = np.dtype([("tick", "<i8"), ("t_s", "<f8"), ("x_rad", "<f8"), ("ok", "?")])


def _rec(i):
    return (i, i * 1e-3, np.sin(i), i % 2 == 0)


@pytest.fixture
def ring():
    r = ShmRing.create(DT, 8)
    yield r
    r.unlink()


def test_push_until_full_then_drops_are_counted(ring):
    for i in range(8):
        assert ring.push(_rec(i))
    assert not ring.push(_rec(8))
    assert not ring.push(_rec(9))
    assert ring.dropped == 2 and ring.pushed == 8 and ring.available == 8
    out = ring.read_block()
    assert list(out["tick"]) == list(range(8))
    assert ring.available == 0
    # room again: pushes succeed and the drop count stays
    assert ring.push(_rec(10)) and ring.dropped == 2


def test_wraparound_keeps_order_and_values(ring):
    ticks = []
    for i in range(50):
        assert ring.push(_rec(i))
        if i % 3 == 2:  # consume in blocks of at most 2, so reads straddle the wrap
            ticks.extend(ring.read_block(max_records=2)["tick"])
            ticks.extend(ring.read_block(max_records=2)["tick"])
    while ring.available:
        ticks.extend(ring.read_block()["tick"])
    assert ticks == list(range(50))


def test_consumer_in_another_mapping_sees_the_records(ring):
    other = ShmRing.attach(ring.spec)
    try:
        ring.push(_rec(5))
        got = other.read_block()
        assert got["tick"][0] == 5 and got["x_rad"][0] == np.sin(5) and got["ok"][0] == False  # noqa: E712
        assert ring.available == 0  # the read index is shared
        ring.close_producer()
        assert other.producer_closed
    finally:
        other.close()


def test_slot_and_commit_build_a_record_in_place(ring):
    i = ring.slot()
    ring.records[i]["tick"] = 77
    ring.records[i]["x_rad"] = 1.5
    ring.commit()
    assert ring.read_block()[0]["tick"] == 77


def test_bad_rings_are_refused():
    with pytest.raises(UsageError, match="structured dtype"):
        ShmRing.create(np.float64, 8)
    with pytest.raises(UsageError, match="capacity must be >= 2"):
        ShmRing.create(DT, 1)
    with pytest.raises(UsageError, match="no hand-off ring named 'hil-ring-nope'"):
        ShmRing.attach(RingSpec("hil-ring-nope", DT, 8))


def test_unlink_removes_the_shared_memory():
    r = ShmRing.create(DT, 4)
    spec = r.spec
    r.push(_rec(1))
    r.unlink()
    assert r.pushed == 1  # counters stay readable
    with pytest.raises(UsageError):
        ShmRing.attach(spec)


@pytest.mark.timeout(60)
def test_recorder_process_writes_every_record_then_the_stop_reason(tmp_path):
    path = tmp_path / "run.raw"
    with ShmRing.create(DT, 256) as ring:
        rec = RecorderProcess(ring, RawRecordWriter(path), poll_s=0.001).start()
        assert rec.alive and rec.pid != os.getpid()
        n = 5000
        pushed = 0
        for i in range(n):
            while not ring.push(_rec(i)):  # a producer that may wait (not the loop's way)
                time.sleep(0.0005)
            pushed += 1
        report = rec.close("force_limit", {"rmse_position_rad": np.float64(0.01)})
    assert report.error is None and report.exitcode == 0
    assert report.records_written == n
    records, stop = read_raw_records(path)
    assert len(records) == n
    assert np.array_equal(records["tick"], np.arange(n))
    assert np.array_equal(records["x_rad"], np.sin(np.arange(n)))
    assert stop["stop_reason"] == "force_limit"
    assert stop["summary"]["rmse_position_rad"] == 0.01
    assert stop["summary"]["records_written"] == n and stop["n_records"] == n


@pytest.mark.timeout(60)
def test_a_stalled_consumer_costs_drops_not_blocking(tmp_path):
    path = tmp_path / "run.raw"
    with ShmRing.create(DT, 64) as ring:
        rec = RecorderProcess(ring, RawRecordWriter(path), poll_s=0.001).start()
        os.kill(rec.pid, signal.SIGSTOP)  # our own child: freeze it
        try:
            t0 = time.perf_counter()
            ok = sum(ring.push(_rec(i)) for i in range(1000))
            push_time = time.perf_counter() - t0
        finally:
            os.kill(rec.pid, signal.SIGCONT)
        assert ok == 64 and ring.dropped == 936
        assert push_time < 5.0  # returned without waiting for the consumer (loose bound)
        report = rec.close("completed", {})
    assert report.records_written == 64 and report.dropped == 936
    records, stop = read_raw_records(path)
    assert list(records["tick"]) == list(range(64))
    assert stop["summary"]["dropped"] == 936


@pytest.mark.timeout(60)
def test_writer_that_cannot_open_fails_at_start(tmp_path):
    path = tmp_path / "exists.raw"
    path.write_bytes(b"")
    with pytest.raises(RecordingError, match="already exists"):
        RawRecordWriter(path)
    w = RawRecordWriter(tmp_path / "missing-dir" / "x.raw")
    with ShmRing.create(DT, 8) as ring:
        with pytest.raises(RecordingError, match="recorder could not start: RecordingError: "
                                                 ".*missing-dir/x.raw: cannot create"):
            RecorderProcess(ring, w).start()


@pytest.mark.timeout(60)
def test_killed_recorder_is_reported_and_the_loop_side_survives(tmp_path):
    with ShmRing.create(DT, 16) as ring:
        rec = RecorderProcess(ring, RawRecordWriter(tmp_path / "r.raw")).start()
        rec._proc.kill()
        rec._proc.wait(10)
        for i in range(100):
            ring.push(_rec(i))
        report = rec.close("completed", {})
    assert report.error is not None and "killed by SIGKILL before closing" in report.error
    assert report.dropped == 84


@pytest.mark.timeout(60)
def test_recorder_closes_the_file_when_the_control_process_dies(tmp_path):
    # The control process is a child of the test here, so it can be SIGKILLed.
    import multiprocessing as mp

    path = tmp_path / "orphan.raw"
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_control_process, args=(str(path), q))
    p.start()
    n = q.get(timeout=50)
    os.kill(p.pid, signal.SIGKILL)
    p.join(10)
    stop_file = path.with_name(path.name + ".stop.json")
    deadline = time.monotonic() + 30
    while not stop_file.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    records, stop = read_raw_records(path)
    assert stop is not None and stop["stop_reason"] == STOP_PARENT_DIED
    assert len(records) == n


def _control_process(path, q):
    ring = ShmRing.create(DT, 1024)
    rec = RecorderProcess(ring, RawRecordWriter(path), poll_s=0.001).start()
    for i in range(300):
        ring.push(_rec(i))
    q.put(300)
    time.sleep(60)  # killed here
    rec.close("never", {})
