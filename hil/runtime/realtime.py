"""Real-time set-up of the loop process: SCHED_FIFO, CPU affinity, mlockall, gc frozen.

Three modes (``[realtime] mode`` in ``configs/scheduler.toml``):

``require``
    Refuse to start unless every requested item is obtained; the error names each item
    that failed and why (e.g. ``SCHED_FIFO priority 40: EPERM (Operation not permitted)``).
    Whatever had been obtained is undone before the error is raised.
``best_effort``
    Take what can be had, report the rest (:class:`RealtimeReport.failures`) and carry on,
    as libfranka's ``RealtimeConfig::kIgnore`` does.
``off``
    Change nothing.

Safety of a spinning SCHED_FIFO task: the policy is set with ``SCHED_RESET_ON_FORK`` (no
child inherits it), the priority is modest (default 40, below the kernel's IRQ threads),
the loop is pinned to the CPUs named in the config (default the last core of this 2-core
box, leaving CPU 0 to everything else), and SCHED_FIFO is refused for a run longer than
``max_rt_duration_s``, or when the pinned set covers every CPU while the kernel's RT
throttling (``/proc/sys/kernel/sched_rt_runtime_us``) is disabled. :class:`RealtimeSession`
restores the previous policy, affinity, memory locking, timer slack and gc state on exit,
however the run ends.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import gc
import os
import resource
from dataclasses import dataclass, field
from pathlib import Path

from hil.errors import HilError, UsageError
from hil.runtime.config import RealtimeConfig

MCL_CURRENT = 1
MCL_FUTURE = 2
PR_SET_TIMERSLACK = 29
PR_GET_TIMERSLACK = 30
RT_RUNTIME_PATH = Path("/proc/sys/kernel/sched_rt_runtime_us")


class RealtimeError(HilError):
    """``mode = "require"`` and some real-time item could not be obtained."""


def _errtext(err: int) -> str:
    return f"{errno.errorcode.get(err, str(err))} ({os.strerror(err)})"


_libc: ctypes.CDLL | None = None


def _get_libc() -> ctypes.CDLL:
    global _libc
    if _libc is None:
        _libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
    return _libc


@dataclass(frozen=True)
class RealtimeReport:
    """What the real-time set-up asked for and obtained.

    ``failures`` holds one line per item that was asked for and not obtained, with the
    reason; it is empty when everything asked for was obtained (or ``mode == "off"``).
    """

    mode: str
    sched_fifo: bool = False
    priority: int = 0
    affinity: tuple[int, ...] | None = None
    memory_locked: bool = False
    gc_frozen: bool = False
    timer_slack_ns: int | None = None
    rt_runtime_us: int | None = None
    failures: tuple[str, ...] = field(default_factory=tuple)

    @property
    def complete(self) -> bool:
        return not self.failures

    def format(self) -> str:
        got = [
            f"SCHED_FIFO {self.priority}" if self.sched_fifo else "SCHED_OTHER",
            f"cpus {list(self.affinity)}" if self.affinity is not None else "cpus unchanged",
            "memory locked" if self.memory_locked else "memory not locked",
            "gc frozen" if self.gc_frozen else "gc running",
        ]
        text = f"realtime ({self.mode}): " + ", ".join(got)
        if self.failures:
            text += "; not obtained: " + "; ".join(self.failures)
        return text


def read_rt_runtime_us() -> int | None:
    """The kernel's RT throttling budget per period (-1: throttling disabled), or None."""
    try:
        return int(RT_RUNTIME_PATH.read_text().strip())
    except (OSError, ValueError):
        return None


class RealtimeSession:
    """Context manager applying :class:`RealtimeConfig` to this process for one run.

    ``with RealtimeSession(cfg, duration_s=10.0) as report: ...``. In ``require`` mode
    ``__enter__`` raises :class:`RealtimeError` naming every item that failed.
    """

    def __init__(self, cfg: RealtimeConfig | None = None, *, duration_s: float) -> None:
        self.cfg = cfg if cfg is not None else RealtimeConfig()
        self.duration_s = float(duration_s)
        self.report = RealtimeReport(mode=self.cfg.mode)
        self._saved_sched: tuple[int, int] | None = None
        self._saved_affinity: set[int] | None = None
        self._locked = False
        self._gc_was_enabled: bool | None = None
        self._saved_slack: int | None = None

    def __enter__(self) -> RealtimeReport:
        cfg = self.cfg
        if cfg.mode == "off":
            self.report = RealtimeReport(mode="off")
            return self.report
        if self.duration_s > cfg.max_rt_duration_s:
            raise UsageError(
                f"a real-time run is limited to max_rt_duration_s = {cfg.max_rt_duration_s:g} s "
                f"(configs/scheduler.toml [realtime]), asked for {self.duration_s:g} s"
            )
        failures: list[str] = []
        rt_runtime = read_rt_runtime_us()
        affinity = self._set_affinity(failures)
        fifo = self._set_fifo(failures, affinity, rt_runtime)
        locked = self._lock_memory(failures)
        slack = self._set_timer_slack()
        frozen = self._freeze_gc()
        self.report = RealtimeReport(
            mode=cfg.mode,
            sched_fifo=fifo,
            priority=cfg.priority if fifo else 0,
            affinity=affinity,
            memory_locked=locked,
            gc_frozen=frozen,
            timer_slack_ns=slack,
            rt_runtime_us=rt_runtime,
            failures=tuple(failures),
        )
        if failures and cfg.mode == "require":
            self._restore()
            raise RealtimeError(
                "real-time set-up required (configs/scheduler.toml [realtime] mode = "
                "\"require\") but not obtained: " + "; ".join(failures)
            )
        return self.report

    def __exit__(self, *exc: object) -> None:
        self._restore()

    # -- items ---------------------------------------------------------------------------
    def _set_affinity(self, failures: list[str]) -> tuple[int, ...] | None:
        cpus = self.cfg.cpus
        if not cpus:
            return None
        try:
            self._saved_affinity = os.sched_getaffinity(0)
            os.sched_setaffinity(0, set(cpus))
        except OSError as exc:
            self._saved_affinity = None
            failures.append(f"CPU affinity {sorted(cpus)}: {_errtext(exc.errno or 0)}"
                            f" (this machine has CPUs {sorted(os.sched_getaffinity(0))})")
            return None
        return tuple(sorted(os.sched_getaffinity(0)))

    def _set_fifo(self, failures: list[str], affinity: tuple[int, ...] | None,
                  rt_runtime: int | None) -> bool:
        prio = self.cfg.priority
        n_cpus = os.cpu_count() or 1
        pinned = len(affinity) if affinity is not None else len(os.sched_getaffinity(0))
        if rt_runtime == -1 and pinned >= n_cpus:
            # A spinning FIFO task on every CPU with no RT throttling can lock the machine.
            failures.append(f"SCHED_FIFO priority {prio}: refused, the loop would hold every "
                            f"CPU and RT throttling is disabled (sched_rt_runtime_us = -1)")
            return False
        try:
            self._saved_sched = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
            os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK,
                                  os.sched_param(prio))
        except OSError as exc:
            self._saved_sched = None
            hint = ""
            if exc.errno == errno.EPERM:
                hint = (f", needs CAP_SYS_NICE or RLIMIT_RTPRIO >= {prio} "
                        f"(now {resource.getrlimit(resource.RLIMIT_RTPRIO)[0]}, 'ulimit -r')")
            failures.append(f"SCHED_FIFO priority {prio}: {_errtext(exc.errno or 0)}{hint}")
            return False
        return True

    def _lock_memory(self, failures: list[str]) -> bool:
        if not self.cfg.lock_memory:
            return False
        libc = _get_libc()
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            err = ctypes.get_errno()
            hint = ""
            if err in (errno.ENOMEM, errno.EPERM):
                soft = resource.getrlimit(resource.RLIMIT_MEMLOCK)[0]
                limit = "unlimited" if soft == resource.RLIM_INFINITY else f"{soft // 1024} KiB"
                hint = f", needs CAP_IPC_LOCK or a larger RLIMIT_MEMLOCK (now {limit}, 'ulimit -l')"
            failures.append(f"mlockall(MCL_CURRENT | MCL_FUTURE): {_errtext(err)}{hint}")
            return False
        self._locked = True
        return True

    def _set_timer_slack(self) -> int | None:
        # 1 ns timer slack makes the sleep part of sleep-then-spin wake on time under
        # SCHED_OTHER too (RT tasks ignore slack). Not a failure if unavailable.
        libc = _get_libc()
        try:
            old = libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0)
            if old < 0 or libc.prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0) != 0:
                return None
        except AttributeError:
            return None
        self._saved_slack = int(old)
        return 1

    def _freeze_gc(self) -> bool:
        if not self.cfg.freeze_gc:
            return False
        self._gc_was_enabled = gc.isenabled()
        gc.collect()  # one full pass now, so none is needed (or run) during the loop
        gc.freeze()
        gc.disable()
        return True

    def _restore(self) -> None:
        if self._gc_was_enabled is not None:
            gc.unfreeze()
            if self._gc_was_enabled:
                gc.enable()
            self._gc_was_enabled = None
        if self._saved_slack is not None:
            _get_libc().prctl(PR_SET_TIMERSLACK, self._saved_slack, 0, 0, 0)
            self._saved_slack = None
        if self._locked:
            _get_libc().munlockall()
            self._locked = False
        if self._saved_sched is not None:
            policy, prio = self._saved_sched
            os.sched_setscheduler(0, policy, os.sched_param(prio))
            self._saved_sched = None
        if self._saved_affinity is not None:
            os.sched_setaffinity(0, self._saved_affinity)
            self._saved_affinity = None
