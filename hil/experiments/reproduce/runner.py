"""Run a plan: warm up the compiled functions, run every trial, collect the results."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from hil.experiments.reproduce import pool, worker
from hil.experiments.reproduce.collect import collect
from hil.experiments.reproduce.planning import DemoTask, Plan, ReplayTask, ReproduceConfig, plan
from hil.experiments.results import Results

ProgressFn = Callable[[int, int], None]


# what the summary needs after the trials (hil.experiments.stats imports it on first use)
SUMMARY_MODULES = ("scipy.stats",)


def run(config: ReproduceConfig | Plan, progress: ProgressFn | None = None, prefetch: tuple[str, ...] = ()) -> Results:
    """Run every planned trial (``config`` or an already made :func:`plan`); return the results.

    ``prefetch``: modules the caller needs after the run (e.g. the figures'), imported
    while the workers run (hil.experiments.reproduce.pool).
    """
    p = config if isinstance(config, Plan) else plan(config)
    cfg = p.config
    jobs = cfg.jobs or os.cpu_count() or 1
    wall0 = time.perf_counter()
    worker.warm_up(p.gains, p.plant, p.samples, cfg.rate_hz, p.limits)
    total, done = p.n_tasks, 0
    demo_info: dict[tuple[str, int, int], dict] = {}
    replay_out: list[tuple[ReplayTask, dict]] = []
    logs: dict[tuple[str, int, int, str], np.ndarray] = {}

    def tick() -> None:
        nonlocal done
        done += 1
        if progress:
            progress(done, total)

    def on_demo(task: DemoTask, _table: np.ndarray, info: dict) -> None:
        demo_info[task.key] = info
        tick()

    def on_replay(task: ReplayTask, info: dict, log: np.ndarray | None) -> None:
        replay_out.append((task, info))
        if log is not None:
            logs[(task.experiment, task.pattern, task.sample_number, task.method)] = log
        tick()

    if progress:
        progress(0, total)
    pool.execute(p, jobs, on_demo, on_replay, prefetch=SUMMARY_MODULES + tuple(prefetch))
    return collect(p, jobs, time.perf_counter() - wall0, demo_info, replay_out, logs)


def run_sweep(config: ReproduceConfig, rates_hz: list[float], progress: ProgressFn | None = None) -> list[Results]:
    """The same reproduction at each loop rate (same seeds), validated for every rate first."""
    plans = [plan(replace(config, rate_hz=r)) for r in rates_hz]
    totals = [pl.n_tasks for pl in plans]
    out = []
    for i, pl in enumerate(plans):
        base = sum(totals[:i])
        cb = (lambda d, _t, b=base: progress(b + d, sum(totals))) if progress else None
        out.append(run(pl, cb))
    return out
