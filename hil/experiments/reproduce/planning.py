"""The plan of a reproduction: its settings, the trials it runs and their noise seeds.

:func:`plan` resolves every pattern against the samples file and lists the trials, so
bad input (unknown names, too few samples, bad gains/motor/safety files) fails before
any trial runs.

Noise seeds (recorded with every trial in the results)::

    seed = base_seed * 10**8 + ((((e * 1000 + r) * 10 + p) * 100 + n) * 10 + m)

e = experiment (0 position, 1 force), r = repeat (0..999), p = pattern (0 for
a demonstration, 1..4), n = sample number in the row, m = method (0
demonstration, 1 MRS-A, 2 MRS-B, 3 proposed). Distinct for every trial, so
repeats and methods see independent noise; the same base seed gives the same
numbers at any number of jobs.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from hil.control.commands import GraspCycle
from hil.control.config import GainsConfig, load_gains, with_estimator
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
from hil.safety.config import LimitsConfig, load_safety_config
from hil.sim.plant import MotorFile, load_plant_config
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

    @property
    def cycle(self) -> GraspCycle:
        return cycle_of(self.config)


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
        cycles.check_cycle_rate(config.rate_hz, cycle_of(config))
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
        if sn not in _c_numbers(rp, cycle_of(config)):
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
                       else cycles.swap_trials(rp, cycle_of(config)))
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


def cycle_of(config: ReproduceConfig) -> GraspCycle:
    return config.cycle if config.cycle is not None else cycles.EXPERIMENT_CYCLE


def _c_numbers(rp: PatternSamples, cycle: GraspCycle) -> list[int]:
    """The numbers a replay target of this pattern goes by (object-swap: its sequences)."""
    if rp.experiment == "object-swap":
        return [num for num, _, _ in cycles.swap_trials(rp, cycle)]
    return list(rp.c)
