"""Running a plan's trials: in this process (one job) or on a process pool.

Trials are independent tasks. The demonstrations go first; a replay is submitted as
soon as its demonstrations exist. Results come back through two callbacks, in the
order the trials finish (the caller puts them back in plan order).

On a forked pool the demonstrations' tables (3.2 MB each at 10 kHz, 10 s) live in one
block of shared memory mapped before the fork: a worker writes its demonstration there
and every replay reads it there, so no table is pickled through a pipe (a spawned pool
sends them with the tasks).

While a pool runs, this process has nothing to do but wait: it imports the modules
its caller needs afterwards (``prefetch``: scipy.stats for the summary's t-test, the
figures' matplotlib) in a thread, after the workers are forked, so they never load them.
"""

from __future__ import annotations

import importlib
import mmap
import multiprocessing
import threading
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

import numpy as np

from hil.experiments.reproduce import worker
from hil.experiments.reproduce.planning import DemoTask, Plan, ReplayTask

DemoDone = Callable[[DemoTask, np.ndarray, dict], None]
ReplayDone = Callable[[ReplayTask, dict, "np.ndarray | None"], None]


def init_args(p: Plan, shared: dict | None = None) -> tuple:
    """The arguments of :func:`hil.experiments.reproduce.worker.init` for this plan."""
    cfg = p.config
    return (p.gains, p.plant, p.samples, cfg.rate_hz, cfg.duration_s, p.limits, p.cycle, shared)


def _shared_tables(p: Plan) -> dict[tuple[str, int, int], np.ndarray]:
    """One (4, ticks) float64 array per demonstration, all in one anonymous shared mapping
    (inherited by forked processes; freed with the last view)."""
    worker.init(*init_args(p))   # the commands, to know each demonstration's length
    ticks = [worker.demo_ticks(d.experiment) for d in p.demos]
    block = np.frombuffer(mmap.mmap(-1, max(1, 8 * 4 * sum(ticks))), dtype=np.float64)
    out, at = {}, 0
    for d, n in zip(p.demos, ticks, strict=True):
        out[d.key] = block[at:at + 4 * n].reshape(4, n)
        at += 4 * n
    return out


def execute(p: Plan, jobs: int, on_demo: DemoDone, on_replay: ReplayDone, prefetch: tuple[str, ...] = ()) -> None:
    """Run every demonstration and replay of ``p`` on ``jobs`` processes (1: this one).

    ``prefetch``: modules to import in this process while a pool runs (module docstring).
    """
    if jobs == 1:
        _serial(p, on_demo, on_replay)
    else:
        _pooled(p, jobs, on_demo, on_replay, prefetch)


def _import_all(modules: tuple[str, ...]) -> None:
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError:   # the caller's own import will report it where it is needed
            pass


def _serial(p: Plan, on_demo: DemoDone, on_replay: ReplayDone) -> None:
    worker.init(*init_args(p))
    tables: dict[tuple[str, int, int], np.ndarray] = {}
    for d in p.demos:
        task, table, info = worker.run_demo(d)
        tables[task.key] = table
        on_demo(task, table, info)
    for t in p.replays:
        on_replay(*worker.run_replay(t, tables[t.demo_a], tables[t.demo_b] if t.demo_b else None))


def _pooled(p: Plan, jobs: int, on_demo: DemoDone, on_replay: ReplayDone, prefetch: tuple[str, ...]) -> None:
    # fork: workers inherit the compiled functions warmed up in this process (no second compile)
    # and the shared tables
    fork = "fork" in multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("fork" if fork else None)
    shared = _shared_tables(p) if fork else {}
    tables: dict[tuple[str, int, int], np.ndarray | None] = {}
    waiting = list(p.replays)
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=worker.pool_init,
                             initargs=init_args(p, shared)) as pool:
        pending: dict[Future, str] = {pool.submit(worker.run_demo, d): "demo" for d in p.demos}
        # a forked pool starts all its workers at the first submit: from here a thread is safe
        loader = threading.Thread(target=_import_all, args=(prefetch,), name="prefetch", daemon=True)
        loader.start()
        try:
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    kind = pending.pop(fut)
                    if kind == "demo":
                        task, table, info = fut.result()
                        tables[task.key] = table   # None: in the shared block
                        on_demo(task, shared.get(task.key, table), info)
                    else:
                        on_replay(*fut.result())
                ready = [t for t in waiting if t.demo_a in tables and (t.demo_b is None or t.demo_b in tables)]
                for t in ready:
                    waiting.remove(t)
                    tb = tables[t.demo_b] if t.demo_b else None
                    pending[pool.submit(worker.run_replay, t, tables[t.demo_a], tb)] = "replay"
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise
        finally:
            loader.join()   # no thread left running when the caller forks again (figures)
