"""The harness that repeats Section III of the paper on the simulated bench.

Plan, then run:

1. :func:`plan` resolves every pattern against the samples file and lists the
   trials, so bad input (unknown names, too few samples) fails before any
   trial runs.
2. :func:`run` records the demonstrations (pure position control for the
   position experiment, pure force control for the force experiment; one per
   sample and repeat, reused by every pattern that names the sample), then
   replays them: MRS with A's data, MRS with B's data, the proposed method
   with both, on each sample C. Trials are independent tasks on a process
   pool; a replay is submitted as soon as its demonstrations exist.

Every trial calls the one compiled implementation of the method
(``hil.experiments.trial.run_direct``); nothing here re-implements it. Every
trial (demonstrations included) runs under the bench's safety limits
(configs/safety.toml, or ``safety_path``): a trial that trips stops there and
is recorded as failed, with its reason and time.

Noise seeds (recorded with every trial in the results)::

    seed = base_seed * 10**8 + ((((e * 1000 + r) * 10 + p) * 100 + n) * 10 + m)

e = experiment (0 position, 1 force), r = repeat (0..999), p = pattern (0 for
a demonstration, 1..4), n = sample number in the row, m = method (0
demonstration, 1 MRS-A, 2 MRS-B, 3 proposed). Distinct for every trial, so
repeats and methods see independent noise; the same base seed gives the same
numbers at any number of jobs.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import signal
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from hil.adaptation.demonstration import Demonstration
from hil.control.commands import GraspCycle, paper_force_command, paper_position_command
from hil.control.config import GainsConfig, load_gains, with_estimator
from hil.control.method import Controller, ControlMode
from hil.errors import UsageError
from hil.experiments import cycles
from hil.experiments.patterns import (
    ALL_EXPERIMENTS,
    CYCLE_EXPERIMENTS,
    EXPERIMENTS,
    METHODS,
    PATTERNS,
    ROW_OF,
    Pattern,
    PatternSamples,
    resolve_pattern,
    row_notes,
)
from hil.experiments.press import POSITION_PEAK_RAD, PRESS_FORCE_NM, position_scale
from hil.experiments.results import STAT_FIELDS, TRANSITION_FIELDS, Results, TrialRecord, summarize
from hil.experiments.trial import TrialResult, rmse, run_direct
from hil.safety.config import LimitsConfig, load_safety_config
from hil.sim.plant import MotorFile, SimulatedGripper, load_plant_config
from hil.sim.samples import DEFAULT_SAMPLES_PATH, Sample, load_samples

MAX_REPEATS = 1000
MAX_BASE_SEED = 10**10
_METHOD_INDEX = {"mrs-a": 1, "mrs-b": 2, "proposed": 3}


def trial_seed(base_seed: int, experiment: str, repeat: int, pattern: int, sample_number: int, method: str) -> int:
    """The documented noise seed of one trial (module docstring); method 'demo' for a demonstration."""
    e = ALL_EXPERIMENTS.index(experiment)   # 0 position, 1 force, 2-4 the grasp-cycle experiments
    m = 0 if method == "demo" else _METHOD_INDEX[method]
    return base_seed * 10**8 + ((((e * 1000 + repeat) * 10 + pattern) * 100 + sample_number) * 10 + m)


@dataclass(frozen=True)
class ReproduceConfig:
    experiments: tuple[str, ...] = EXPERIMENTS
    patterns: tuple[Pattern, ...] = tuple(PATTERNS.values())
    samples_path: Path | None = None    # None: configs/samples/table2.toml
    gains_path: Path | None = None      # None: configs/gains.toml
    motor_path: Path | None = None      # None: configs/motor.toml
    safety_path: Path | None = None     # None: configs/safety.toml (the bench's limits)
    rate_hz: float = 10_000.0
    duration_s: float = 10.0
    repeats: int = 1
    seed: int = 0
    jobs: int = 0                       # 0: os.cpu_count()
    estimator: str | None = None        # None: configs/gains.toml's estimator.method; else overrides it
    cycle: GraspCycle | None = None     # grasp-cycle experiments; None: cycles.EXPERIMENT_CYCLE
    # (experiment, pattern, sample number, method) whose full log is kept (time-series figure)
    keep_logs: tuple[tuple[str, int, int, str], ...] = ()


@dataclass(frozen=True)
class DemoTask:
    experiment: str
    repeat: int
    sample_number: int
    sample: str
    seed: int

    @property
    def key(self) -> tuple[str, int, int]:
        return (self.experiment, self.repeat, self.sample_number)


@dataclass(frozen=True)
class ReplayTask:
    experiment: str
    repeat: int
    pattern: int
    sample_number: int
    sample: str
    method: str
    demo_a: tuple[str, int, int]          # DemoTask.key
    demo_b: tuple[str, int, int] | None   # the proposed method only
    seed: int
    keep_log: bool = False
    swaps: tuple[tuple[float, str], ...] = ()   # object-swap: ((plant time s, sample), ...), first at 0


@dataclass
class Plan:
    config: ReproduceConfig
    samples_path: Path
    samples: dict[str, Sample]
    gains: GainsConfig
    plant: MotorFile
    limits: LimitsConfig
    resolved: list[PatternSamples]
    demos: list[DemoTask]
    replays: list[ReplayTask]
    notes: list[str] = field(default_factory=list)

    @property
    def n_tasks(self) -> int:
        return len(self.demos) + len(self.replays)


def plan(config: ReproduceConfig) -> Plan:
    """Validate everything and list the trials; raises UsageError/ConfigError before any trial runs."""
    if not config.experiments:
        raise UsageError("no experiment selected")
    for e in config.experiments:
        if e not in ALL_EXPERIMENTS:
            raise UsageError(f"unknown experiment {e!r}: choose from {', '.join(ALL_EXPERIMENTS)}")
    if not config.patterns:
        raise UsageError("no pattern selected")
    if not 1 <= config.repeats <= MAX_REPEATS:
        raise UsageError(f"repeats {config.repeats}: must be >= 1 and <= {MAX_REPEATS}")
    if not 0 <= config.seed < MAX_BASE_SEED:
        raise UsageError(f"seed {config.seed}: must be >= 0 and < {MAX_BASE_SEED}")
    if not 0.5 <= config.duration_s <= 600.0:
        raise UsageError(f"duration {config.duration_s:g} s: must be >= 0.5 and <= 600 s")
    if config.jobs < 0:
        raise UsageError(f"jobs {config.jobs}: must be >= 1 (or 0 for one per CPU)")
    samples_path = Path(config.samples_path) if config.samples_path else DEFAULT_SAMPLES_PATH
    samples = load_samples(samples_path)
    gains = with_estimator(load_gains(config.gains_path), config.estimator)
    gains.check_rate(config.rate_hz)
    plant_cfg = load_plant_config(config.motor_path)
    limits = load_safety_config(config.safety_path).limits
    if any(e in CYCLE_EXPERIMENTS for e in config.experiments):
        cycles.check_cycle_rate(config.rate_hz, _cycle_of(config))
    if "object-swap" in config.experiments:
        for name in cycles.layered_samples():
            if name in samples:
                raise UsageError(f"{samples_path} has a sample {name!r}: object-swap adds its own layered "
                                 f"object of that name ({cycles.CHANGING_SAMPLES_PATH})")
        samples = {**samples, **cycles.layered_samples()}

    resolved = [replace(resolve_pattern(p, samples, ROW_OF[e], samples_path), experiment=e)
                for e in config.experiments for p in config.patterns]
    rows = dict.fromkeys(ROW_OF[e] for e in config.experiments)
    notes = [n for e in rows for n in row_notes(samples, e, samples_path)]
    scale = position_scale(samples)
    if "position" in config.experiments and scale < 1.0:
        notes.append(f"position: eq. (19) scaled by {scale:.3f} (peak {scale * POSITION_PEAK_RAD:.3f} rad) so that "
                     f"the row's stiffest sample presses at most {PRESS_FORCE_NM:g} N m (hil.experiments.press)")
    keep = set(config.keep_logs)
    for e, pn, sn, m in config.keep_logs:  # in the given order, so the first bad one is named
        rp = next((r for r in resolved if r.experiment == e and r.pattern.number == pn), None)
        if rp is None:
            raise UsageError(f"trial {pn}:{sn}:{m}: pattern {pn} of the {e} experiment is not selected")
        if m not in METHODS:
            raise UsageError(f"unknown method {m!r}: choose from {', '.join(METHODS)}")
        if sn not in _c_numbers(rp, _cycle_of(config)):
            raise UsageError(
                f"trial {pn}:{sn}:{m}: sample {sn} is not replayed on in pattern {pn} of the {e} "
                f"experiment (its samples C are {', '.join(str(n) for n in rp.c)})"
            )

    demos: dict[tuple[str, int, int], DemoTask] = {}
    replays: list[ReplayTask] = []
    for r in range(config.repeats):
        for rp in resolved:
            e, pat = rp.experiment, rp.pattern
            de = cycles.demo_experiment(e)   # object-swap replays the position-cycle demonstrations
            for num, name in ((pat.sample_a, rp.a), (pat.sample_b, rp.b)):
                d = DemoTask(de, r, num, name, trial_seed(config.seed, de, r, 0, num, "demo"))
                demos.setdefault(d.key, d)
            ka, kb = (de, r, pat.sample_a), (de, r, pat.sample_b)
            targets = ([(num, name, ()) for num, name in rp.c.items()] if e != "object-swap"
                       else cycles.swap_trials(rp, _cycle_of(config)))
            for num, name, swaps in targets:
                for method, da, db in (("mrs-a", ka, None), ("mrs-b", kb, None), ("proposed", ka, kb)):
                    replays.append(ReplayTask(
                        e, r, pat.number, num, name, method, da, db,
                        trial_seed(config.seed, e, r, pat.number, num, method),
                        keep_log=r == 0 and (e, pat.number, num, method) in keep, swaps=swaps,
                    ))
    return Plan(config, samples_path, samples, gains, plant_cfg, limits, resolved, list(demos.values()), replays,
                notes)


def estimator_name(gains: GainsConfig) -> str:
    return str(getattr(gains.estimator, "method", "paper"))


def _cycle_of(config: ReproduceConfig) -> GraspCycle:
    return config.cycle if config.cycle is not None else cycles.EXPERIMENT_CYCLE


def _c_numbers(rp: PatternSamples, cycle: GraspCycle) -> list[int]:
    """The numbers a replay target of this pattern goes by (object-swap: its sequences)."""
    if rp.experiment == "object-swap":
        return [num for num, _, _ in cycles.swap_trials(rp, cycle)]
    return list(rp.c)


# --- worker side: state set once per process, tasks carry only names, seeds and arrays ---

_CTX: dict = {}


def _init_worker(gains: GainsConfig, plant_cfg: MotorFile, samples: dict[str, Sample], rate_hz: float,
                 duration_s: float, limits: LimitsConfig, cycle: GraspCycle = cycles.EXPERIMENT_CYCLE) -> None:
    _CTX.update(
        gains=gains, plant=plant_cfg, samples=samples, rate_hz=rate_hz, limits=limits,
        plant_cycle=cycles.cycle_plant(plant_cfg, cycle),
        commands={
            # scaled for rows too stiff for eq. (19)'s full depth (hil.experiments.press)
            "position": position_scale(samples) * paper_position_command(rate_hz, duration_s),
            "force": paper_force_command(rate_hz, duration_s),
        },
        # computed on first use: a worker of the paper's experiments never builds them
        cycle=cycle, duration_s=duration_s, cycle_commands={},
    )


def _cycle_cmds(experiment: str) -> dict[str, np.ndarray]:
    key = cycles.quantity(experiment)
    cc = _CTX["cycle_commands"]
    if key not in cc:
        cc[key] = cycles.commands(experiment, _CTX["rate_hz"], _CTX["duration_s"], _CTX["cycle"])
    return cc[key]


def _pool_init(*args) -> None:
    # Ctrl-C goes to the whole process group: let the parent handle it and shut the pool down,
    # instead of every worker printing its own KeyboardInterrupt traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _init_worker(*args)


def _gripper(sample: str, seed: int, experiment: str = "position",
             swaps: tuple[tuple[float, str], ...] = ()) -> SimulatedGripper:
    if experiment not in CYCLE_EXPERIMENTS:
        return SimulatedGripper(_CTX["plant"], _CTX["samples"][sample], 1.0 / _CTX["rate_hz"], seed=seed)
    first = swaps[0][1] if swaps else sample
    g = SimulatedGripper(_CTX["plant_cycle"], _CTX["samples"][first], 1.0 / _CTX["rate_hz"], seed=seed)
    if len(swaps) > 1:
        g.schedule_swaps([(t, _CTX["samples"][s]) for t, s in swaps[1:]])
    return g


def _rmse(result: TrialResult, experiment: str, method: str = "demo") -> tuple[float, float]:
    """(truth, measured) RMSE of a trial; a failed trial never helps the proposed method.

    A failed proposed trial counts at least the error of not grasping at all (the
    reference's own RMS, the RMSE of a zero response), however late it tripped; a failed
    MRS trial counts only the error of the ticks before its trip (what it achieved while
    it ran), not the released finger's. Both choices are the ones least favourable to
    the proposed method (docs/reproduction.md).
    """
    if cycles.quantity(experiment) == "position":
        true_x, meas_x, ref = result.log["true_position_rad"], result.log["x_fb_rad"], result.reference_position_rad
    else:
        true_x, meas_x, ref = result.log["true_force_nm"], result.log["f_fb_nm"], result.reference_force_nm
    mask = _cycle_cmds(experiment).get("mask") if experiment in CYCLE_EXPERIMENTS else None
    if mask is None:
        mask = np.ones(len(ref), dtype=bool)   # force-cycle: the holds only (hil.experiments.cycles)
    if not result.failed:
        return rmse(true_x[mask], ref[mask]), rmse(meas_x[mask], ref[mask])
    n = max(result.stats.ticks_run - 1, 1)  # the tripping tick's command was never applied
    if method == "proposed":
        floor = float(np.sqrt(np.mean(np.asarray(ref)[mask] ** 2)))
        return max(rmse(true_x[mask], ref[mask]), floor), max(rmse(meas_x[mask], ref[mask]), floor)
    m = mask[:n]
    return rmse(true_x[:n][m], ref[:n][m]), rmse(meas_x[:n][m], ref[:n][m])


def _stats_info(result: TrialResult) -> dict:
    st = result.stats
    return {
        "failed": st.failed,
        "safety_trips": st.safety_trips,
        "trip_time_s": st.trip_time_s,
        "max_abs_tau_nm": st.max_abs_tau_nm,
        "max_true_force_nm": st.max_true_force_nm,
        "alpha_clamped_fraction": st.alpha_clamped_fraction,
        "alpha_fallback_fraction": st.alpha_fallback_fraction,
        "den_sign_changes": st.den_sign_changes,
        "max_alpha_step_per_ms": st.max_alpha_step * result.rate_hz / 1000.0,
        "min_force_command_nm": st.min_force_command_nm if math.isfinite(st.min_force_command_nm) else None,
    }


def _run_demo(task: DemoTask) -> tuple[DemoTask, np.ndarray, dict]:
    """Pure position (or force) control of the sample with eq. (19) (or (20))."""
    t0 = time.process_time()
    if task.experiment in CYCLE_EXPERIMENTS:
        return _run_cycle_demo(task, t0)
    rate, cmd = _CTX["rate_hz"], _CTX["commands"][task.experiment]
    if task.experiment == "position":
        ctrl = Controller(_CTX["gains"], rate, ControlMode.POSITION, position_cmd_rad=cmd, limits=_CTX["limits"])
        res = run_direct(ctrl, _gripper(task.sample, task.seed), reference_position_rad=cmd, limits=_CTX["limits"])
    else:
        ctrl = Controller(_CTX["gains"], rate, ControlMode.FORCE, force_cmd_nm=cmd, limits=_CTX["limits"])
        res = run_direct(ctrl, _gripper(task.sample, task.seed), reference_force_nm=cmd, limits=_CTX["limits"])
    table = res.demonstration(task.experiment).table()
    truth, measured = _rmse(res, task.experiment)
    info = {"rmse_true": truth, "rmse_measured": measured, "steps": len(res.log),
            "cpu_s": time.process_time() - t0, **_stats_info(res)}
    return task, table, info


def _run_cycle_demo(task: DemoTask, t0: float) -> tuple[DemoTask, np.ndarray, dict]:
    """A grasp-cycle demonstration (hil.experiments.cycles)."""
    cmds = _cycle_cmds(task.experiment)
    ctrl = cycles.demo_controller(task.experiment, _CTX["gains"], _CTX["rate_hz"], cmds, _CTX["limits"])
    res = run_direct(ctrl, _gripper(task.sample, task.seed, task.experiment), limits=_CTX["limits"],
                     **cycles.reference_kwargs(task.experiment, cmds))
    table = res.demonstration(cycles.quantity(task.experiment)).table()
    truth, measured = _rmse(res, task.experiment)
    info = {"rmse_true": truth, "rmse_measured": measured, "steps": len(res.log),
            "cpu_s": time.process_time() - t0, **_stats_info(res)}
    return task, table, info


def _demo_from_table(table: np.ndarray, experiment: str, sample: str) -> Demonstration:
    mode = cycles.quantity(experiment)
    return Demonstration(_CTX["rate_hz"], table[:, 0], table[:, 1], table[:, 2], table[:, 3], mode, sample)


def _run_replay(task: ReplayTask, table_a: np.ndarray, table_b: np.ndarray | None
                ) -> tuple[ReplayTask, dict, np.ndarray | None]:
    """MRS (one demonstration) or the proposed method (two) on sample C; RMSE against the original command."""
    t0 = time.process_time()
    rate = _CTX["rate_hz"]
    cyc = task.experiment in CYCLE_EXPERIMENTS
    demo_a = _demo_from_table(table_a, task.experiment, task.demo_a[2])
    if table_b is None:
        ctrl = Controller(_CTX["gains"], rate, ControlMode.MRS, demo_a=demo_a, limits=_CTX["limits"])
    else:
        demo_b = _demo_from_table(table_b, task.experiment, task.demo_b[2])
        ctrl = Controller(_CTX["gains"], rate, ControlMode.ADAPTIVE, demo_a=demo_a, demo_b=demo_b,
                          limits=_CTX["limits"])
    if cyc:
        ref = cycles.reference_kwargs(task.experiment, _cycle_cmds(task.experiment))
    else:
        cmd = _CTX["commands"][task.experiment]
        ref = {"reference_position_rad" if task.experiment == "position" else "reference_force_nm": cmd}
    res = run_direct(ctrl, _gripper(task.sample, task.seed, task.experiment, task.swaps), limits=_CTX["limits"],
                     **ref)
    truth, measured = _rmse(res, task.experiment, task.method)
    log = res.log
    if cyc:   # "0.2 s after contact" is in free space here; the transition figures replace it
        k_err, d_err = None, None
    else:
        k_err, d_err = _estimate_errors(log, rate, _CTX["samples"][task.sample].damping_nms_per_rad)
    info = {
        "estimator": estimator_name(_CTX["gains"]),
        **(cycles.transition_metrics(log, rate) if cyc else {}),
        "k_error_at_0_2s": k_err,
        "d_error_at_0_2s": d_err,
        "rmse_true": truth,
        "rmse_measured": measured,
        "alpha_a_mean": float(np.mean(log["alpha_a"])),
        "est_ok_fraction": float(np.mean(log["est_ok"])),
        "steps": len(log),
        "cpu_s": time.process_time() - t0,
        **_stats_info(res),
    }
    return task, info, (log if task.keep_log else None)


ESTIMATE_CHECK_S = 0.2  # "0.2 s after contact": the finger starts at the contact point


def _estimate_errors(log: np.ndarray, rate_hz: float, damping_nms_per_rad: float) -> tuple[float | None, float | None]:
    """Relative errors of the estimated K (against the true tangent) and D, 0.2 s after contact."""
    i = int(round(ESTIMATE_CHECK_S * rate_hz))
    if i >= len(log) or log["est_ok"][i] < 0.5:
        return None, None
    kt = float(log["true_stiffness_nm_per_rad"][i])
    k_err = float(log["est_k"][i]) / kt - 1.0 if kt > 0 else None
    d_err = float(log["est_d"][i]) / damping_nms_per_rad - 1.0 if damping_nms_per_rad > 0 else None
    return k_err, d_err


def _warm_up(gains: GainsConfig, plant_cfg: MotorFile, samples: dict[str, Sample], rate_hz: float,
             limits: LimitsConfig) -> None:
    """Compile (or load from numba's disk cache) every compiled function once, in this process,
    so forked workers inherit them and never compile concurrently."""
    _init_worker(gains, plant_cfg, samples, rate_hz, 64.0 / rate_hz, limits)
    name = next(iter(samples))
    d = _run_demo(DemoTask("position", 0, 1, name, 1))[1]
    f = _run_demo(DemoTask("force", 0, 1, name, 2))[1]
    _run_replay(ReplayTask("position", 0, 1, 1, name, "mrs-a", ("position", 0, 1), None, 3), d, None)
    _run_replay(ReplayTask("force", 0, 1, 1, name, "proposed", ("force", 0, 1), ("force", 0, 1), 4), f, f)


ProgressFn = Callable[[int, int], None]


def run(config: ReproduceConfig | Plan, progress: ProgressFn | None = None) -> Results:
    """Run every planned trial (``config`` or an already made :func:`plan`); return the results."""
    p = config if isinstance(config, Plan) else plan(config)
    cfg = p.config
    jobs = cfg.jobs or os.cpu_count() or 1
    wall0 = time.perf_counter()
    _warm_up(p.gains, p.plant, p.samples, cfg.rate_hz, p.limits)
    init_args = (p.gains, p.plant, p.samples, cfg.rate_hz, cfg.duration_s, p.limits, _cycle_of(cfg))
    total, done = p.n_tasks, 0

    demo_tables: dict[tuple[str, int, int], np.ndarray] = {}
    demo_info: dict[tuple[str, int, int], dict] = {}
    replay_out: list[tuple[ReplayTask, dict]] = []
    logs: dict[tuple[str, int, int, str], np.ndarray] = {}

    def tick() -> None:
        nonlocal done
        done += 1
        if progress:
            progress(done, total)

    def on_demo(task: DemoTask, table: np.ndarray, info: dict) -> None:
        demo_tables[task.key], demo_info[task.key] = table, info
        tick()

    def on_replay(task: ReplayTask, info: dict, log: np.ndarray | None) -> None:
        replay_out.append((task, info))
        if log is not None:
            logs[(task.experiment, task.pattern, task.sample_number, task.method)] = log
        tick()

    if progress:
        progress(0, total)
    if jobs == 1:
        _init_worker(*init_args)
        for d in p.demos:
            on_demo(*_run_demo(d))
        for t in p.replays:
            on_replay(*_run_replay(t, demo_tables[t.demo_a], demo_tables[t.demo_b] if t.demo_b else None))
    else:
        _run_pool(p, jobs, init_args, demo_tables, on_demo, on_replay)

    wall_s = time.perf_counter() - wall0
    return _collect(p, jobs, wall_s, demo_info, replay_out, logs)


def _run_pool(p: Plan, jobs: int, init_args: tuple, demo_tables: dict, on_demo, on_replay) -> None:
    # fork: workers inherit the compiled functions warmed up above (no second compile)
    ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else None)
    waiting = list(p.replays)
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_pool_init,
                             initargs=init_args) as pool:
        pending: dict[Future, str] = {pool.submit(_run_demo, d): "demo" for d in p.demos}
        try:
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    kind = pending.pop(fut)
                    if kind == "demo":
                        on_demo(*fut.result())
                    else:
                        on_replay(*fut.result())
                ready = [t for t in waiting
                         if t.demo_a in demo_tables and (t.demo_b is None or t.demo_b in demo_tables)]
                for t in ready:
                    waiting.remove(t)
                    tb = demo_tables[t.demo_b] if t.demo_b else None
                    pending[pool.submit(_run_replay, t, demo_tables[t.demo_a], tb)] = "replay"
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise


def _collect(p: Plan, jobs: int, wall_s: float, demo_info: dict, replay_out: list, logs: dict) -> Results:
    cfg = p.config
    order = {t: i for i, t in enumerate(p.replays)}
    replay_out.sort(key=lambda ti: order[ti[0]])
    demo_sample = {d.key: d.sample for d in p.demos}
    trials = [
        TrialRecord(
            experiment=t.experiment, pattern=t.pattern, sample_number=t.sample_number, sample=t.sample,
            method=t.method, repeat=t.repeat, seed=t.seed, rmse_true=i["rmse_true"],
            rmse_measured=i["rmse_measured"], alpha_a_mean=i["alpha_a_mean"],
            est_ok_fraction=i["est_ok_fraction"],
            demo_a=demo_sample[t.demo_a], demo_b=demo_sample[t.demo_b] if t.demo_b else None,
            **{f: i[f] for f in STAT_FIELDS},
            **{f: i[f] for f in TRANSITION_FIELDS if f in i},
        )
        for t, i in replay_out
    ]
    demos = [
        {"experiment": d.experiment, "repeat": d.repeat, "sample_number": d.sample_number, "sample": d.sample,
         "seed": d.seed, "rmse_true": demo_info[d.key]["rmse_true"],
         "rmse_measured": demo_info[d.key]["rmse_measured"],
         **{f: demo_info[d.key][f] for f in STAT_FIELDS if f in demo_info[d.key]
            and f != "min_force_command_nm"}}
        for d in p.demos
    ]
    steps = sum(i["steps"] for i in demo_info.values()) + sum(i["steps"] for _, i in replay_out)
    cpu_s = sum(i["cpu_s"] for i in demo_info.values()) + sum(i["cpu_s"] for _, i in replay_out)
    summary = summarize(trials, cfg.experiments, [pt.number for pt in cfg.patterns])
    for e in cfg.experiments:
        if e in CYCLE_EXPERIMENTS:
            summary[e]["transitions"] = cycles.transition_summary(trials, e)
    if "object-swap" in cfg.experiments:
        summary["object-swap"]["vs_unchanged"] = cycles.swap_vs_unchanged(trials)
    return Results(
        meta={
            "rate_hz": cfg.rate_hz,
            "duration_s": cfg.duration_s,
            "repeats": cfg.repeats,
            "seed": cfg.seed,
            "samples_file": str(p.samples_path),
            "safety_limits": p.limits.model_dump(),
            "adaptation_method": p.gains.adaptation.method,
            "estimator_method": estimator_name(p.gains),
            **({"cycle": cycles.cycle_meta(_cycle_of(cfg))} if any(e in CYCLE_EXPERIMENTS for e in cfg.experiments)
               else {}),
            "experiments": list(cfg.experiments),
            "patterns": [pt.number for pt in cfg.patterns],
            "pattern_samples": {
                f"{rp.experiment}:{rp.pattern.number}": {"a": rp.a, "b": rp.b, "c": list(rp.c.values())}
                for rp in p.resolved
            },
            "notes": list(p.notes),
        },
        trials=trials,
        demos=demos,
        summary=summary,
        timing={"wall_s": wall_s, "jobs": jobs, "trial_cpu_s": cpu_s, "steps": steps,
                "ns_per_step": 1e9 * cpu_s / steps if steps else float("nan")},
        logs=logs,
    )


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

