"""``hil capture``: record a position- or force-control demonstration."""

from __future__ import annotations

import argparse

EPILOG = """\
examples:
  # simulated bench (default): position-control demonstration on the balloons sample
  hil capture position --sample balloons -o demo-a.mcap
  # force control, 4 kHz, 5 s, zero at contact first, overwrite an older file
  hil capture force --sample sponges --rate-hz 4000 --duration-s 5 --zero -o demo-b.mcap --force
  # at the bench: the real object, the CAN link of configs/links/can0.toml, job file settings
  hil capture position --link can0 --sample real:sponge-3 --config configs/jobs/bench.toml -o a.mcap

The file is MCAP (open it in Foxglove or PlotJuggler); see docs/recordings.md.
"""


def add_subparser(subparsers) -> None:
    from hil.argtypes import output_file
    from hil.jobs.options import add_bench_args

    p = subparsers.add_parser(
        "capture", help="record a position- or force-control demonstration",
        description="Run the paper's position (eq. 19) or force (eq. 20) command on one object "
                    "and write the demonstration file MRS and the adaptive replay use.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mode", choices=["position", "force"], help="control mode of the demonstration")
    p.add_argument("-o", "--output", type=output_file, required=True, metavar="FILE",
                   help="demonstration file to write (.mcap)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    p.add_argument("--cycle", action="store_true",
                   help="a grasp cycle that lets go: starts open, eq. (19)/(20) in each of 5 grasps in 10 s "
                        "(simulated bench only; docs/transitions.md)")
    p.add_argument("--bus-log", type=output_file, metavar="FILE",
                   help="also log the raw CAN frames (python-can .asc or .blf; links only)")
    from tools.runargs import add_live_args

    add_live_args(p)
    from tools.runargs import add_clear_faults_arg

    add_clear_faults_arg(p)
    add_bench_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.jobs.jobs import capture
    from hil.jobs.options import bench_spec, job_file, rate_duration, zero_settings

    jf = job_file(args)
    spec = bench_spec(args, jf)
    spec.bus_log = args.bus_log
    from tools.runargs import live_config

    spec.live = live_config(args)
    spec.clear_faults = args.clear_faults
    rate, duration = rate_duration(args, jf)
    from hil.control.commands import GraspCycle

    out = capture(args.output, mode=args.mode, spec=spec, rate_hz=rate, duration_s=duration,
                  zero_settings=zero_settings(args, jf), force=args.force,
                  cycle=GraspCycle() if args.cycle else None)
    _print_outcome("captured", out)
    return 0 if out.complete else 1


def _print_outcome(verb: str, out) -> None:
    s = out.summary
    if out.zero is not None and out.zero.source:
        print(f"x = 0 from {out.zero.source}: offset {out.zero.offset_rad:.5f} rad "
              f"(contact found by hil zero at RFOB force {out.zero.force_nm:.4f} N m)")
    elif out.zero is not None:
        print(f"zeroed at contact: offset {out.zero.offset_rad:.5f} rad "
              f"(RFOB force {out.zero.force_nm:.4f} N m)")
    line = f"{verb} {out.n_samples} samples -> {out.path} (stop: {out.stop_reason})"
    if getattr(out, "recording_error", ""):
        # what a stop keeps: the count in the file, never the count that ran
        line = (f"{verb} {out.n_samples} samples, {out.n_recorded} of them recorded in "
                f"{out.path} (stop: {out.stop_reason})")
    if "rmse_measured" in s:
        line += (f"; RMSE {s['quantity']} {s['rmse_measured']:.5f} {s['unit']}"
                 + (f" (truth {s['rmse_true']:.5f})" if "rmse_true" in s else ""))
    print(line)
    if "link_health" in s:
        from hil.recording.analysis import link_health_text

        print(link_health_text(s["link_health"]))
    detail = s.get("stop_detail")
    if out.stop_reason != "completed" and detail:
        print(f"stopped: {detail}")
    if getattr(out, "recording_error", "") and out.recording_error != detail:
        print(f"recording: {out.recording_error}")
    if out.stop_reason == "amplifier_fault":
        print("clear the latched fault with 'hil fault-reset --link L' once its cause is gone")
