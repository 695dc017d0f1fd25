"""Independent calls (the figures of a run) spread over forked processes.

Each figure of ``hil reproduce`` takes 0.3-0.6 s to draw and none needs another, so
they are drawn side by side, one process per core; the calls reach the children by
the fork itself (nothing is pickled but their return values).
"""

from __future__ import annotations

import multiprocessing
import signal
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

_CALLS: list[Callable[[], object]] = []


def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole process group: the parent handles it and shuts the pool down
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _call(i: int) -> object:
    return _CALLS[i]()


def run_calls(calls: list[Callable[[], object]], jobs: int) -> list[object]:
    """``[c() for c in calls]``, on up to ``jobs`` forked processes (here, in order, if
    ``jobs`` <= 1, there is one call, or the platform cannot fork). The first exception
    of a call is raised here."""
    jobs = min(jobs, len(calls))
    if jobs <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        return [c() for c in calls]
    if _CALLS:
        raise RuntimeError("run_calls is not reentrant")
    _CALLS.extend(calls)
    try:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("fork"),
                                 initializer=_ignore_sigint) as pool:
            futures = [pool.submit(_call, i) for i in range(len(calls))]
            return [f.result() for f in futures]
    finally:
        _CALLS.clear()
