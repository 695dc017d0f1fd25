"""Real-time set-up: what is obtained, what is refused (and why), and that all is restored."""

import gc
import os
import shutil
import subprocess
import sys
import textwrap

import pytest

from hil.errors import UsageError
from hil.runtime.config import RealtimeConfig
from hil.runtime.realtime import RealtimeError, RealtimeSession


def _state():
    return (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority,
            os.sched_getaffinity(0), gc.isenabled(), gc.get_freeze_count())


def test_off_changes_nothing():
    before = _state()
    with RealtimeSession(RealtimeConfig(mode="off"), duration_s=1.0) as rep:
        assert _state() == before
    assert rep.mode == "off" and not rep.sched_fifo and rep.complete
    assert _state() == before


@pytest.mark.timeout(20)
def test_best_effort_takes_what_it_can_and_restores_everything():
    before = _state()
    last_cpu = max(os.sched_getaffinity(0))
    cfg = RealtimeConfig(mode="best_effort", priority=10, cpus=[last_cpu], lock_memory=True)
    with RealtimeSession(cfg, duration_s=0.5) as rep:
        # gc is always ours to freeze
        assert rep.gc_frozen and not gc.isenabled() and gc.get_freeze_count() > 0
        assert rep.affinity == (last_cpu,) and os.sched_getaffinity(0) == {last_cpu}
        if rep.sched_fifo:
            assert os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO
            assert os.sched_getparam(0).sched_priority == 10
        else:  # not privileged: the reason is reported, the run carries on
            assert any(f.startswith("SCHED_FIFO priority 10: EPERM") for f in rep.failures)
        text = rep.format()
        assert text.startswith("realtime (best_effort): ")
    assert _state() == before


def test_a_missing_cpu_is_reported_in_best_effort():
    cfg = RealtimeConfig(mode="best_effort", cpus=[4095], lock_memory=False, freeze_gc=False)
    before = _state()
    with RealtimeSession(cfg, duration_s=0.1) as rep:
        assert rep.affinity is None
        assert any(f.startswith("CPU affinity [4095]: EINVAL") for f in rep.failures)
    assert _state() == before


def test_require_refuses_a_cpu_that_does_not_exist_and_undoes_the_rest():
    cfg = RealtimeConfig(mode="require", cpus=[4095], lock_memory=False)
    before = _state()
    with pytest.raises(RealtimeError, match=r"not obtained: CPU affinity \[4095\]: EINVAL"):
        with RealtimeSession(cfg, duration_s=0.1):
            pass
    assert _state() == before


def test_real_time_runs_are_bounded():
    cfg = RealtimeConfig(mode="best_effort", max_rt_duration_s=60.0)
    with pytest.raises(UsageError, match="limited to max_rt_duration_s = 60 s .* asked for 61 s"):
        RealtimeSession(cfg, duration_s=61.0).__enter__()


_CHILD = textwrap.dedent("""
    from hil.runtime.config import RealtimeConfig
    from hil.runtime.realtime import RealtimeError, RealtimeSession
    cfg = RealtimeConfig(mode="require", priority=40, cpus=[], lock_memory=True)
    try:
        with RealtimeSession(cfg, duration_s=1.0):
            print("OBTAINED")
    except RealtimeError as exc:
        print("REFUSED", exc)
""")


@pytest.mark.timeout(60)
def test_require_without_privilege_refuses_naming_each_item_and_why():
    # A real unprivileged process: as root, drop CAP_SYS_NICE and CAP_IPC_LOCK with setpriv.
    cmd = [sys.executable, "-c", _CHILD]
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("running as root and util-linux setpriv is not installed")
        drop = "-sys_nice,-ipc_lock"
        cmd = [setpriv, "--bounding-set", drop, "--inh-caps", drop, *cmd]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=50)
    assert out.returncode == 0, out.stderr
    line = out.stdout.strip()
    if line == "OBTAINED":
        pytest.skip("this account may use SCHED_FIFO and mlockall (RLIMIT_RTPRIO/MEMLOCK)")
    assert line.startswith('REFUSED real-time set-up required (configs/scheduler.toml '
                           '[realtime] mode = "require") but not obtained: ')
    assert "SCHED_FIFO priority 40: EPERM (Operation not permitted), needs CAP_SYS_NICE" in line
    assert "mlockall(MCL_CURRENT | MCL_FUTURE): " in line
