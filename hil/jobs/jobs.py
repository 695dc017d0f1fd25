"""Capture a demonstration, replay one or two, zero at contact: what the tools call.

Each job builds the controller (hil.control), a bench (the in-process simulated
bench, or a real/simulated amplifier over a link through hil.runtime), and a
JobWriter, runs, and returns a JobOutcome whose summary (RMSE against the
original command) is also the file's stop record. The tools in tools/ only parse
arguments and print.
"""

from __future__ import annotations

import hashlib
import math
import warnings
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from hil.control.commands import (
    GraspCycle,
    force_cycle_commands,
    paper_force_command,
    paper_position_command,
    position_cycle_command,
)
from hil.control.config import DEFAULT_GAINS_PATH, GainsConfig, load_gains, with_estimator
from hil.control.method import OUT_UNITS, Controller, ControlMode
from hil.errors import RecordingError, UsageError
from hil.jobs.jobwriter import JobWriter
from hil.jobs.progress import LiveProgress
from hil.jobs.simbench import STOP_RECORDER_LOST, SimDirectBench, ZeroResult, ZeroSettings
from hil.recording.analysis import link_health, recording_quantity, rmse_summary
from hil.recording.demo import IdenticalDemonstrationsWarning, check_replay_pair, to_demonstration
from hil.recording.live import LiveConfig
from hil.recording.reader import Recording, read_recording
from hil.recording.units import infer_units
from hil.runtime.config import load_safety_config
from hil.runtime.supervisor import Supervisor
from hil.sim.plant import DEFAULT_MOTOR_PATH, load_plant_config
from hil.sim.samples import DEFAULT_SAMPLES_PATH, load_samples

SIM_LINK = "sim-direct"


@dataclass
class BenchSpec:
    """Where a job runs. ``link=None`` (or "sim-direct"): the in-process simulated bench.

    ``sample`` names a simulated sample of ``samples_path`` (sim) or labels the real
    object (bench). ``gap_rad`` overrides the plant's contact gap (sim only).
    """

    link: str | None = None
    sample: str | None = None
    samples_path: Path = DEFAULT_SAMPLES_PATH
    motor_path: Path = DEFAULT_MOTOR_PATH
    gains_path: Path = DEFAULT_GAINS_PATH
    estimator: str | None = None    # overrides the gains file's estimator.method ("paper", "contact")
    safety_path: Path | None = None
    scheduler_path: Path | None = None
    seed: int = 0
    pace: bool = False
    gap_rad: float | None = None
    bus_log: Path | None = None
    force: bool = False             # overwrite outputs (the run file and the bus log)
    channel: str | None = None      # overrides the link's CAN channel / serial URL
    watchdog_ms: float | None = None  # sets the amplifier's command watchdog (links only)
    zero_from: Path | None = None   # x = 0 from a file `hil zero --save` wrote
    # --interface, --bitrate, --can-option, ... (hil.drivers.link_config.link_from_args)
    link_flags: dict = field(default_factory=dict)
    live: LiveConfig | None = None  # a Foxglove WebSocket live view, from the file's writer
    clear_faults: bool = False  # FAULT_RESET a latched amplifier fault first (links only)

    @property
    def simulated_direct(self) -> bool:
        return self.link in (None, SIM_LINK)


@dataclass
class JobOutcome:
    """What a capture or replay did. ``n_samples`` ticks ran; ``n_recorded`` of them are
    in the file (fewer only if the recording failed: then ``recording_error`` says why)."""

    path: Path
    stop_reason: str
    summary: dict
    n_samples: int
    zero: ZeroResult | None = None
    warnings: list[str] = field(default_factory=list)
    n_recorded: int | None = None
    recording_error: str = ""

    @property
    def complete(self) -> bool:
        """The run ran to its end and every sample of it is in the file."""
        return self.stop_reason == "completed" and not self.recording_error


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _gains(spec: BenchSpec) -> GainsConfig:
    return with_estimator(load_gains(spec.gains_path), spec.estimator)


def _force_limit_nm(spec: BenchSpec) -> float:
    return load_safety_config(spec.safety_path).limits.force_limit_nm


def _open_sim(spec: BenchSpec, rate_hz: float, cycle: GraspCycle | None = None) -> tuple[SimDirectBench, dict]:
    samples = load_samples(spec.samples_path)
    if spec.sample is None:
        raise UsageError("the simulated bench needs --sample NAME (one of: "
                         + ", ".join(sorted(samples)) + ")")
    if spec.sample not in samples:
        raise UsageError(f"no sample named {spec.sample!r} in {spec.samples_path} (known: "
                         + ", ".join(sorted(samples)) + ")")
    cfg = load_plant_config(spec.motor_path)
    if spec.gap_rad is not None:
        if not 0.0 <= spec.gap_rad <= 3.0:   # the job file's [job] gap_rad bound
            raise UsageError(f"--gap-rad: must be >= 0 and <= 3, got {spec.gap_rad:g}")
        cfg = cfg.model_copy(update={"plant": cfg.plant.model_copy(
            update={"contact_gap_rad": float(spec.gap_rad)})})
    if cycle is not None:
        if spec.gap_rad is not None:
            raise UsageError("--gap-rad and --cycle: a grasp cycle sets the simulated plant's gap "
                             "and start itself (open, short of the surface)")
        cfg = cfg.model_copy(update={"plant": cfg.plant.model_copy(update=cycle.simulated_plant())})
    sample = samples[spec.sample]
    bench = SimDirectBench(cfg, sample, rate_hz, seed=spec.seed)
    config = {"motor": cfg.motor.model_dump(), "plant": cfg.plant.model_dump(),
              "sample": {"name": spec.sample, **sample.model_dump(exclude_none=True)}}
    return bench, config


def _open_bench(spec: BenchSpec, rate_hz: float, cycle: GraspCycle | None = None
                ) -> tuple[SimDirectBench, dict]:
    if cycle is not None and not spec.simulated_direct:
        raise UsageError("--cycle runs on the in-process simulated bench only: over a link the "
                         "gripper would first have to be opened short of the object, which no "
                         "job does yet (docs/transitions.md)")
    if spec.simulated_direct:
        if spec.bus_log is not None:
            raise UsageError("--bus-log: the in-process simulated bench has no bus; give a "
                             "--link (e.g. virtual) to log CAN frames")
        if spec.clear_faults:
            raise UsageError("--clear-faults: the in-process simulated bench has no amplifier; "
                             "give a --link too")
        if spec.channel is not None or spec.watchdog_ms is not None:
            raise UsageError("--channel/--watchdog-ms: the in-process simulated bench has no "
                             "link and no amplifier; give a --link too")
        return _open_sim(spec, rate_hz, cycle)
    from hil.jobs.linkbench import open_link_bench  # needs hil.runtime and hil.drivers

    return open_link_bench(spec, rate_hz)


def _metadata(spec: BenchSpec, gains: GainsConfig, rate_hz: float, mode: str, bench, config,
              extra: dict) -> dict:
    obs = gains.observer
    return {
        "rate_hz": float(rate_hz),
        "mode": mode,
        "sample": spec.sample or "",
        "link": getattr(bench, "label", SIM_LINK),
        "simulated": bool(getattr(bench, "simulated", True)),
        "seed": spec.seed,
        "gains": gains.model_dump(),
        "filters_hz": {
            "dob_rfob_pseudodiff": obs.dob_cutoff_rad_s / (2 * math.pi),
            "feedback_lowpass": gains.feedback.lowpass_hz,
        },
        "config": {"gains": gains.model_dump(), **config,
                   "safety": load_safety_config(spec.safety_path).model_dump(mode="json"),
                   "paths": {"gains": str(spec.gains_path), "samples": str(spec.samples_path),
                             "motor": str(spec.motor_path)}},
        **extra,
    }


def _units(dtype: np.dtype) -> dict[str, str]:
    return infer_units(dtype, {k: v for k, v in OUT_UNITS.items() if k in dtype.names})


def _samples_in(path: Path) -> int:
    """How many samples a (possibly truncated) recording holds; 0 if none are readable."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return read_recording(path).n_samples
    except RecordingError:
        return 0


def _recording_loss(reason: str, detail: str, n_run: int, rr) -> str:
    """Why the file holds less than the run (empty string if it holds everything)."""
    if reason == STOP_RECORDER_LOST:
        return detail
    rep = getattr(rr, "recorder", None)
    if rep is None:
        return ""
    if rep.error:
        return rep.error
    if rep.dropped:
        return f"{rep.dropped} records dropped: the recorder fell behind (hand-off ring full)"
    if rep.records_written != n_run:
        return f"the recorder wrote {rep.records_written} records of {n_run}"
    return ""


def _run(bench, ctrl: Controller, writer: JobWriter, spec: BenchSpec, quantity: str
         ) -> tuple[str, dict, int, str]:
    """Run and close the file. Over a link, BenchRun's recorder process closes it with
    the runtime's summary (its RMSE figures); here, with the same RMSE from the log.
    Returns (stop reason, summary, ticks run, why the file holds fewer; '' if it does not)."""
    closes = getattr(bench, "closes_writer", False)
    safety = load_safety_config(spec.safety_path)
    try:
        if closes:
            reason, log, rr = bench.run(ctrl, writer, safety=safety, quantity=quantity)
            detail = rr.stop_detail
        else:
            sup = Supervisor(safety, ctrl.rate_hz,
                             check_estimator=ctrl.mode is ControlMode.ADAPTIVE)
            reason, log, detail = bench.run(ctrl, writer, supervisor=sup, pace=spec.pace,
                                            quantity=quantity)
    except BaseException as exc:
        if not closes:
            reason = "interrupted" if isinstance(exc, KeyboardInterrupt) else (
                f"error: {type(exc).__name__}: {exc}")
            writer.close(reason, {})
        raise
    summary = _summary(log, writer, quantity)
    summary["stop_detail"] = detail
    loss = _recording_loss(reason, detail, len(log), rr if closes else None)
    if closes:
        summary["runtime"] = {"rmse_position_rad": rr.rmse_position_rad,
                              "rmse_force_nm": rr.rmse_force_nm, "overruns": rr.overruns,
                              "dropped": rr.dropped}
        summary["link_health"] = link_health(rr.summary())
    else:
        try:
            writer.close(reason, summary)
        except OSError as exc:
            loss = loss or f"the recording could not be closed: {exc.strerror or exc}"
    if loss and reason == "completed":
        reason = STOP_RECORDER_LOST
    return reason, summary, len(log), loss


def _summary(log: np.ndarray, writer: JobWriter, quantity: str) -> dict:
    # exactly the columns the file holds, so `hil report` recomputes the same figure
    full = writer.with_reference(log)
    return rmse_summary(full, quantity) if len(full) else {}


def _zero(bench, spec: BenchSpec, settings: ZeroSettings | None, gains) -> ZeroResult | None:
    """Zero now (``--zero``), take x = 0 from a zero file (``--zero-from``), or neither."""
    if settings is not None and spec.zero_from is not None:
        raise UsageError("--zero and --zero-from: zero now, or use the kept offset, not both")
    if settings is not None:
        return bench.zero(settings, gains, load_safety_config(spec.safety_path))
    if spec.zero_from is not None:
        from hil.jobs.zerofile import read_zero_file

        res, _ = read_zero_file(spec.zero_from)
        bench.offset_rad = res.offset_rad
        return res
    return None


def zero(spec: BenchSpec, settings: ZeroSettings, *, rate_hz: float = 2000.0) -> ZeroResult:
    """Run the contact-zeroing routine alone (prints nothing; the tool reports)."""
    return _routine_alone(spec, rate_hz, "zero", settings)


def identify_friction(spec: BenchSpec, settings, *, rate_hz: float = 2000.0):
    """Run the free-space friction sweep (hil.jobs.friction) alone; returns its
    :class:`~hil.jobs.friction.FrictionResult` (prints nothing; the tool reports)."""
    return _routine_alone(spec, rate_hz, "identify_friction", settings)


def _routine_alone(spec: BenchSpec, rate_hz: float, method: str, settings):
    bench, _ = _open_bench(spec, rate_hz)
    try:
        return getattr(bench, method)(settings, _gains(spec), load_safety_config(spec.safety_path))
    finally:
        close = getattr(bench, "close", None)
        if close:
            close()


def _cycle_meta(cycle: GraspCycle) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cycle).items()}


def demo_cycle(rec: Recording) -> GraspCycle | None:
    """The grasp cycle a demonstration file was captured with (``hil capture --cycle``), or None."""
    meta = rec.metadata.get("cycle")
    if not meta:
        return None
    return GraspCycle(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in meta.items()})


def _commands(mode: str, gains: GainsConfig, rate_hz: float, duration_s: float, cycle: GraspCycle | None):
    """(controller, position reference, force reference, command text) of a capture."""
    if cycle is None:
        if mode == "position":
            ref_x = paper_position_command(rate_hz, duration_s)
            return (Controller(gains, rate_hz, ControlMode.POSITION, position_cmd_rad=ref_x), ref_x,
                    np.zeros_like(ref_x), "paper eq. (19)")
        ref_f = paper_force_command(rate_hz, duration_s)
        return (Controller(gains, rate_hz, ControlMode.FORCE, force_cmd_nm=ref_f), np.zeros_like(ref_f),
                ref_f, "paper eq. (20)")
    if mode == "position":
        ref_x = position_cycle_command(rate_hz, duration_s, cycle)
        return (Controller(gains, rate_hz, ControlMode.POSITION, position_cmd_rad=ref_x), ref_x,
                np.zeros_like(ref_x), "grasp cycle: eq. (19) in contact, open in between")
    x, f, intent = force_cycle_commands(rate_hz, duration_s, cycle)
    ctrl = Controller(gains, rate_hz, ControlMode.FORCE_HANDOVER, position_cmd_rad=x, force_cmd_nm=f,
                      grasp_intent=intent)
    # the reference: eq. (20) while the demonstration means to hold the object, 0 while it lets go
    return ctrl, np.zeros_like(f), f * intent, ("grasp cycle: eq. (20) in contact under force control, "
                                                "position control to approach and release")


def capture(out: str | Path, *, mode: str, spec: BenchSpec, rate_hz: float = 2000.0,
            duration_s: float = 10.0, zero_settings: ZeroSettings | None = None,
            force: bool = False, progress: bool | None = None, cycle: GraspCycle | None = None) -> JobOutcome:
    """A position- or force-control demonstration with the paper's command, eq. (19)/(20),
    or (``cycle``) the grasp-cycle version that lets go (hil.control.commands)."""
    if mode not in ("position", "force"):
        raise UsageError(f"capture mode must be position or force, got {mode!r}")
    spec = replace(spec, force=force or spec.force)  # --force covers the bus log too
    if not duration_s > 0:
        raise UsageError(f"--duration-s must be > 0, got {duration_s:g}")
    gains = _gains(spec)
    gains.check_rate(rate_hz)
    out = Path(out)
    if out.exists() and not force:
        raise RecordingError(f"{out} already exists; pass --force to overwrite it")
    if cycle is not None and zero_settings is not None:
        raise UsageError("--zero and --cycle: zeroing ends at the surface, a grasp cycle starts "
                         "open short of it; zero first, then capture the cycle")
    if cycle is not None:
        cycle.check_rate(rate_hz)
    ctrl, ref_x, ref_f, command = _commands(mode, gains, rate_hz, duration_s, cycle)
    limit = _force_limit_nm(spec)
    bench, config = _open_bench(spec, rate_hz, cycle)
    try:
        z = _zero(bench, spec, zero_settings, gains)
        meta = _metadata(spec, gains, rate_hz, mode, bench, config, {
            "command": command,
            "duration_s": float(duration_s),
            "zero": None if z is None else asdict(z),
            "cycle": None if cycle is None else _cycle_meta(cycle),
        })
        writer = JobWriter(out, kind="demonstration", metadata=meta, channels=bench.dtype,
                           units=_units(bench.dtype), reference_position_rad=ref_x,
                           reference_force_nm=ref_f, force=force, live=spec.live,
                           progress=LiveProgress(label=f"capture {mode} on {spec.sample}",
                                                 duration_s=duration_s, rate_hz=rate_hz,
                                                 force_limit_nm=limit, enabled=progress))
        reason, summary, n, loss = _run(bench, ctrl, writer, spec, mode)
    finally:
        close = getattr(bench, "close", None)
        if close:
            close()
    return JobOutcome(out, reason, summary, n, z, n_recorded=_samples_in(out) if loss else n,
                      recording_error=loss)


def load_demonstrations(paths: list[str | Path]) -> tuple[list[Recording], list]:
    """Read and check the demonstration files of a replay (one for MRS, two for adaptive)."""
    if len(paths) not in (1, 2):
        raise UsageError(f"replay takes one demonstration (MRS) or two (adaptive), got {len(paths)}")
    recs = []
    for p in paths:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # truncation is reported as an error below
            rec = read_recording(p, kind="demonstration")
        recs.append(rec)
    demos = [to_demonstration(r) for r in recs]
    return recs, demos


def replay(out: str | Path, demo_paths: list[str | Path], *, spec: BenchSpec,
           zero_settings: ZeroSettings | None = None, force: bool = False,
           progress: bool | None = None, method: str | None = None) -> JobOutcome:
    """MRS with one demonstration, or the adaptive blend of two, on ``spec.sample``."""
    spec = replace(spec, force=force or spec.force)  # --force covers the bus log too
    recs, demos = load_demonstrations(demo_paths)
    method = method or ("adaptive" if len(demos) == 2 else "mrs")
    if method not in ("mrs", "adaptive"):
        raise UsageError(f"replay method must be mrs or adaptive, got {method!r}")
    if method == "adaptive" and len(demos) != 2:
        raise UsageError("adaptive replay needs two demonstrations, A and B")
    if method == "mrs" and len(demos) != 1:
        raise UsageError("MRS replays one demonstration; give two for the adaptive replay")
    out = Path(out)
    for r in recs:
        if out.resolve() == r.path.resolve():
            raise UsageError(f"the output {out} is one of the demonstrations")
    if out.exists() and not force:
        raise RecordingError(f"{out} already exists; pass --force to overwrite it")
    cycles = [demo_cycle(r) for r in recs]
    if len(cycles) == 2 and cycles[0] != cycles[1]:
        raise UsageError(f"{recs[0].path} and {recs[1].path} were captured with different grasp cycles")
    cycle = cycles[0]
    gains = _gains(spec)
    rate_hz = demos[0].rate_hz
    gains.check_rate(rate_hz)
    notes: list[str] = []
    requested = method
    if method == "adaptive":
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            blendable = check_replay_pair(demos[0], demos[1], den_min=gains.adaptation.den_min)
        for w in caught:
            if issubclass(w.category, IdenticalDemonstrationsWarning):
                notes.append(str(w.message))
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        if not blendable:
            method = "mrs"   # what alpha_A = 1 throughout is; said in the file's notes
    if method == "adaptive":
        ctrl = Controller(gains, rate_hz, ControlMode.ADAPTIVE, demo_a=demos[0], demo_b=demos[1])
    else:
        ctrl = Controller(gains, rate_hz, ControlMode.MRS, demo_a=demos[0])
    quantity = recording_quantity(recs[0])
    ref_x = recs[0].channel("ref_position_rad")
    ref_f = recs[0].channel("ref_force_nm")
    limit = _force_limit_nm(spec)
    if cycle is not None and zero_settings is not None:
        raise UsageError("--zero and a grasp-cycle demonstration: zeroing ends at the surface, the "
                         "cycle starts open short of it")
    bench, config = _open_bench(spec, rate_hz, cycle)
    try:
        z = _zero(bench, spec, zero_settings, gains)
        meta = _metadata(spec, gains, rate_hz, method, bench, config, {
            "cycle": None if cycle is None else _cycle_meta(cycle),
            "demo_mode": demos[0].mode,
            "requested_mode": requested,
            "duration_s": demos[0].duration_s,
            "demonstrations": [
                {"role": role, "path": str(r.path), "sample": r.sample,
                 "sha256": _file_sha256(r.path), "mode": r.mode}
                for role, r in zip("AB", recs, strict=False)],
            "zero": None if z is None else asdict(z),
            "notes": notes,
        })
        writer = JobWriter(out, kind="run", metadata=meta, channels=bench.dtype,
                           units=_units(bench.dtype), reference_position_rad=ref_x,
                           reference_force_nm=ref_f, force=force, live=spec.live,
                           progress=LiveProgress(label=f"replay {method} on {spec.sample}",
                                                 duration_s=demos[0].duration_s,
                                                 rate_hz=rate_hz, force_limit_nm=limit,
                                                 enabled=progress))
        reason, summary, n, loss = _run(bench, ctrl, writer, spec, quantity)
    finally:
        close = getattr(bench, "close", None)
        if close:
            close()
    return JobOutcome(out, reason, summary, n, z, notes,
                      n_recorded=_samples_in(out) if loss else n, recording_error=loss)
