"""Command-line options shared by ``hil capture``, ``replay`` and ``zero``, and the job
config file (``--config FILE``, TOML) they read.

A job file (example: configs/jobs/bench.toml)::

    [job]
    link = "can0"          # configs/links/NAME.toml or a path; "sim-direct" = simulated
    rate_hz = 2000.0
    duration_s = 10.0
    sample = "sponges"     # simulated sample, or the label of the real object

    [zero]
    enabled = true         # zero at contact before each capture/replay
    force_threshold_nm = 0.02

Command-line options override the file; the file overrides the defaults.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Annotated

from pydantic import Field

from hil.argtypes import finite_float, int_range
from hil.config import StrictModel, load, validate
from hil.control.config import DEFAULT_GAINS_PATH
from hil.errors import ConfigError, UsageError
from hil.jobs.jobs import SIM_LINK, BenchSpec
from hil.jobs.simbench import ZeroSettings
from hil.sim.plant import DEFAULT_MOTOR_PATH
from hil.sim.samples import DEFAULT_SAMPLES_PATH


class JobSection(StrictModel):
    link: str = SIM_LINK
    # default: the link file's rate_hz over a link, 2000 Hz on the in-process bench
    rate_hz: Annotated[float, Field(ge=100, le=20_000)] | None = None
    duration_s: Annotated[float, Field(gt=0, le=3600)] = 10.0
    sample: str | None = None
    seed: Annotated[int, Field(ge=0)] = 0
    gap_rad: Annotated[float, Field(ge=0, le=3.0)] | None = None


class ZeroSection(StrictModel):
    enabled: bool = False
    force_threshold_nm: Annotated[float, Field(gt=0, le=1.0)] = 0.02
    speed_rad_s: Annotated[float, Field(gt=0, le=5.0)] = 0.2
    max_travel_rad: Annotated[float, Field(gt=0, le=3.0)] = 1.2
    debounce_s: Annotated[float, Field(gt=0, le=1.0)] = 0.005
    settle_s: Annotated[float, Field(ge=0, le=5.0)] = 0.1


class JobFile(StrictModel):
    job: JobSection = JobSection()
    zero: ZeroSection = ZeroSection()


def add_bench_args(p: argparse.ArgumentParser, *, rate: bool = True,
                   duration: bool = True, zero_flag: bool = True, zero_options: bool = True) -> None:
    """Options naming the bench, the object and the zeroing routine (``zero_options=False``:
    a tool that does not zero, such as ``hil identify-friction``)."""
    g = p.add_argument_group("bench")
    g.add_argument("--config", type=Path, metavar="FILE",
                   help="job config (TOML: [job] link, rate_hz, duration_s, sample; [zero])")
    g.add_argument("--link", metavar="CONFIG",
                   help=f"link config: configs/links/NAME.toml or a path; '{SIM_LINK}' "
                        "(default) is the in-process simulated bench")
    g.add_argument("--channel", metavar="CHANNEL",
                   help="override the link's CAN channel or serial URL (e.g. the pty path "
                        "'hil sim-amp' printed)")
    g.add_argument("--interface", help="override the link's python-can interface")
    g.add_argument("--bitrate", type=int_range(1, 1_000_000), help="override the link's CAN bitrate [bit/s]")
    g.add_argument("--fd", action="store_true", default=None, help="CAN FD")
    g.add_argument("--data-bitrate", type=int_range(1, 8_000_000), help="CAN FD data bitrate [bit/s]")
    g.add_argument("--can-option", action="append", default=[], metavar="KEY=VALUE",
                   help="extra python-can interface argument (repeatable), e.g. port=29537")
    g.add_argument("--baudrate", type=int_range(1, 12_000_000), help="override a serial link's baud rate")
    g.add_argument("--node-id", type=int_range(1, 31), help="amplifier node id")
    g.add_argument("--sample", metavar="NAME",
                   help="simulated sample (configs/samples/table2.toml), or the real object's label")
    g.add_argument("--samples", type=Path, metavar="FILE", default=DEFAULT_SAMPLES_PATH,
                   help="samples file of the simulated bench (default: %(default)s)")
    g.add_argument("--gains", type=Path, metavar="FILE", default=DEFAULT_GAINS_PATH,
                   help="controller gains (default: %(default)s)")
    g.add_argument("--motor", type=Path, metavar="FILE", default=DEFAULT_MOTOR_PATH,
                   help="motor and simulated plant config (default: %(default)s)")
    g.add_argument("--safety", type=Path, metavar="FILE",
                   help="safety limits (default: configs/safety.toml)")
    g.add_argument("--scheduler", type=Path, metavar="FILE",
                   help="loop and real-time settings of link runs (default: configs/scheduler.toml)")
    g.add_argument("--watchdog-ms", type=finite_float(0, 1000), metavar="MS",
                   help="set the amplifier's command watchdog (links only; default: the "
                        "amplifier's own, max(3 periods, 5 ms) for the simulated one)")
    g.add_argument("--seed", type=int_range(0, 2**32 - 1), help="noise seed of the simulated plant")
    # parse-time bounds = the job file's (JobSection.gap_rad, ZeroSection.force_threshold_nm);
    # _bounded() checks the value against those models again, so the two cannot drift apart
    g.add_argument("--gap-rad", type=finite_float(0, 3.0), metavar="RAD",
                   help="simulated bench: free travel before contact (overrides motor.toml)")
    g.add_argument("--pace", action="store_true",
                   help="simulated bench: run at wall-clock speed instead of as fast as possible")
    if rate:
        g.add_argument("--rate-hz", type=finite_float(100, 20_000), help="loop rate (default: "
                       "the link file's rate_hz; 2000 on the in-process simulated bench)")
    if duration:
        g.add_argument("--duration-s", type=finite_float(0, 3600, lo_open=True),
                       help="length of the command (default 10)")
    if not zero_options:
        return
    z = p.add_argument_group("contact zeroing")
    if zero_flag:
        z.add_argument("--zero", action="store_true", default=None,
                       help="zero at contact first (also: [zero] enabled = true in --config)")
        z.add_argument("--zero-from", type=Path, metavar="FILE",
                       help="x = 0 at the contact point `hil zero --save FILE` kept")
    z.add_argument("--zero-force-nm", type=finite_float(0, 1.0, lo_open=True), metavar="NM",
                   help="contact when the RFOB force exceeds this (default 0.02)")
    z.add_argument("--zero-speed-rad-s", type=finite_float(0, 5, lo_open=True), metavar="RAD_S",
                   help="closing speed while searching (default 0.2)")
    z.add_argument("--zero-max-travel-rad", type=finite_float(0, 3, lo_open=True), metavar="RAD",
                   help="give up after this much travel (default 1.2)")


def _bounded(model: type[StrictModel], key: str, value: float | None, flag: str
             ) -> float | None:
    """A command-line value checked against the job file's own bound for ``key`` (one
    range for both: ``--zero-force-nm 30`` is refused as ``[zero] force_threshold_nm =
    30`` is)."""
    if value is None:
        return None
    try:
        validate(model, {key: value}, flag)
    except ConfigError as exc:
        # "FLAG: key 'KEY': must be ..." -> "FLAG: must be ..."
        raise UsageError(f"{flag}: {str(exc).split(': ', 2)[-1]}") from None
    return value


def job_file(args: argparse.Namespace) -> JobFile:
    """``--config PATH``, or ``--config NAME``: ``jobs/NAME.toml`` along the search path."""
    if not args.config:
        return JobFile()
    path = Path(args.config)
    if not path.exists() and path.suffix != ".toml":
        from hil.config import config_names

        found = config_names("jobs")
        if str(args.config) in found:
            path = found[str(args.config)][0]
    return load(JobFile, path)


LINK_FLAGS = ("interface", "bitrate", "fd", "data_bitrate", "baudrate", "node_id")


def _link_flags(args: argparse.Namespace, link: str) -> dict:
    flags = {f: getattr(args, f, None) for f in LINK_FLAGS if getattr(args, f, None) is not None}
    if getattr(args, "can_option", None):
        flags["can_option"] = list(args.can_option)
    if flags and link == SIM_LINK:
        from hil.errors import UsageError

        names = ", ".join("--" + f.replace("_", "-") for f in flags)
        raise UsageError(f"{names}: these change a link; give a --link too (e.g. --link "
                         "socketcand), the in-process simulated bench has none")
    return flags


def bench_spec(args: argparse.Namespace, jf: JobFile) -> BenchSpec:
    j = jf.job
    link = args.link or j.link
    return BenchSpec(
        link=None if link == SIM_LINK else link,
        sample=args.sample or j.sample,
        samples_path=args.samples,
        motor_path=args.motor,
        gains_path=args.gains,
        safety_path=args.safety,
        scheduler_path=args.scheduler,
        channel=args.channel,
        watchdog_ms=args.watchdog_ms,
        seed=args.seed if args.seed is not None else j.seed,
        pace=bool(args.pace),
        gap_rad=_bounded(JobSection, "gap_rad", args.gap_rad, "--gap-rad")
        if args.gap_rad is not None else j.gap_rad,
        link_flags=_link_flags(args, link),
        zero_from=getattr(args, "zero_from", None),
    )


def zero_settings(args: argparse.Namespace, jf: JobFile, *, always: bool = False
                  ) -> ZeroSettings | None:
    z = jf.zero
    enabled = always or (args.zero if getattr(args, "zero", None) is not None else z.enabled)
    for key, flag in (("force_threshold_nm", "--zero-force-nm"),
                      ("speed_rad_s", "--zero-speed-rad-s"),
                      ("max_travel_rad", "--zero-max-travel-rad")):
        # checked even when zeroing is off: a bad value is never silently ignored
        _bounded(ZeroSection, key, getattr(args, flag[2:].replace("-", "_")), flag)
    if not enabled:
        return None
    return ZeroSettings(
        force_threshold_nm=args.zero_force_nm if args.zero_force_nm is not None
        else z.force_threshold_nm,
        speed_rad_s=args.zero_speed_rad_s if args.zero_speed_rad_s is not None else z.speed_rad_s,
        max_travel_rad=args.zero_max_travel_rad if args.zero_max_travel_rad is not None
        else z.max_travel_rad,
        debounce_s=z.debounce_s,
        settle_s=z.settle_s,
    ).check()


SIM_DIRECT_RATE_HZ = 2000.0


def default_rate_hz(link: str | None) -> float:
    """The loop rate when neither --rate-hz nor the job file names one: the link file's
    ``rate_hz`` over a link (one rate for every tool on it), 2000 Hz on the in-process bench."""
    if link is None or link == SIM_LINK:
        return SIM_DIRECT_RATE_HZ
    from hil.drivers.link_config import load_link

    return load_link(link).rate_hz


def rate_duration(args: argparse.Namespace, jf: JobFile) -> tuple[float, float]:
    rate = getattr(args, "rate_hz", None)
    if rate is None:
        rate = jf.job.rate_hz
    if rate is None:
        rate = default_rate_hz(getattr(args, "link", None) or jf.job.link)
    dur = getattr(args, "duration_s", None)
    return rate, dur if dur is not None else jf.job.duration_s
