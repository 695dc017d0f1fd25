"""``hil identify-friction``: measure the joint's friction in free space and fit the RFOB's law."""

from __future__ import annotations

import argparse
from pathlib import Path

EPILOG = """\
examples:
  # the simulated bench (the finger opens from where it stands: nothing on that side)
  hil identify-friction --sample sponges
  # at the bench, with the gripper open and nothing in it, kept as a gains file
  hil identify-friction --link can0 --rate-hz 2000 --sample none --save gains-identified.toml
  hil capture force --link can0 --sample real:A --gains gains-identified.toml -o demo-a.mcap

The finger opens by --travel-rad from its position and comes back, under position control,
at each of --speeds; on each constant-speed stretch the DOB's estimate is the joint's
friction there. Fitted: f(v) = Fc tanh(v / w) + B v, the law the RFOB subtracts
(configs/gains.toml [observer]). --save writes the gains file it ran with, those three
keys replaced (docs/bench-procedure.md). It needs a loop rate of 1500 Hz or more.
"""


def add_subparser(subparsers) -> None:
    from hil.argtypes import finite_float, float_list
    from hil.jobs.friction import FrictionSettings
    from hil.jobs.options import add_bench_args

    d = FrictionSettings()
    p = subparsers.add_parser(
        "identify-friction", help="fit the joint's friction law from a free-space sweep",
        description="Open and close the empty gripper at a series of constant speeds and fit "
                    "the Coulomb + viscous friction law the reaction force observer subtracts.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    from tools.runargs import add_clear_faults_arg

    add_clear_faults_arg(p)
    add_bench_args(p, duration=False, zero_flag=False, zero_options=False)
    g = p.add_argument_group("sweep")
    g.add_argument("--speeds", type=float_list(1e-3, 10.0), metavar="V1,V2,...",
                   default=list(d.speeds_rad_s),
                   help="constant speeds, rad/s, each 0.001..10 (default: "
                        + ",".join(f"{v:g}" for v in d.speeds_rad_s) + ")")
    g.add_argument("--travel-rad", type=finite_float(0.0, 1.5, lo_open=True), default=d.travel_rad,
                   help="how far the finger opens (default: %(default)s rad)")
    g.add_argument("--accel-rad-s2", type=finite_float(1.0, 1e4), default=d.accel_rad_s2,
                   help="acceleration between the speeds (default: %(default)s rad/s^2)")
    p.add_argument("--save", type=Path, metavar="FILE",
                   help="write the gains file the sweep ran with, its friction set to the fit")
    p.add_argument("--force", action="store_true", help="overwrite an existing --save file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.control.config import load_gains
    from hil.errors import ConfigError, RecordingError
    from hil.jobs.friction import FrictionSettings, gains_with_friction
    from hil.jobs.jobs import identify_friction
    from tools.runargs import routine_bench

    spec, rate, _ = routine_bench(args)
    settings = FrictionSettings(speeds_rad_s=tuple(args.speeds), travel_rad=args.travel_rad,
                                accel_rad_s2=args.accel_rad_s2).check()
    if args.save is not None:
        from hil.outputs import check_output_file

        check_output_file(args.save, what="--save")   # before a sweep of a minute, not after it
        if args.save.exists() and not args.force:
            raise RecordingError(f"{args.save} already exists; pass --force to overwrite it")
    source = Path(spec.gains_path)
    try:
        source_text = source.read_text()
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read the gains file: {exc.strerror or exc}") from None
    res = identify_friction(spec, settings, rate_hz=rate)
    print(f"friction sweep: {len(res.stretches)} constant-speed stretches in {res.duration_s:.1f} s at {rate:g} Hz")
    print("| commanded (rad/s) | measured (rad/s) | friction (mN m) | law (mN m) |")
    print("| --- | --- | --- | --- |")
    from hil.estimation.friction import friction_nm

    f = res.fit
    for st in res.stretches:
        law = float(friction_nm(st.velocity_rad_s, f.coulomb_friction_nm, f.viscous_nms_per_rad,
                                f.smoothing_rad_s))
        print(f"| {st.command_rad_s:+g} | {st.velocity_rad_s:+.4f} | {1000 * st.friction_nm:+.3f} "
              f"| {1000 * law:+.3f} |")
    for note in res.notes:
        print(f"note: {note}")
    print(f"fit: Coulomb {1000 * f.coulomb_friction_nm:.3f} mN m, viscous {f.viscous_nms_per_rad:.3g} N m s/rad, "
          f"smoothing {f.smoothing_rad_s:.3g} rad/s (residual {1000 * f.residual_rms_nm:.3f} mN m rms over "
          f"{f.points} stretches)")
    obs = load_gains(source).observer
    print(f"the gains file {source} has: Coulomb {1000 * obs.rfob_coulomb_friction_nm:.3f} mN m, viscous "
          f"{obs.rfob_viscous_friction_nms_per_rad:.3g} N m s/rad, smoothing {obs.friction_smoothing_rad_s:.3g} rad/s")
    if args.save is not None:
        _save(args.save, gains_with_friction(source_text, f, str(source)), args.force)
        print(f"saved {args.save}: {source} with the fitted friction (use it with --gains {args.save})")
    return 0


def _save(path: Path, text: str, force: bool) -> None:
    from hil.control.config import load_gains
    from hil.errors import HilError, RecordingError
    from hil.outputs import open_exclusive

    try:
        with open_exclusive(path, force=force) as fh:
            fh.write(text.encode())
    except FileExistsError:
        raise RecordingError(f"{path} already exists; pass --force to overwrite it") from None
    except OSError as exc:
        raise RecordingError(f"cannot write {path}: {exc.strerror or exc}") from None
    try:
        load_gains(path)   # what was written is a gains file the tools accept
    except HilError:
        path.unlink(missing_ok=True)
        raise
