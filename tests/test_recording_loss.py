"""Every stop states what was kept: a recorder that dies, stops or meets a full disk.

The run ends through the normal exit (zero torque, DISABLE: the amplifier is torque
free), the tool exits non-zero and says how many samples of those run are in the file.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest
from _runtime_helpers import NO_RT, RATE, in_process_amp, position_controller, supervisor

from hil.recording import read_recording
from hil.runtime.clock import FakeClock
from hil.runtime.recorder import RawRecordWriter, read_raw_records
from hil.runtime.run import BenchRun, mcap_recorder

ROOT = Path(__file__).resolve().parent.parent
# --watchdog-ms 1000 on the virtual link: what these tests check is the recorder, and the
# in-process amplifier's 5 ms watchdog trips when this busy machine preempts the loop
# (a 176 ms stall was seen during a full test run)
HIL = Path(sys.executable).parent / "hil"   # the console script: its path is not the cwd


class FullDiskWriter(RawRecordWriter):
    """A raw writer whose disk fills after ``ok_blocks`` blocks (ENOSPC, as os.write)."""

    def __init__(self, path, ok_blocks: int) -> None:
        super().__init__(path)
        self.ok_blocks = ok_blocks

    def write_block(self, records) -> None:
        if self.ok_blocks <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.ok_blocks -= 1
        super().write_block(records)


def _state(pid: int) -> str:
    """The process state letter of /proc/PID/stat (Z: dead, not reaped; T: stopped)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return "gone"


def _wait_state(pid: int, states: str, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while _state(pid) not in states:
        assert time.monotonic() < deadline, f"recorder {pid} never reached {states}"
        time.sleep(0.002)


def _wait_reapable(pid: int, timeout_s: float = 10.0) -> None:
    """Until the killed child can be reaped (WNOWAIT: it stays for the recorder's own waitpid).
    /proc's Z comes earlier: the leader is a zombie while its other threads still exit, and
    waitpid does not return until the whole thread group has gone (seen: one or two
    health checks later under load)."""
    deadline = time.monotonic() + timeout_s
    while os.waitid(os.P_PID, pid, os.WEXITED | os.WNOWAIT | os.WNOHANG) is None:
        assert time.monotonic() < deadline, f"recorder {pid} never became reapable"
        time.sleep(0.002)


def _run_with(tmp_path, writer, action_at_tick: int, action, seconds: float = 3.0):
    """A BenchRun on the in-process amplifier; ``action(run, tick)`` runs inside every
    tick from ``action_at_tick`` on."""
    ctrl = position_controller()
    step = ctrl.step
    count = {"n": 0}
    with in_process_amp("sponges") as sim:
        drv = sim.driver()
        run = BenchRun(drv, ctrl, rate_hz=RATE, duration_s=seconds, supervisor=supervisor(),
                       recorder=writer, scheduler_cfg=NO_RT, clock=FakeClock())

        def stepped(x):
            if count["n"] >= action_at_tick:
                action(run, count["n"] - action_at_tick)
            count["n"] += 1
            return step(x)

        ctrl.step = stepped
        res = run.run()
        assert sim.amp.torque_free  # the motor is off, however the recorder was lost
    return res


@pytest.mark.timeout(120)
def test_recorder_killed_ends_the_run_torque_free(tmp_path):
    path = tmp_path / "run.raw"

    def kill(run, k):
        if k:
            return
        pid = run._rec_proc.pid
        os.kill(pid, signal.SIGKILL)   # the test's own grandchild, by pid
        _wait_reapable(pid)

    res = _run_with(tmp_path, RawRecordWriter(path), 1000, kill)
    assert res.stop_reason == "recorder_lost", res.stop_detail
    assert "recorder process killed by SIGKILL" in res.stop_detail
    # the health check runs every 20 ms (40 ticks at 2 kHz): the loop stops within that
    assert 1000 <= res.n_ticks <= 1000 + 41, res.n_ticks
    assert "killed by SIGKILL" in res.recorder.error
    records, stop = read_raw_records(path)
    assert stop is None and len(records) <= res.n_ticks   # what was on disk stays readable


@pytest.mark.timeout(120)
def test_recorder_stopped_is_detected_by_its_heartbeat(tmp_path):
    path = tmp_path / "run.raw"
    seen = {}

    def stop(run, k):
        if k == 0:
            pid = seen["pid"] = run._rec_proc.pid
            os.kill(pid, signal.SIGSTOP)
            _wait_state(pid, "T")
            seen["t_stop"] = time.monotonic()
        seen["t_last"] = time.monotonic()
        # slow ticks (the lockstep loop would otherwise outrun the 1.5 s in a blink),
        # each well inside the amplifier's watchdog
        time.sleep(0.005)

    t0 = time.monotonic()
    res = _run_with(tmp_path, RawRecordWriter(path), 600, stop)
    took_s = time.monotonic() - t0
    assert res.stop_reason == "recorder_lost", res.stop_detail
    assert re.search(r"recorder process made no progress for \d+\.\d s \(stopped or starved; "
                     r"limit 1\.5 s\)", res.stop_detail), res.stop_detail
    # detected at the first health check (every 40 ticks of >= 5 ms) after 1.5 s
    stalled_s = seen["t_last"] - seen["t_stop"]
    assert 1.5 - 0.05 <= stalled_s <= 1.5 + 0.3 + 0.5, stalled_s
    # a stalled recorder is killed at once, not waited for (close_stall_s = 10 s)
    assert res.recorder.error.endswith("; killed") and res.recorder.exitcode == -signal.SIGKILL
    assert took_s < 9.0, took_s
    assert _state(seen["pid"]) in ("gone", "Z")


@pytest.mark.timeout(120)
def test_full_disk_at_the_writer_stops_the_run(tmp_path):
    path = tmp_path / "run.raw"
    res = _run_with(tmp_path, FullDiskWriter(path, ok_blocks=2), 10 ** 9, lambda run, k: None)
    assert res.stop_reason == "recorder_lost", res.stop_detail
    assert "recorder failed: OSError: [Errno 28] No space left on device" in res.stop_detail
    assert res.n_ticks < 6000
    assert res.recorder.error.startswith("OSError: [Errno 28] No space left on device")
    records, _ = read_raw_records(path)
    assert 0 < len(records) == res.recorder.records_written < res.n_ticks


# -- the same through `hil capture`, in separate processes --------------------------------

def _recorder_of(pid: int) -> int:
    """The recorder child of process ``pid`` (the resource tracker is a child too)."""
    text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    found = [int(c) for c in text.split()
             if b"_child_main" in Path(f"/proc/{c}/cmdline").read_bytes()]
    assert len(found) == 1, text
    return found[0]


def _hil(*args, cwd=None) -> subprocess.Popen:
    if not HIL.exists():
        pytest.skip(f"no console script at {HIL}")
    return subprocess.Popen([str(HIL), *map(str, args)], cwd=cwd or ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _samples(path: Path) -> int:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_recording(path).n_samples


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_capture_with_its_recorder_killed_says_what_was_kept(tmp_path):
    out = tmp_path / "demo.mcap"
    proc = _hil("capture", "position", "--link", "virtual", "--sample", "balloons",
                "--watchdog-ms", 1000, "--rate-hz", 1000, "--duration-s", 20, "-o", out)
    try:
        deadline = time.monotonic() + 180
        while not (out.exists() and _samples(out) >= 500):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.1)
        os.kill(_recorder_of(proc.pid), signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, (stdout, stderr)
    m = re.search(r"captured (\d+) samples, (\d+) of them recorded in .*demo\.mcap "
                  r"\(stop: recorder_lost\)", stdout)
    assert m, stdout
    run, kept = int(m[1]), int(m[2])
    assert kept == _samples(out) and 500 <= kept <= run < 20_000
    assert "recorder process killed by SIGKILL" in stdout


@pytest.fixture
def tiny_fs(tmp_path):
    """A 64 KiB tmpfs (needs root); skipped where mounting is not allowed."""
    d = tmp_path / "tiny"
    d.mkdir()
    mount = shutil.which("mount")
    if os.geteuid() != 0 or mount is None or subprocess.run(
            [mount, "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(d)],
            capture_output=True).returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (not root?)")
    yield d
    subprocess.run(["umount", str(d)], check=False)


@pytest.mark.slow
@pytest.mark.timeout(240)
@pytest.mark.parametrize("link", ["sim-direct", "virtual"])
def test_capture_onto_a_full_disk(tiny_fs, link):
    out = tiny_fs / "demo.mcap"
    wd = ["--watchdog-ms", 1000] if link == "virtual" else []
    proc = _hil("capture", "position", "--link", link, "--sample", "balloons", *wd,
                "--rate-hz", 1000, "--duration-s", 60, "-o", out)
    stdout, stderr = proc.communicate(timeout=200)
    assert proc.returncode == 1, (stdout, stderr)
    assert "Traceback" not in stderr, stderr
    m = re.search(r"captured (\d+) samples, (\d+) of them recorded in .*demo\.mcap "
                  r"\(stop: recorder_lost\)", stdout)
    assert m, stdout
    run, kept = int(m[1]), int(m[2])
    assert kept == (_samples(out) if out.exists() and out.stat().st_size else 0)
    assert kept <= run < 60_000
    assert "No space left on device" in stdout


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_recorder_does_not_import_from_the_current_directory(tmp_path):
    marker = tmp_path / "struct-ran"
    (tmp_path / "struct.py").write_text(
        f"open({str(marker)!r}, 'w').write('ran')\nraise SystemExit('struct.py ran')\n")
    out = tmp_path / "demo.mcap"
    proc = _hil("capture", "position", "--link", "virtual", "--sample", "balloons",
                "--watchdog-ms", 1000, "--rate-hz", 1000, "--duration-s", 0.5, "-o", out, cwd=tmp_path)
    stdout, stderr = proc.communicate(timeout=200)
    assert proc.returncode == 0, (stdout, stderr)
    assert not marker.exists()
    assert _samples(out) == 500


@pytest.mark.timeout(60)
def test_mcap_recorder_refuses_a_symlink_and_force_replaces_only_the_link(tmp_path):
    target = tmp_path / "precious.txt"
    target.write_text("keep me")
    link = tmp_path / "run.mcap"
    link.symlink_to(target)
    with in_process_amp("sponges") as sim:
        drv = sim.driver()
        run = BenchRun(drv, position_controller(), rate_hz=RATE, duration_s=0.05,
                       supervisor=supervisor(), scheduler_cfg=NO_RT, clock=FakeClock(),
                       recorder=mcap_recorder(str(link), force=True))
        res = run.run()
    assert res.completed and res.recorder.error is None
    assert target.read_text() == "keep me"          # the link's target is untouched
    assert not link.is_symlink() and _samples(link) == 100
