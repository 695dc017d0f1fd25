"""Bench: lateness and overruns of the fixed-rate loop at 1, 2 and 4 kHz.

For each rate it runs position control of eq. (19) through :class:`hil.runtime.BenchRun`
against the simulated amplifier in its own process (``hil sim-amp``, real-time mode), over
the serial framing on a pseudo-terminal (default) or slcan/socketcand, with the real-time
set-up of configs/scheduler.toml, and prints lateness p50/p99/max, overruns and per-stage
compute time. ``--loop-only`` adds the scheduler alone (an empty tick) as the floor.

    .venv/bin/python bench/bench_scheduler.py                   # serial pty, 3 s per rate
    .venv/bin/python bench/bench_scheduler.py --serve slcan --rates 1000 2000
    .venv/bin/python bench/bench_scheduler.py --loop-only --seconds 5

The numbers go in docs/runtime.md. This VM stalls processes for 10-70 ms a few times a
minute: the tails and overrun counts show it, the medians should not.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from hil.argtypes import OneLineParser, finite_float
from hil.control.commands import paper_position_command
from hil.control.config import load_gains
from hil.control.method import Controller, ControlMode
from hil.drivers.amplifier import AmplifierDriver
from hil.errors import HilError
from hil.experiments.study_cli import run_study
from hil.runtime.config import load_safety_config, load_scheduler_config
from hil.runtime.realtime import RealtimeSession
from hil.runtime.run import BenchRun
from hil.runtime.scheduler import Scheduler
from hil.runtime.simamp import SimAmpProcess
from hil.runtime.supervisor import Supervisor
from hil.sim.samples import load_samples


def loop_only(rate_hz: float, seconds: float, cfg) -> None:
    sched = Scheduler(rate_hz, cfg.scheduler.model_copy(update={"rate_hz": rate_hz}),
                      stages=("work",))

    def tick(i: int) -> bool:
        sched.lap(0)
        return True

    with RealtimeSession(cfg.realtime, duration_s=seconds) as rt:
        res = sched.run(tick, int(seconds * rate_hz))
    print(f"--- loop only, {rate_hz:g} Hz, {seconds:g} s; {rt.format()}")
    print(res.stats.format())


def with_amp(rate_hz: float, seconds: float, serve: str, sample: str, cfg, cpus_amp) -> None:
    gains = load_gains()
    cmd = paper_position_command(rate_hz, 10.0)
    sup = Supervisor(load_safety_config(), rate_hz)
    # Generous link timeouts and amplifier watchdog: this VM stalls whole processes for
    # tens of ms, which would otherwise end the run before its timing is measured.
    with SimAmpProcess(serve, rate_hz=rate_hz, time_mode="realtime", sample=sample,
                       watchdog_ms=500.0, torque_limit_nm=5.0, cpus=cpus_amp,
                       rt_priority=30) as amp:
        try:
            drv = AmplifierDriver.from_link(amp.link, rate_hz=rate_hz, telemetry_timeout_s=0.5,
                                            exchange_timeout_s=0.25)
            ctrl = Controller(gains, rate_hz, ControlMode.POSITION, position_cmd_rad=cmd)
            run = BenchRun(drv, ctrl, rate_hz=rate_hz, duration_s=seconds, supervisor=sup,
                           scheduler_cfg=cfg, link=amp.link, keep_log=False)
        except HilError as exc:
            print(f"--- {serve}, {rate_hz:g} Hz: refused: {exc}")
            return
        t0 = time.perf_counter()
        res = run.run()
        wall = time.perf_counter() - t0
    print(f"--- sim-amp over {serve} ({amp.endpoint}), {rate_hz:g} Hz, {seconds:g} s "
          f"({wall:.2f} s wall), sample {sample}")
    print(res.format())
    print(f"link: {res.link}")


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="bench/bench_scheduler.py", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rates", type=finite_float(100, 20_000), nargs="+", default=[1000.0, 2000.0, 4000.0])
    ap.add_argument("--seconds", type=finite_float(0, 3600, lo_open=True), default=3.0)
    ap.add_argument("--serve", choices=("serial", "slcan", "socketcand"), default="serial")
    ap.add_argument("--sample", choices=sorted(load_samples()), default="sponges")
    ap.add_argument("--loop-only", action="store_true", help="also time the bare scheduler")
    ap.add_argument("--max-late-s", type=finite_float(0, 60, lo_open=True), default=1.0,
                    help="max_consecutive_late_s for the bench runs (default 1 s, so a VM "
                         "stall is measured rather than ending the run; the config's 0.1 s "
                         "is the safety policy)")
    ap.add_argument("--realtime", choices=("require", "best_effort", "off"), default=None,
                    help="override [realtime] mode of configs/scheduler.toml")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    cfg = load_scheduler_config()
    if args.realtime:
        cfg = cfg.model_copy(update={"realtime": cfg.realtime.model_copy(
            update={"mode": args.realtime})})
    cfg = cfg.model_copy(update={"scheduler": cfg.scheduler.model_copy(
        update={"max_consecutive_late_s": args.max_late_s})})
    loop_cpus = set(cfg.realtime.cpus)
    cpus_amp = sorted(os.sched_getaffinity(0) - loop_cpus) or None
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}, {os.cpu_count()} CPUs, "
          f"loop on {sorted(loop_cpus) or 'any'}, amplifier on {cpus_amp or 'any'}")
    for rate in args.rates:
        if args.loop_only:
            loop_only(rate, args.seconds, cfg)
        with_amp(rate, args.seconds, args.serve, args.sample, cfg, cpus_amp)
    return 0


if __name__ == "__main__":
    sys.exit(run_study(main))
