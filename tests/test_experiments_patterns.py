"""Section III-D patterns against samples files; bad names and short files fail with exact messages."""

from __future__ import annotations

import pytest

from hil.errors import UsageError
from hil.experiments.patterns import (
    PATTERNS,
    parse_experiments,
    parse_method,
    parse_pattern,
    parse_patterns,
    resolve_pattern,
    resolve_sample,
    row_notes,
)
from hil.sim.samples import DEFAULT_SAMPLES_PATH, load_samples


def test_patterns_are_section_iii_d():
    assert {n: (p.sample_a, p.sample_b) for n, p in PATTERNS.items()} == {1: (1, 6), 2: (3, 4), 3: (1, 2), 4: (5, 6)}


def test_patterns_resolve_to_table2_materials(samples):
    p1 = resolve_pattern(PATTERNS[1], samples, "position", DEFAULT_SAMPLES_PATH)
    assert (p1.a, p1.b) == ("balloons", "hard_springs")
    assert p1.c == {2: "puffs", 3: "sponges", 4: "vinyl_balls", 5: "soft_springs"}
    f1 = resolve_pattern(PATTERNS[1], samples, "force", DEFAULT_SAMPLES_PATH)
    assert (f1.a, f1.b) == ("balloons", "wood_blocks")
    assert f1.c == {2: "sponges", 3: "vinyl_balls", 4: "hard_springs", 5: "erasers"}
    f2 = resolve_pattern(PATTERNS[2], samples, "force", DEFAULT_SAMPLES_PATH)
    assert (f2.a, f2.b) == ("vinyl_balls", "hard_springs")
    assert list(f2.c) == [1, 2, 5, 6]
    assert row_notes(samples, "position", DEFAULT_SAMPLES_PATH) == []
    assert row_notes(samples, "force", DEFAULT_SAMPLES_PATH) == []


def test_parsers_accept_the_spellings():
    assert parse_experiments("all") == ("position", "force")
    assert parse_experiments("Force") == ("force",)
    assert parse_pattern("pattern3") is PATTERNS[3] and parse_pattern("p2") is PATTERNS[2]
    assert [p.number for p in parse_patterns("4,1,4")] == [1, 4]
    assert parse_method("MRS_A") == "mrs-a"


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: parse_pattern("5"), "unknown pattern '5': choose from 1, 2, 3, 4"),
        (lambda: parse_patterns("1,x"), "unknown pattern 'x': choose from 1, 2, 3, 4"),
        (lambda: parse_experiments("torque"), "unknown experiment 'torque': choose from position, force, "
         "position-cycle, force-cycle, object-swap, all"),
        (lambda: parse_method("mrs"), "unknown method 'mrs': choose from mrs-a, mrs-b, proposed"),
    ],
)
def test_unknown_names_are_refused(call, message):
    with pytest.raises(UsageError) as exc:
        call()
    assert str(exc.value) == message


def test_unknown_sample(samples):
    with pytest.raises(UsageError) as exc:
        resolve_sample("erasers", samples, "position", "t2.toml")
    assert str(exc.value) == (
        "unknown sample 'erasers' in the position experiment: t2.toml has balloons, puffs, sponges, "
        "vinyl_balls, soft_springs, hard_springs in that row"
    )
    with pytest.raises(UsageError) as exc:
        resolve_sample("7", samples, "force", "t2.toml")
    assert str(exc.value) == "unknown sample '7' in the force experiment: t2.toml numbers 1, 2, 3, 4, 5, 6"
    assert resolve_sample("erasers", samples, "force", "t2.toml") == 5


def _write_samples(path, stiffness_by_number: dict[int, float], row: str = "position"):
    text = ""
    for n, k in stiffness_by_number.items():
        text += (f"[samples.s{n}]\nlabel = \"S{n}\"\nstiffness_at_ref_nm_per_rad = {k}\n"
                 f"hardening_per_rad = 0.5\ndamping_nms_per_rad = 0.003\n{row}_number = {n}\n\n")
    path.write_text(text)
    return path


def test_short_samples_file_names_pattern_missing_numbers_and_file(tmp_path):
    path = _write_samples(tmp_path / "four.toml", {1: 1.0, 2: 2.0, 3: 3.0, 5: 5.0})
    samples = load_samples(path)
    with pytest.raises(UsageError) as exc:
        resolve_pattern(PATTERNS[1], samples, "position", path)
    assert str(exc.value) == (
        f"pattern 1 (samples 1 and 6, the two outermost samples (interpolation)) needs position samples 1-6; "
        f"{path} numbers 1, 2, 3, 5 (position_number), missing 4, 6"
    )
    with pytest.raises(UsageError) as exc:
        resolve_pattern(PATTERNS[3], samples, "force", path)
    assert str(exc.value) == (
        f"pattern 3 (samples 1 and 2, the two soft samples) needs force samples 1-6; "
        f"{path} numbers none (force_number), missing 1, 2, 3, 4, 5, 6"
    )


def test_notes_on_unsorted_and_unused_samples(tmp_path):
    path = _write_samples(tmp_path / "odd.toml", {1: 1.0, 2: 3.0, 3: 2.0, 4: 4.0, 5: 5.0, 6: 6.0, 7: 7.0})
    notes = row_notes(load_samples(path), "position", path)
    assert notes == [
        f"{path}: position samples numbered 7 (s7) are in no pattern (Section III-D's patterns use samples 1-6)",
        f"{path}: position samples are not numbered in ascending stiffness (1: 1, 2: 3, 3: 2, 4: 4, 5: 5, 6: 6 "
        f"Nm/rad), so patterns 1-4 are not the paper's interpolation/extrapolation/soft/hard cases",
    ]
