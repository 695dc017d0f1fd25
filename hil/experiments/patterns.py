"""Section III-D of the paper: the experiments, the four patterns and the methods.

A pattern names the two samples whose pure-control recordings are replayed
(A and B, by their number in the experiment's row of Table 2); every other
sample of that row is a sample C the recordings are replayed on::

    Pattern 1   samples 1 and 6   the two outermost (interpolation)
    Pattern 2   samples 3 and 4   the two innermost (extrapolation)
    Pattern 3   samples 1 and 2   the two soft samples (bias)
    Pattern 4   samples 5 and 6   the two hard samples (bias)

On each sample C three methods run: MRS with A's data, MRS with B's data and
the proposed method with both, so one run of a pattern is 8 MRS and 4 proposed
trials, and an experiment (4 patterns) 32 and 16, the paper's counts.

Numbers refer to each experiment's own row (``position_number`` /
``force_number`` in the samples file), so the same pattern picks different
materials in the two experiments, as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from hil.errors import UsageError
from hil.sim.samples import Sample, experiment_samples

EXPERIMENTS = ("position", "force")
# Grasp cycles that let go of the object (issue 14, hil.experiments.cycles): each runs the four
# patterns on the row of the experiment it is built on (ROW_OF) and is judged on that quantity.
CYCLE_EXPERIMENTS = ("position-cycle", "force-cycle", "object-swap")
ALL_EXPERIMENTS = EXPERIMENTS + CYCLE_EXPERIMENTS
ROW_OF = {"position": "position", "force": "force", "position-cycle": "position", "force-cycle": "force",
          "object-swap": "position"}
METHODS = ("mrs-a", "mrs-b", "proposed")
# The patterns are defined on a row of six samples numbered 1-6 (Section III-D).
ROW_NUMBERS = (1, 2, 3, 4, 5, 6)


@dataclass(frozen=True)
class Pattern:
    number: int
    sample_a: int
    sample_b: int
    description: str


PATTERNS: dict[int, Pattern] = {
    1: Pattern(1, 1, 6, "the two outermost samples (interpolation)"),
    2: Pattern(2, 3, 4, "the two innermost samples (extrapolation)"),
    3: Pattern(3, 1, 2, "the two soft samples"),
    4: Pattern(4, 5, 6, "the two hard samples"),
}


def _choices(values) -> str:
    return ", ".join(str(v) for v in values)


def parse_experiments(text: str) -> tuple[str, ...]:
    """'position', 'force', 'all' (the paper's two) or a comma list that may also name the grasp-cycle
    experiments ('position-cycle', 'force-cycle', 'object-swap') -> the experiments to run."""
    t = text.strip().lower()
    if t == "all":
        return EXPERIMENTS
    out: list[str] = []
    for item in (s.strip() for s in t.split(",")):
        if not item:
            continue
        if item not in ALL_EXPERIMENTS:
            raise UsageError(f"unknown experiment {item!r}: choose from {_choices(ALL_EXPERIMENTS)}, all")
        if item not in out:
            out.append(item)
    if not out:
        raise UsageError(f"no experiment in {text!r}: choose from {_choices(ALL_EXPERIMENTS)}, all")
    return tuple(e for e in ALL_EXPERIMENTS if e in out)


def parse_pattern(text: str | int) -> Pattern:
    """'1'..'4' (or 'pattern3', 'p3') -> the pattern."""
    t = str(text).strip().lower().removeprefix("pattern").removeprefix("p").strip()
    try:
        num = int(t)
    except ValueError:
        num = None
    if num not in PATTERNS:
        raise UsageError(f"unknown pattern {str(text)!r}: choose from {_choices(PATTERNS)}")
    return PATTERNS[num]


def parse_patterns(text: str) -> tuple[Pattern, ...]:
    """Comma-separated pattern numbers, or 'all'."""
    if text.strip().lower() == "all":
        return tuple(PATTERNS.values())
    items = [s for s in text.split(",") if s.strip()]
    if not items:
        raise UsageError(f"no pattern in {text!r}: choose from {_choices(PATTERNS)}, all")
    out: list[Pattern] = []
    for s in items:
        p = parse_pattern(s)
        if p not in out:
            out.append(p)
    return tuple(sorted(out, key=lambda p: p.number))


def parse_method(text: str) -> str:
    t = text.strip().lower().replace("_", "-")
    if t not in METHODS:
        raise UsageError(f"unknown method {text!r}: choose from {_choices(METHODS)}")
    return t


@dataclass(frozen=True)
class PatternSamples:
    """A pattern resolved against one experiment's row of a samples file (names are file keys)."""

    experiment: str
    pattern: Pattern
    a: str
    b: str
    c: dict[int, str]  # sample number -> name, the samples the recordings are replayed on


def resolve_pattern(
    pattern: Pattern, samples: dict[str, Sample], experiment: str, path: str | Path
) -> PatternSamples:
    """The pattern's A, B and C samples in this experiment's row, or a UsageError naming what is missing."""
    if experiment not in EXPERIMENTS:
        raise UsageError(f"unknown experiment {experiment!r}: choose from {_choices(EXPERIMENTS)}")
    row = experiment_samples(samples, experiment)
    key = f"{experiment}_number"
    missing = [n for n in ROW_NUMBERS if n not in row]
    if missing:
        have = _choices(row) if row else "none"
        raise UsageError(
            f"pattern {pattern.number} (samples {pattern.sample_a} and {pattern.sample_b}, "
            f"{pattern.description}) needs {experiment} samples {ROW_NUMBERS[0]}-{ROW_NUMBERS[-1]}; "
            f"{path} numbers {have} ({key}), missing {_choices(missing)}"
        )
    c = {n: row[n] for n in ROW_NUMBERS if n not in (pattern.sample_a, pattern.sample_b)}
    return PatternSamples(experiment, pattern, row[pattern.sample_a], row[pattern.sample_b], c)


def row_notes(samples: dict[str, Sample], experiment: str, path: str | Path) -> list[str]:
    """Things about a row worth telling the user (not errors): unused samples, stiffness order."""
    row = experiment_samples(samples, experiment)
    notes = []
    extra = [n for n in row if n not in ROW_NUMBERS]
    if extra:
        names = ", ".join(f"{n} ({row[n]})" for n in extra)
        notes.append(
            f"{path}: {experiment} samples numbered {names} are in no pattern "
            f"(Section III-D's patterns use samples 1-6)"
        )
    used = [n for n in ROW_NUMBERS if n in row]
    k = [samples[row[n]].stiffness_at_ref_nm_per_rad for n in used]
    if any(k2 < k1 for k1, k2 in zip(k, k[1:], strict=False)):
        notes.append(
            f"{path}: {experiment} samples are not numbered in ascending stiffness "
            f"({', '.join(f'{n}: {v:g}' for n, v in zip(used, k, strict=True))} Nm/rad), so patterns "
            f"1-4 are not the paper's interpolation/extrapolation/soft/hard cases"
        )
    return notes


def resolve_sample(text: str, samples: dict[str, Sample], experiment: str, path: str | Path) -> int:
    """A sample given by number in the experiment's row or by name -> its number in that row."""
    row = experiment_samples(samples, experiment)
    t = text.strip()
    if t.isdigit():
        num = int(t)
        if num not in row:
            raise UsageError(
                f"unknown sample {text!r} in the {experiment} experiment: {path} numbers {_choices(row) or 'none'}"
            )
        return num
    by_name = {name: n for n, name in row.items()}
    if t not in by_name:
        raise UsageError(
            f"unknown sample {text!r} in the {experiment} experiment: {path} has "
            f"{', '.join(by_name) or 'none'} in that row"
        )
    return by_name[t]
