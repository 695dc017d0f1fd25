"""``hil zero``: close slowly until contact and report the position set as x = 0."""

from __future__ import annotations

import argparse
from pathlib import Path

EPILOG = """\
examples:
  # simulated bench with 0.15 rad of free travel before the sample
  hil zero --sample sponges --gap-rad 0.15
  # at the bench, with a gentler threshold, kept for the captures that follow
  hil zero --link can0 --zero-force-nm 0.01 --zero-speed-rad-s 0.1 --save zero.toml
  hil capture position --link can0 --sample real:A --zero-from zero.toml -o demo-a.mcap

The paper defines x = 0 at contact. 'hil capture --zero' and 'hil replay --zero' run this
routine first and offset every position by the contact point it finds.
"""


def add_subparser(subparsers) -> None:
    from hil.jobs.options import add_bench_args

    p = subparsers.add_parser(
        "zero", help="find contact and set x = 0 there",
        description="Close under position control at a slow speed until the RFOB force "
                    "exceeds a small threshold; the position there becomes x = 0.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    from tools.runargs import add_clear_faults_arg

    add_clear_faults_arg(p)
    add_bench_args(p, duration=False, zero_flag=False)
    p.add_argument("--save", type=Path, metavar="FILE",
                   help="keep the offset in FILE (TOML) for 'capture/replay --zero-from FILE'")
    p.add_argument("--force", action="store_true", help="overwrite an existing --save file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.jobs.jobs import zero
    from hil.jobs.options import zero_settings
    from tools.runargs import routine_bench

    spec, rate, jf = routine_bench(args)
    if args.save is not None and args.save.exists() and not args.force:
        from hil.errors import RecordingError

        raise RecordingError(f"{args.save} already exists; pass --force to overwrite it")
    res = zero(spec, zero_settings(args, jf, always=True), rate_hz=rate)
    where = "x = 0 set there"
    if args.save is not None:
        from hil.jobs.zerofile import write_zero_file

        write_zero_file(args.save, res, link=spec.link or "sim-direct", sample=spec.sample,
                        force=args.force)
        where += f"; kept in {args.save} (capture/replay --zero-from {args.save})"
    else:
        where += " (not kept: --save FILE keeps it for capture/replay --zero-from FILE)"
    print(f"contact at {res.offset_rad:.5f} rad (raw joint position), RFOB force "
          f"{res.force_nm:.4f} N m after {res.travel_time_s:.3f} s of closing; {where}")
    return 0
