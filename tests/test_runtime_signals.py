"""SIGTERM to a process in the middle of a run: the normal exit, not a kill with torque."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from hil.runtime.recorder import read_raw_records

_CHILD = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from _runtime_helpers import RATE, in_process_amp, position_controller, supervisor
    from hil.runtime.config import LoopConfig, RealtimeConfig, SchedulerConfig
    from hil.runtime.recorder import RawRecordWriter
    from hil.runtime.run import BenchRun

    # lateness does not end this run (a loaded VM stalls it for 100s of ms): the SIGTERM must
    # find the loop still running, its handler installed
    cfg = SchedulerConfig(scheduler=LoopConfig(rate_hz=RATE, max_consecutive_late_s=20.0),
                          realtime=RealtimeConfig(mode="off"))
    with in_process_amp("sponges") as sim:
        drv = sim.driver(telemetry_timeout_s=1.0)
        run = BenchRun(drv, position_controller(), rate_hz=RATE, duration_s=10.0,
                       supervisor=supervisor(), recorder=RawRecordWriter({path!r}),
                       scheduler_cfg=cfg)
        print("starting", flush=True)
        res = run.run()
        print(res.stop_reason, res.stop_detail, res.n_ticks, sim.amp.torque_free, drv.closed,
              flush=True)
""")


@pytest.mark.timeout(120)
def test_sigterm_ends_the_run_through_the_safe_exit(tmp_path):
    path = tmp_path / "term.raw"
    code = _CHILD.format(tests=str(Path(__file__).parent), path=str(path))
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        assert proc.stdout.readline().strip() == "starting"
        # hand-shake: the run is under way once its records reach the file (not a fixed sleep)
        deadline = time.monotonic() + 60.0
        n = 0
        while n < 200:
            assert proc.poll() is None and time.monotonic() < deadline, "the run never started"
            time.sleep(0.02)
            try:
                n = len(read_raw_records(path)[0]) if path.exists() else 0
            except Exception:
                n = 0  # header not written yet
        os.kill(proc.pid, signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0 and len(out.split()) >= 5, (proc.returncode, out, err)
    reason, detail, n_ticks, torque_free, closed = out.split()[:2] + out.split()[-3:]
    assert reason == "interrupted" and "SIGTERM" in out
    assert torque_free == "True" and closed == "True"
    assert 0 < int(n_ticks) < 20000
    records, stop = read_raw_records(path)
    assert len(records) == int(n_ticks) and stop["stop_reason"] == "interrupted"
