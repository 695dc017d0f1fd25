"""Run options of capture, replay, zero, demo and monitor that are not about the bench:
``--live`` (a Foxglove WebSocket live view) and ``--clear-faults``."""

from __future__ import annotations

import argparse

from hil.argtypes import int_range


def add_live_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("live view")
    g.add_argument("--live", action="store_true",
                   help="serve the run live to Foxglove (Open connection -> Foxglove WebSocket "
                        "-> ws://127.0.0.1:PORT): the file's channels, as they are written")
    g.add_argument("--live-port", type=int_range(0, 65535), default=None, metavar="PORT",
                   help="port of the live view on 127.0.0.1 (default 8765)")


def live_config(args: argparse.Namespace):
    """The LiveConfig the options ask for, or None; says on stderr where to connect (stdout
    stays the command's result, e.g. a --json document)."""
    import sys

    from hil.errors import UsageError
    from hil.recording.live import DEFAULT_PORT, LiveConfig

    if not args.live:
        if args.live_port is not None:
            raise UsageError("--live-port: give --live too")
        return None
    cfg = LiveConfig(port=DEFAULT_PORT if args.live_port is None else args.live_port).check()
    if cfg.port:
        print(f"live view: ws://{cfg.host}:{cfg.port} (Foxglove: Open connection -> "
              "Foxglove WebSocket)", file=sys.stderr, flush=True)
    return cfg


def add_clear_faults_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--clear-faults", action="store_true",
                   help="links: clear the amplifier's latched fault before the run, as 'hil "
                        "fault-reset' does (refused while its cause persists)")


def routine_bench(args: argparse.Namespace):
    """(bench spec, loop rate) of a tool that runs a bench routine alone (``hil zero``,
    ``hil identify-friction``): the job file, the bench options and --clear-faults."""
    from hil.jobs.options import bench_spec, job_file, rate_duration

    jf = job_file(args)
    spec = bench_spec(args, jf)
    spec.clear_faults = args.clear_faults
    rate, _ = rate_duration(args, jf)
    return spec, rate, jf
