"""The bench runtime: fixed-rate scheduler, safety supervisor, recorder hand-off.

- :class:`~hil.runtime.run.BenchRun` / :class:`~hil.runtime.run.RunResult`: one run of a
  motion over an amplifier link (hil/runtime/run.py).
- :class:`~hil.runtime.scheduler.Scheduler`: absolute deadlines, sleep then spin, timing
  statistics and overrun policy (hil/runtime/scheduler.py).
- :class:`~hil.runtime.realtime.RealtimeSession`: SCHED_FIFO, affinity, mlockall, gc.
- :class:`~hil.runtime.supervisor.Supervisor`: limits, link and estimator health.
- :class:`~hil.runtime.handoff.ShmRing` and :class:`~hil.runtime.recorder.RecorderProcess`:
  the non-blocking shared-memory hand-off to the recorder process.

See docs/runtime.md.
"""
