"""The mutation check (tests/mutation/check.py) runs from here in CI, and refuses to run
a mutant whose snippet it cannot find exactly once (a refactor shows up, never a skip)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "mutation"))
import check  # noqa: E402
from mutants import MUTANTS, Mutant  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def test_every_mutant_applies_exactly_once_to_this_tree():
    check.check_snippets()
    assert len(MUTANTS) >= 40 and sum(m.ci for m in MUTANTS) >= 10
    assert {m.file for m in MUTANTS} >= {
        "hil/control/law.py", "hil/control/observers.py", "hil/estimation/impedance.py",
        "hil/adaptation/alpha.py", "hil/control/excitation.py", "hil/control/method.py",
        "hil/runtime/supervisor.py", "hil/sim/amplifier.py", "hil/sim/plant.py",
        "firmware_protocol/messages.py"}


def test_a_snippet_not_found_once_is_an_error_naming_the_mutant(tmp_path):
    (tmp_path / "a.py").write_text("x = 1\nx = 1\n")
    for original, count in (("y = 2", 0), ("x = 1", 2)):
        m = Mutant("m", "a.py", original, "z", ("a.py",), "test")
        with pytest.raises(check.CheckError, match=f"mutant m: snippet .* found {count} times in a.py"):
            check.apply(m, tmp_path)
        with pytest.raises(check.CheckError, match="update the mutant"):
            check.check_snippets((m,), tmp_path)
    assert (tmp_path / "a.py").read_text() == "x = 1\nx = 1\n"  # nothing written


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_every_mutant_of_the_selection_is_caught():
    """HIL_MUTATION=ci (the default: one or more mutants per area, ~2 min) or =all (every
    mutant, 4-13 min on this VM; docs/testing.md has its result)."""
    which = os.environ.get("HIL_MUTATION", "ci")
    args = [] if which == "all" else ["--ci"]
    proc = subprocess.run([sys.executable, str(ROOT / "tests" / "mutation" / "check.py"), *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=1700)
    print(proc.stdout)
    n = len(MUTANTS) if which == "all" else sum(m.ci for m in MUTANTS)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"{n}/{n} mutants caught" in proc.stdout
