"""``hil replay``: MRS with one demonstration, or the adaptive blend of two."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

EPILOG = """\
examples:
  # MRS: replay demonstration A on the vinyl balls sample (simulated bench)
  hil replay demo-a.mcap --sample vinyl_balls -o mrs.mcap
  # the proposed method: blend A and B by the estimated impedance of the current object
  hil replay demo-a.mcap demo-b.mcap --sample vinyl_balls -o adaptive.mcap
  # at the bench, zeroing at contact first, overwriting an older run
  hil replay a.mcap b.mcap --link can0 --sample real:ball-2 --zero -o run.mcap --force

The loop rate is the demonstrations' rate. A and B must share rate, length and mode.
"""


def add_subparser(subparsers) -> None:
    from hil.argtypes import output_file
    from hil.jobs.options import add_bench_args

    p = subparsers.add_parser(
        "replay", help="replay demonstrations: MRS (one) or adaptive (two)",
        description="Replay one demonstration with the motion reproduction system (eq. 6), "
                    "or two with alpha adaptation (eqs. 10-18), on the current object.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("demos", nargs="+", type=Path, metavar="DEMO",
                   help="demonstration file(s): A, or A and B")
    p.add_argument("-o", "--output", type=output_file, required=True, metavar="FILE",
                   help="run file to write (.mcap)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    p.add_argument("--bus-log", type=output_file, metavar="FILE",
                   help="also log the raw CAN frames (python-can .asc or .blf; links only)")
    from tools.runargs import add_live_args

    add_live_args(p)
    from tools.runargs import add_clear_faults_arg

    add_clear_faults_arg(p)
    add_bench_args(p, duration=False)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.errors import UsageError
    from hil.jobs.jobs import load_demonstrations, replay
    from hil.jobs.options import bench_spec, job_file, zero_settings
    from tools.capture import _print_outcome

    jf = job_file(args)
    spec = bench_spec(args, jf)
    spec.bus_log = args.bus_log
    from tools.runargs import live_config

    spec.live = live_config(args)
    spec.clear_faults = args.clear_faults
    if len(args.demos) > 2:
        raise UsageError(f"replay takes one demonstration (MRS) or two (adaptive), "
                         f"got {len(args.demos)}")
    if args.rate_hz is not None:
        _, demos = load_demonstrations(args.demos)
        if demos[0].rate_hz != args.rate_hz:
            raise UsageError(f"--rate-hz {args.rate_hz:g}: the demonstrations were recorded at "
                             f"{demos[0].rate_hz:g} Hz and replay at their own rate")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = replay(args.output, list(args.demos), spec=spec,
                     zero_settings=zero_settings(args, jf), force=args.force)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    _print_outcome("replayed", out)
    return 0 if out.complete else 1
